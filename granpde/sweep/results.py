"""The results of a sweep as one xarray Dataset (``DIR/sweep.nc``).

Dimensions are the sweep's: an axis is named by its key without the section
(``mass_flow_rate``) and carries its values as coordinate; a zip group is
named by the group (``run``), indexed 0..n-1, with each of its keys as a
coordinate along it.  Per point: ``status`` (complete / stopped / failed /
invalid / pending), ``message``, ``run_id`` and one variable per diagnostic
with its units.  Attributes: :func:`granpde.io.file_attributes` of the base
case (``[set]`` applied) plus the sweep file's text and how it was run.

In the file (CF-1.8, :func:`granpde.io.write_dataset`) ``status`` is a flag
variable (``flag_values`` / ``flag_meanings``) and an axis of strings (e.g.
``solver.name``) is indexed 0..n-1 with its values in the attribute
``values``; :func:`open_sweep` gives back the strings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..parameters import split_key

__all__ = ["DIAGNOSTICS", "LINEAR_DIAGNOSTICS", "open_sweep", "sweep_dataset", "write_dataset"]

#: full runs: name -> (units, long name); values from the run records
DIAGNOSTICS = {
    "wavelength_over_D": ("1", "dominant wavelength of the saturated pattern over D (spectrum of the last part)"),
    "celerity": ("m s-1", "pattern speed, + down (cross-correlation of consecutive profiles)"),
    "celerity_over_v0": ("1", "pattern speed over the basic grain speed v_0"),
    "amplitude": ("1", "mean rms of the plug indicator over the last part"),
    "saturated": ("1", "1 when the amplitude is stationary over the last part, else 0"),
    "pattern": ("1", "1 when the last part carries a pattern (relative amplitude above 1 %, as granpde plugs), else 0 "
                     "(then wavelength and celerity are NaN)"),
    "n_plugs": ("1", "mean number of plugs per profile over the last part"),
    "growth_rate": ("s-1", "growth rate of the rms amplitude over the first half of the run"),
    "dominant_mode": ("1", "Fourier mode number m (k = 2 pi m / L) of the strongest mode at the end of the linear regime"),
    "dominant_mode_growth_rate": ("s-1", "growth rate of that mode: exponential fit of its complex amplitude in the linear regime"),
    "dominant_mode_celerity": ("m s-1", "phase speed of that mode from the same fit, + down"),
    "dominant_mode_linear_growth_rate": ("s-1", "semi-discrete linear theory: growth rate of the fastest branch at that mode"),
    "t_final": ("s", "last stored time of the run"),
    "linear_growth_rate": ("s-1", "linear theory: growth rate of the fastest mode"),
    "linear_wavelength_over_D": ("1", "linear theory: wavelength of the fastest mode over D"),
    "linear_celerity": ("m s-1", "linear theory: phase speed of the fastest mode, + down"),
    "band_kD_low": ("1", "linear theory: lower edge of the unstable band, kD"),
    "band_kD_high": ("1", "linear theory: upper edge of the unstable band, kD"),
}
#: --linear: name -> (units, long name)
LINEAR_DIAGNOSTICS = {
    "growth_rate": ("s-1", "growth rate of the fastest mode"),
    "wavelength_over_D": ("1", "wavelength of the fastest mode over D"),
    "fastest_kD": ("1", "wavenumber of the fastest mode times D"),
    "celerity": ("m s-1", "phase speed of the fastest mode, + down"),
    "celerity_over_v0": ("1", "phase speed of the fastest mode over v_0"),
    "at_long_wave_end": ("1", "1 when the growth rate peaks at the smallest kD sampled (no interior maximum)"),
    "band_kD_low": ("1", "lower edge of the unstable band, kD (NaN: stable)"),
    "band_kD_high": ("1", "upper edge of the unstable band, kD (NaN: stable)"),
    "n_bands": ("1", "number of separate unstable bands"),
}
_TIMING = {
    "setup_time": ("setup_s", "s", "model build in the worker (kernel compile or cache load)"),
    "run_time": ("run_s", "s", "integration wall time"),
    "task_time": ("total_s", "s", "wall time of the whole task"),
}
STATUSES = ("complete", "stopped", "failed", "invalid", "pending")
#: every sweep: name -> (units, long name)
_RECORD = {
    "status": ("1", "outcome of the run"),
    "message": ("1", "why the run ended (or the validation error)"),
    "run_id": ("1", "SHA-256 (16 hex digits) of the validated case; runs/ID.json"),
}
_RETRIES = {"retries": ("1", "reschedules after a worker died (-1: unknown)")}


def sweep_dataset(spec, points, records: dict, mode: str = "full", wall_s: float | None = None,
                  interrupted: bool = False):
    """Assemble the Dataset of a sweep from its points and run records.

    Parameters
    ----------
    spec : SweepSpec
    points : list of Point
        ``spec.points()``.
    records : dict
        Run id -> record (``status``, ``message``, ``diagnostics``, ``timing``,
        ``retries``).  A valid point without a record is ``pending``.
    mode : {"full", "linear"}
    """
    import xarray as xr

    from ..io import file_attributes, key_coordinate, table_variables

    dims = [d.name for d in spec.dims]
    shape = spec.shape
    table = DIAGNOSTICS if mode == "full" else LINEAR_DIAGNOSTICS
    status = np.full(shape, "pending", dtype=object)
    message = np.full(shape, "", dtype=object)
    run_id = np.full(shape, "", dtype=object)
    data = {name: np.full(shape, np.nan) for name in table}
    timing = {name: np.full(shape, np.nan) for name in _TIMING}
    retries = np.full(shape, -1, dtype=np.int32)
    for p in points:
        i = p.index
        if p.error is not None:
            status[i], message[i] = "invalid", p.error
            continue
        run_id[i] = p.run_id
        rec = records.get(p.run_id)
        if rec is None:
            continue
        status[i], message[i] = rec.get("status", "failed"), rec.get("message", "")
        retries[i] = int(rec.get("retries", -1))
        for name in table:
            value = rec.get("diagnostics", {}).get(name)
            if value is not None:
                data[name][i] = float(value)
        for name, (src, _, _) in _TIMING.items():
            value = rec.get("timing", {}).get(src)
            if value is not None:
                timing[name][i] = float(value)
    coords = {}
    for d in spec.dims:
        if d.zipped:
            coords[d.name] = (d.name, np.arange(d.size), {"long_name": f"index along the zip group {d.name}"})
            for key, values in d.values.items():
                coords[split_key(key)[1]] = (d.name, *key_coordinate(key, values))
        else:
            key, values = next(iter(d.values.items()))
            coords[d.name] = (d.name, *key_coordinate(key, values))
    variables = table_variables(_RECORD, dims, {"status": status, "message": message, "run_id": run_id})
    variables.update(table_variables(table, dims, data))
    if mode == "full":
        variables.update(table_variables(_RETRIES, dims, {"retries": retries}))
        variables.update(table_variables({name: (units, long_name) for name, (_, units, long_name) in _TIMING.items()},
                                         dims, timing))
    counts = {s: int((status == s).sum()) for s in STATUSES}
    attrs = file_attributes(spec.base, "sweep")
    attrs.update({
        "title": f"granpde sweep {spec.name} ({mode}) of case {spec.base.name}",
        "sweep_mode": mode,
        "sweep_file": str(spec.path) if spec.path is not None else "",
        "sweep_text": spec.text,
        "base_case_file": str(spec.base_path),
        "sweep_dims": " ".join(dims),
        # the swept keys' variables, in sweep order (what granpde plot draws against)
        "sweep_keys": " ".join(d.name if not d.zipped else " ".join(split_key(k)[1] for k in d.keys) for d in spec.dims),
        "interrupted": int(interrupted),
        **{f"n_{s}": n for s, n in counts.items()},
    })
    if wall_s is not None:
        attrs["wall_time_s"] = float(wall_s)
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def write_dataset(ds, path) -> Path:
    """Write a sweep Dataset as CF netCDF (:func:`granpde.io.write_dataset`; see the module notes)."""
    from ..io import write_dataset as write_cf

    out = ds.copy()
    codes = np.zeros(ds["status"].shape, dtype=np.int8)
    for i, name in enumerate(STATUSES):
        codes[ds["status"].values == name] = i
    out["status"] = (ds["status"].dims, codes, {**ds["status"].attrs, "flag_values": np.arange(len(STATUSES), dtype=np.int8),
                                                "flag_meanings": " ".join(STATUSES)})
    for name in list(out.coords):
        if out[name].dtype == object:
            values = [str(v) for v in out[name].values]
            attrs = {**out[name].attrs, "values": " ".join(values)}
            if name in out.dims:
                out = out.assign_coords({name: (name, np.arange(len(values)), attrs)})
            else:
                out = out.drop_vars(name).assign({name: (out[name].dims, np.asarray(values, dtype=object), attrs)})
    import dask

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    for var in out.data_vars.values():
        if var.dtype == object:  # fixed-width characters: CF-1.8 has no variable-length strings
            var.encoding["dtype"] = "S1"
    # with a distributed client open, xarray would lock the file through the
    # scheduler (a round trip per write, stuck when the scheduler is)
    with dask.config.set(scheduler="synchronous"):
        return write_cf(out, path)


def open_sweep(path):
    """Open ``DIR/sweep.nc`` with ``status`` and string axes as strings again."""
    import xarray as xr

    ds = xr.load_dataset(path)
    meanings = ds["status"].attrs.get("flag_meanings", "").split()
    if meanings and ds["status"].dtype.kind in "iu":
        names = np.asarray(meanings, dtype=object)[ds["status"].values]
        attrs = {k: v for k, v in ds["status"].attrs.items() if not k.startswith("flag_")}
        ds["status"] = (ds["status"].dims, names, attrs)
    for name in list(ds.coords):
        if "values" in ds[name].attrs and name in ds.dims:
            ds = ds.assign_coords({name: (name, np.asarray(ds[name].attrs["values"].split(), dtype=object),
                                          ds[name].attrs)})
    return ds
