"""netCDF output: one metadata table, an incremental writer, Dataset reading.

Files follow CF-1.10: dimensions ``time`` (unlimited) and ``z``; every variable
carries ``units`` and ``long_name`` from :data:`VARIABLES`; global attributes
hold the case text, the versions, the solver settings and a ``history`` line.
Each stored time is flushed to disk as it is computed, so an interrupted run
keeps everything up to its last output time; ``status`` says how the run
ended ("running", "complete", "interrupted", "stopped").
"""

from __future__ import annotations

import datetime
import json
import os
import platform
from pathlib import Path

import netCDF4
import numba
import numpy as np
import pde
import scipy
import xarray as xr

from ._version import __version__

__all__ = ["VARIABLES", "NetCDFWriter", "global_attributes", "open_run", "versions"]

#: name -> (units, long_name, standard_name or None)
VARIABLES = {
    "time": ("s", "time since the start of the run", "time"),
    "z": ("m", "position along the tube, positive downwards", None),
    "P": ("Pa", "air pressure", "air_pressure"),
    "p": ("1", "relative air-pressure perturbation P/P_0 - 1", None),
    "v": ("m s-1", "grain speed, positive downwards", None),
    "c": ("1", "grain compactness (solid volume fraction)", None),
}

#: derived scalar attributes stored with every run: attribute -> (unit, description)
DERIVED = {
    "v0": ("m s-1", "basic grain speed 4W/(c rho_s pi D^2)"),
    "B1": ("m2 s-1", "Darcy pressure diffusivity at P_0"),
    "c_s": ("m s-1", "acoustic speed of the air-grain mixture"),
    "t_d": ("s", "Stokes fall time 18 mu_a/(g d rho_s)"),
    "P0": ("Pa", "basic pressure"),
    "D": ("m", "tube diameter"),
}


def versions() -> dict[str, str]:
    return {
        "granpde_version": __version__,
        "py-pde_version": pde.__version__,
        "numpy_version": np.__version__,
        "scipy_version": scipy.__version__,
        "numba_version": numba.__version__,
        "netCDF4_version": netCDF4.__version__,
        "python_version": platform.python_version(),
    }


def global_attributes(case, solver_info: dict) -> dict:
    """Attributes of a run: CF header, case text, versions, solver, derived quantities."""
    now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    attrs = {
        "Conventions": "CF-1.10",
        "title": f"granpde run of case {case.name}",
        "institution": "granpde",
        "source": "granpde 1D two-phase model (Franklin & Zambrano 2015) on py-pde",
        "references": "E. M. Franklin and C. A. Zambrano, J. Braz. Soc. Mech. Sci. Eng. 37, 1507-1513 (2015)",
        "history": f"{now} granpde run {case.name}",
        "case_name": case.name,
        "case_text": case.text or "",
        # every key as validated (overrides applied): what --resume rebuilds the case from
        "case_json": json.dumps(case.as_dict()),
        "closure_model": case.closure.model,
        "wall_stress_sign": case.closure.wall_stress_sign,
        "coefficients": case.closure.coefficients,
        "plug_length": case.closure.plug_length,
        "forcing_mode": case.forcing.mode,
        "numerics_scheme": case.numerics.scheme,
        "status": "running",
        "stop_reason": "",
    }
    attrs.update(versions())
    for key, value in solver_info.items():
        attrs[f"solver_{key}"] = "none" if value is None else value
    for key in DERIVED:
        attrs[key] = float(getattr(case, key))
    return attrs


class NetCDFWriter:
    """Append states to a CF netCDF file, one ``time`` record per call.

    Parameters
    ----------
    path : str or Path
        Final file name.  The file is written under ``path + ".part"`` and
        moved into place by :meth:`close` (also after an error, marked with
        its ``status``), so a finished name never holds a half-written file.
    z : ndarray, shape (N,)
        Cell-centre coordinates, m.
    fields : tuple of str
        State rows (``p``, ``v`` [, ``c``]); ``P`` is added from ``p``.
    attrs : dict
        Global attributes.
    P0 : float
        Basic pressure, Pa (P = P0 (1 + p)).
    overwrite : bool
        Replace an existing file (otherwise :class:`FileExistsError`).
    """

    def __init__(self, path, z, fields, attrs, P0, overwrite=False, append=False):
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.fields = tuple(fields)
        self.P0 = float(P0)
        if append:
            os.replace(self.path, self.part)
            self.ds = netCDF4.Dataset(self.part, "a")
            self.ds.status = "running"
            return
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"{self.path}: exists; pass --overwrite (overwrite=True) to replace it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        ds = netCDF4.Dataset(self.part, "w", format="NETCDF4")
        ds.createDimension("time", None)
        ds.createDimension("z", len(z))
        for name in ("time", "z"):
            var = ds.createVariable(name, "f8", (name,))
            self._describe(var, name)
            var.axis = "T" if name == "time" else "Z"
        ds["z"].positive = "down"
        ds["z"][:] = z
        names = ("P",) + self.fields if "p" in self.fields else self.fields
        for name in names:
            var = ds.createVariable(name, "f8", ("time", "z"), zlib=True, complevel=1)
            self._describe(var, name)
        for key, value in attrs.items():
            setattr(ds, key, value)
        for key, (unit, _) in DERIVED.items():
            setattr(ds, f"{key}_units", unit)
        self.ds = ds
        ds.sync()

    @staticmethod
    def _describe(var, name):
        units, long_name, standard = VARIABLES[name]
        var.units = units
        var.long_name = long_name
        if standard:
            var.standard_name = standard

    @property
    def n_times(self) -> int:
        return len(self.ds.dimensions["time"])

    def append(self, t: float, data: np.ndarray) -> None:
        """Store the state ``data`` (n_fields, N) at time ``t`` and flush."""
        i = self.n_times
        self.ds["time"][i] = t
        for row, name in enumerate(self.fields):
            self.ds[name][i, :] = data[row]
        if "p" in self.fields:
            self.ds["P"][i, :] = self.P0 * (1.0 + data[self.fields.index("p")])
        self.ds.sync()

    def close(self, status: str = "complete", reason: str = "", **attrs) -> Path:
        """Mark the run's status, close, and move the file into place."""
        self.ds.status = status
        self.ds.stop_reason = reason
        for key, value in attrs.items():
            setattr(self.ds, key, value)
        self.ds.close()
        os.replace(self.part, self.path)
        return self.path


def open_run(path):
    """Open a run's netCDF as an :class:`xarray.Dataset` (coordinates z in m, time in s)."""
    return xr.open_dataset(path, decode_times=False)


def dataset_from_arrays(times, states, z, fields, attrs, P0):
    """An in-memory Dataset with the same layout and metadata as the file."""
    states = np.asarray(states)
    coords = {
        "time": ("time", np.asarray(times, dtype=float)),
        "z": ("z", np.asarray(z, dtype=float)),
    }
    data_vars = {}
    for row, name in enumerate(fields):
        data_vars[name] = (("time", "z"), states[:, row, :])
    if "p" in fields:
        data_vars["P"] = (("time", "z"), P0 * (1.0 + states[:, fields.index("p"), :]))
    ds = xr.Dataset(data_vars, coords=coords, attrs=attrs)
    for name in list(ds.variables):
        units, long_name, standard = VARIABLES[name]
        ds[name].attrs.update(units=units, long_name=long_name)
        if standard:
            ds[name].attrs["standard_name"] = standard
    ds["z"].attrs["positive"] = "down"
    return ds
