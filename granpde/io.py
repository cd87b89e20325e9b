"""netCDF output: one metadata table, one attributes builder, an incremental writer, Dataset I/O.

Every file granpde writes (run, dispersion, verify, sweep) carries the global
attributes of :func:`file_attributes` (CF header, provenance: the case text
as run, the command line, versions with the git revision, dates) and follows
CF-1.8 (:data:`CONVENTIONS`): units on every variable, time as "seconds since"
the run's start, no ``_FillValue`` on coordinates, no string coordinates, no
variable names that differ only in case.  A run has dimensions ``time``
(unlimited) and ``z``; every variable carries ``units`` and ``long_name`` from
:data:`VARIABLES`.  Stored times are written and flushed to disk in blocks, at
least every :data:`FLUSH_SECONDS` of wall time (and when the file is closed; a
file's first state at once), so an interrupted or stopped run keeps everything up
to its last output time and a killed one (``kill -9``) all but the last
~FLUSH_SECONDS of them, and at least its first state, so it can be resumed; ``status``
says how the run ended ("running", "complete", "interrupted", "stopped").  The run of an adaptive
solver that carries its step over output intervals (``SolverSpec.carries_step``) also stores
``solver_step`` (time): the step it tries next, which ``--resume`` hands back (the run is then
continued to the bit); it is the resume's, not a result, and not in :func:`dataset_from_arrays`.
"""

from __future__ import annotations

import datetime
import functools
import json
import math
import os
import platform
import subprocess
import time
from pathlib import Path

import netCDF4
import numba
import numpy as np
import pde
import scipy

from ._version import __version__, command_line

__all__ = [
    "BOUNDARY_VARIABLES",
    "CONVENTIONS",
    "FILE_KINDS",
    "VARIABLES",
    "NetCDFWriter",
    "being_written",
    "check_axis_order",
    "command_line",
    "file_attributes",
    "global_attributes",
    "granpde_version",
    "key_coordinate",
    "open_run",
    "overrides_text",
    "parse_overrides_text",
    "table_variables",
    "time_units",
    "variable_attrs",
    "versions",
    "write_dataset",
]

#: wall time, s, that stored states may wait in :class:`NetCDFWriter`'s buffer before they are written
#: and flushed (one netCDF write and ``sync`` per output time cost ~1.5 ms of wall time: 0.45 s of the
#: shipped plug train's 301 outputs; docs/benchmarks.md, issue 17 session 5)
FLUSH_SECONDS = 0.5

#: the CF version the files declare: the newest that both cfchecks (4.1 knows up to
#: CF-1.8) and the IOOS compliance checker check; nothing of CF-1.9/1.10 is used
CONVENTIONS = "CF-1.8"

#: what the ``granpde_file`` attribute says a file is
FILE_KINDS = ("run", "dispersion", "verify", "sweep", "regime")

#: name -> (units, long_name, standard_name or None); the time units get the run's epoch (:func:`time_units`)
VARIABLES = {
    "time": ("s", "time since the start of the run", "time"),
    "z": ("m", "position along the tube, positive downwards", None),
    # not "P": CF names must differ by more than case from "p"
    "pressure": ("Pa", "air pressure P", "air_pressure"),
    "p": ("1", "relative air-pressure perturbation P/P_0 - 1", None),
    "v": ("m s-1", "grain speed, positive downwards", None),
    "c": ("1", "grain compactness (solid volume fraction)", None),
    # (time): the adaptive solver's state that carries over output intervals (granpde.solvers.next_step), what
    # `granpde run --resume` hands back so that the resumed run is the uninterrupted one to the bit; NaN before
    # the solver's first step
    "solver_step": ("s", "step size the adaptive time integrator tries next", None),
}

#: the open tube's boundary record, one value per stored time (granpde.boundary):
#: name -> (units, long_name); the first five are the state's extra columns as they are
BOUNDARY_VARIABLES = {
    "air_in": ("m", "air entered through z = 0 since t = 0, as volume at P_0 per unit tube area"),
    "air_out": ("m", "air left through z = L since t = 0, as volume at P_0 per unit tube area"),
    "grain_in": ("m", "grain (solid) volume entered through z = 0 since t = 0, per unit tube area"),
    "grain_out": ("m", "grain (solid) volume left through z = L since t = 0, per unit tube area"),
    "inlet_clock": ("s", "clock of the inlet signal"),
    "grain_flux_in": ("kg s-1", "grain mass flow rate through z = 0"),
    "grain_flux_out": ("kg s-1", "grain mass flow rate through z = L"),
    "air_flux_in": ("m3 s-1", "air volume flow rate (at P_0) through z = 0, downwards"),
    "air_flux_out": ("m3 s-1", "air volume flow rate (at P_0) through z = L, downwards"),
    "P_outlet": ("Pa", "air pressure on the outlet face z = L"),
}

#: derived scalar attributes stored with every run: attribute -> (unit, description)
DERIVED = {
    "v0": ("m s-1", "basic grain speed 4W/(c rho_s pi D^2)"),
    "B1": ("m2 s-1", "Darcy pressure diffusivity at P_0"),
    "c_s": ("m s-1", "acoustic speed of the air-grain mixture"),
    "t_d": ("s", "Stokes fall time 18 mu_a/(g d rho_s)"),
    "P0": ("Pa", "basic pressure"),
    "D": ("m", "tube diameter"),
    "darcy_drag": ("s-1", "Darcy drag rate Lambda = mu_a/(rho_s c_0 K(c_0)) of the air on the grains"),
    "air_weight_share": ("1", "share phi of the weight carried by the basic state's mean air-pressure gradient "
                              "(physics.air_weight_share, or from physics.air_lag)"),
}


_TITLES = {
    "run": "granpde run of case {}",
    "dispersion": "granpde linear dispersion of case {}",
    "verify": "granpde verify: linear growth rates of case {}",
    "sweep": "granpde sweep of case {}",
    "regime": "granpde regime map of the plug-train closure (base case {})",
}

@functools.cache
def granpde_version() -> str:
    """The package version; run from a git checkout, with ``+g<revision>`` and ``.dirty`` if modified."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return __version__
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
                             capture_output=True, text=True, timeout=20)
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return __version__
    if rev.returncode != 0:
        return __version__
    dirty = ".dirty" if status.returncode != 0 or status.stdout.strip() else ""
    return f"{__version__}+g{rev.stdout.strip()}{dirty}"


def _utc_now() -> datetime.datetime:
    return datetime.datetime.now(datetime.UTC).replace(microsecond=0)


def utc_stamp(now: datetime.datetime | None = None) -> str:
    """``YYYY-MM-DDThh:mm:ssZ`` (the form of ``date_created`` and of each ``history`` line)."""
    return f"{now or _utc_now():%Y-%m-%dT%H:%M:%SZ}"


def time_units(start: datetime.datetime) -> str:
    """CF time units with the run's start as the epoch: ``seconds since YYYY-MM-DD hh:mm:ss``."""
    return f"seconds since {start:%Y-%m-%d %H:%M:%S}"


def run_time_units(attrs: dict) -> str:
    """Time units of a run: seconds since its ``date_created`` (now if absent)."""
    try:
        start = datetime.datetime.strptime(attrs["date_created"], "%Y-%m-%dT%H:%M:%SZ")
    except (KeyError, ValueError):
        start = _utc_now()
    return time_units(start)


def versions() -> dict[str, str]:
    """Versions of granpde and the libraries that produced a file (CF-valid attribute names)."""
    return {
        "granpde_version": granpde_version(),
        "py_pde_version": pde.__version__,
        "numpy_version": np.__version__,
        "scipy_version": scipy.__version__,
        "numba_version": numba.__version__,
        "netCDF4_version": netCDF4.__version__,
        "python_version": platform.python_version(),
    }


def overrides_text(overrides: dict) -> str:
    """The ``overrides`` attribute: ``key=JSON value`` per override, joined by ``"; "``."""
    return "; ".join(f"{k}={json.dumps(v)}" for k, v in overrides.items())


def parse_overrides_text(text: str) -> dict[str, str]:
    """The ``overrides`` attribute back as ``{key: JSON text of the value}``, in order (:func:`overrides_text`)."""
    out = {}
    for item in text.split("; ") if text else []:
        key, sep, value = item.partition("=")
        if sep:
            out[key] = value
    return out


def file_attributes(case, kind: str, now: datetime.datetime | None = None, **extra) -> dict:
    """The global attributes every file granpde writes carries.

    Parameters
    ----------
    case : granpde.Case
        The case as run (overrides applied).
    kind : str
        One of :data:`FILE_KINDS` (stored as ``granpde_file``; ``granpde plot`` reads it).
    now : datetime, optional
        Creation time (UTC); default now.
    **extra
        Further attributes, appended.

    Returns
    -------
    dict
        CF header (``Conventions``, ``title``, ``institution``, ``source``,
        ``references``, ``history`` = date and the full command line,
        ``date_created``), provenance (``case_name``, ``case_text``: the text
        that was run with the overrides applied and listed, ``case_json``,
        ``overrides``, ``host``, versions with the git revision), the closure
        choices and the derived scalars (with ``<name>_units``).
    """
    if kind not in FILE_KINDS:
        raise ValueError(f"kind: one of {', '.join(FILE_KINDS)}, got {kind!r}")
    stamp = utc_stamp(now)
    overrides = getattr(case, "overrides", {}) or {}
    attrs = {
        "Conventions": CONVENTIONS,
        "title": _TITLES[kind].format(case.name),
        "institution": "granpde",
        "source": "granpde 1D two-phase model (Franklin & Zambrano 2015) on py-pde",
        "references": "E. M. Franklin and C. A. Zambrano, J. Braz. Soc. Mech. Sci. Eng. 37, 1507-1513 (2015)",
        "history": f"{stamp} {command_line()}",
        "date_created": stamp,
        "granpde_file": kind,
        "host": platform.node(),
        "case_name": case.name,
        "case_text": case.text or "",
        # every key as validated (overrides applied): what --resume rebuilds the case from
        "case_json": json.dumps(case.as_dict()),
        "overrides": overrides_text(overrides),
        "closure_model": case.closure.model,
        "wall_stress_sign": case.closure.wall_stress_sign,
        "coefficients": case.closure.coefficients,
        "plug_length": case.closure.plug_length,
        "forcing_mode": case.forcing.mode,
        "numerics_scheme": case.numerics.scheme,
    }
    attrs.update(versions())
    for key, (unit, _) in DERIVED.items():
        attrs[key] = float(getattr(case, key))
        attrs[f"{key}_units"] = unit
    attrs.update(extra)
    return attrs


def global_attributes(case, solver_info: dict, now: datetime.datetime | None = None) -> dict:
    """Attributes of a run: :func:`file_attributes` plus the solver settings and the run's status."""
    attrs = file_attributes(case, "run", now=now, status="running", stop_reason="")
    for key, value in solver_info.items():
        attrs[f"solver_{key}"] = "none" if value is None else value
    return attrs


def variable_attrs(table: dict, name: str) -> dict:
    """CF attributes of ``name`` from a metadata table ``name -> (units, long_name[, standard_name])``.

    Every table of variables a granpde file holds (:data:`VARIABLES`,
    :data:`BOUNDARY_VARIABLES`, the regime map's and the sweep's) goes
    through here, so each variable gets ``units`` and ``long_name`` the same way.
    """
    units, long_name, *rest = table[name]
    attrs = {"units": units, "long_name": long_name}
    if rest and rest[0]:
        attrs["standard_name"] = rest[0]
    return attrs


def table_variables(table: dict, dims, data: dict) -> dict:
    """``{name: (dims, data[name], attrs)}`` for every name of ``table`` (:func:`variable_attrs`): Dataset variables."""
    return {name: (tuple(dims), data[name], variable_attrs(table, name)) for name in table}


def key_coordinate(key: str, values) -> tuple[np.ndarray, dict]:
    """A case key's values as a coordinate (regime maps, sweeps): ``(array, attrs)``.

    ``units`` and ``long_name`` come from the parameter table
    (:data:`granpde.parameters.PARAMETERS`; ``"1"`` for dimensionless,
    boolean and text keys), ``granpde_key`` names the key; booleans are
    stored as 0/1 (int8), text as Python strings (:func:`write_dataset` and
    the sweep writer keep strings off coordinates).
    """
    from .parameters import PARAMETERS, split_key

    section, name = split_key(key)
    par = PARAMETERS[section][name]
    arr = np.asarray(list(values))
    if arr.dtype.kind == "b":
        arr = arr.astype(np.int8)
    elif arr.dtype.kind in "US":
        arr = arr.astype(object)
    units = (par.unit or "1") if par.kind in ("float", "int") else "1"
    return arr, {"units": units, "long_name": par.description, "granpde_key": key}


def check_axis_order(where: str, values, hint: str = "") -> None:
    """Refuse (:class:`granpde.parameters.CaseError` naming ``where``) the values of an axis that will be
    a coordinate variable (a sweep's or regime map's axis: :func:`key_coordinate`) unless they are strictly
    increasing or strictly decreasing, as CF (section 5) asks of a coordinate variable; strings are stored
    as an index, so any order of them is kept.  ``hint``: appended to the message."""
    from .parameters import CaseError

    values = list(values)
    if len(values) < 2 or any(isinstance(v, str) for v in values):
        return
    d = np.diff(np.asarray(values, dtype=float))
    if not ((d > 0).all() or (d < 0).all()):
        raise CaseError(f"{where}: values must be strictly increasing or decreasing (the axis is a coordinate of "
                        f"the file, which CF requires to be monotonic), got {values!r}{hint}")


def write_dataset(ds, path) -> Path:
    """Write a Dataset (dispersion, verify, sweep) as CF netCDF, via ``path.part`` moved into place.

    Coordinates get no ``_FillValue`` (CF 2.5.1), 64-bit integers are stored
    as 32-bit ones (CF-1.8 has none); strings must not be coordinates (keep
    them in attributes).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    encoding = {name: {"_FillValue": None} for name in ds.coords}
    for name, var in ds.variables.items():
        # CF-1.8 knows no 64-bit integers; granpde's integers (mode numbers, branches, counts) are small
        if var.dtype == np.int64:
            encoding.setdefault(name, {})["dtype"] = "int32"
    ds.to_netcdf(tmp, encoding=encoding)
    tmp.replace(path)
    return path


def being_written(path) -> bool:
    """Whether another process holds ``path`` open for writing: HDF5 (netCDF-4) takes an exclusive ``flock``
    on a file it writes (unless ``HDF5_USE_FILE_LOCKING=FALSE``), so a shared one cannot be had.  False
    where there is no such file or no ``flock`` (not POSIX)."""
    try:
        import fcntl
    except ImportError:
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:  # a file system without flock: not known
        return False
    finally:
        os.close(fd)  # (closing releases the shared lock)
    return False


class NetCDFWriter:
    """Append states to a CF netCDF file, one ``time`` record per call.

    Parameters
    ----------
    path : str or Path
        Final file name.  The file is written under ``path + ".part"`` and
        moved into place by :meth:`close` when the run ended (``complete``,
        or ``stopped`` with its reason); an ``interrupted`` run stays
        ``.part`` to be resumed.  A final name never holds a half-written file.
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
    flush_seconds : float
        Appended states are kept in memory and written (then ``sync``) as one block
        once this much wall time has passed since the last write, and at :meth:`close`.
    step : bool
        Keep ``solver_step`` (time): the adaptive solver's proposed next step at every stored
        time (:data:`VARIABLES`; NaN, the variable's ``_FillValue``, where there is none yet).
    """

    def __init__(self, path, z, fields, attrs, P0, overwrite=False, boundary=False, flush_seconds=FLUSH_SECONDS,
                 step=False):
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.fields = tuple(fields)
        self.P0 = float(P0)
        self.boundary = bool(boundary)
        self.check_target(self.path, overwrite)
        if overwrite:  # replaced: the old complete file must not stand next to an unfinished new one
            self.path.unlink(missing_ok=True)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        ds = netCDF4.Dataset(self.part, "w", format="NETCDF4")
        ds.createDimension("time", None)
        ds.createDimension("z", len(z))
        for name in ("time", "z"):
            var = ds.createVariable(name, "f8", (name,))
            self._describe(var, name)
            var.axis = "T" if name == "time" else "Z"
        ds["time"].units = run_time_units(attrs)
        ds["time"].calendar = "proleptic_gregorian"
        ds["z"].positive = "down"
        ds["z"][:] = z
        names = ("pressure",) + self.fields if "p" in self.fields else self.fields
        for name in names:
            var = ds.createVariable(name, "f8", ("time", "z"), zlib=True, complevel=1)
            self._describe(var, name)
        if self.boundary:
            for name in BOUNDARY_VARIABLES:
                var = ds.createVariable(name, "f8", ("time",))
                var.setncatts(variable_attrs(BOUNDARY_VARIABLES, name))
        for key, value in attrs.items():
            setattr(ds, key, value)
        self.ds = ds
        self.step = bool(step)
        if self.step:
            self._create_step()
        self._start_buffer(flush_seconds)
        ds.sync()

    def _start_buffer(self, flush_seconds=FLUSH_SECONDS):
        self.flush_seconds = float(flush_seconds)
        self._buffer: list[tuple[float, np.ndarray, dict | None, float]] = []
        self._last_flush = time.monotonic()
        # times completely written; a block is written from here, so a flush that failed part-way
        # is redone in place (not appended after its partial copy)
        self._written = len(self.ds.dimensions["time"])

    @staticmethod
    def _describe(var, name):
        for key, value in variable_attrs(VARIABLES, name).items():
            setattr(var, key, value)

    def _create_step(self):
        if "solver_step" not in self.ds.variables:  # (a file from before it existed gets it on resume: NaN before)
            var = self.ds.createVariable("solver_step", "f8", ("time",), fill_value=np.nan)
            self._describe(var, "solver_step")

    @property
    def n_times(self) -> int:
        """Stored times, written or still in the buffer."""
        return self._written + len(self._buffer)

    def append(self, t: float, data: np.ndarray, record: dict | None = None, step: float | None = None) -> None:
        """Store the cells ``data`` (n_fields, N) at time ``t``; written and flushed with the others
        once :attr:`flush_seconds` have passed since the last write (:meth:`flush`).  The first
        state of a file (its t = 0) is written at once: a run killed before its second output time
        can then still be resumed.

        ``record``: the open tube's :data:`BOUNDARY_VARIABLES` at that time; ``step``: the adaptive
        solver's proposed next step (``solver_step``; None: NaN), kept when the writer keeps it.
        """
        self._buffer.append((float(t), np.array(data, dtype=float, copy=True), dict(record) if record else None,
                             math.nan if step is None else float(step)))
        if self._written == 0 or time.monotonic() - self._last_flush >= self.flush_seconds:
            self.flush()

    def flush(self) -> None:
        """Write the buffered states (one block per variable) and sync the file."""
        if self._buffer:
            i = self._written
            k = len(self._buffer)
            block = np.array([b[1] for b in self._buffer])
            self.ds["time"][i : i + k] = np.array([b[0] for b in self._buffer])
            for row, name in enumerate(self.fields):
                self.ds[name][i : i + k, :] = block[:, row]
            if "p" in self.fields:
                self.ds["pressure"][i : i + k, :] = self.P0 * (1.0 + block[:, self.fields.index("p")])
            records = [b[2] for b in self._buffer]
            if records[0] is not None:
                for name in records[0]:
                    self.ds[name][i : i + k] = np.array([r[name] for r in records], dtype=float)
            if self.step:
                self.ds["solver_step"][i : i + k] = np.array([b[3] for b in self._buffer])
            self.ds.sync()
            self._written, self._buffer = i + k, []
        self._last_flush = time.monotonic()

    @staticmethod
    def check_target(path, overwrite: bool = False) -> None:
        """Refuse (:class:`FileExistsError`) to write over a run, finished or not, unless ``overwrite``;
        refuse (:class:`granpde.parameters.CaseError`) a name that is a directory, or in a place that is not
        a writable directory (checked on the nearest existing folder, without creating one)."""
        from .parameters import CaseError

        path = Path(path)
        part = path.with_name(path.name + ".part")
        if path.is_dir() or part.is_dir():
            raise CaseError(f"{path if path.is_dir() else part}: is a directory; name the run file (-o DIR/NAME.nc)")
        folder = path.absolute().parent
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
            raise CaseError(f"{path}: cannot write the run file there ({folder} is not a writable directory)")
        for name in (part, path):
            if being_written(name):
                # even with --overwrite: HDF5 truncates the file before it finds the lock, which destroyed the
                # running run's file and then failed this one
                raise CaseError(f"{name}: another process is writing it (a run still going?); stop that run "
                                "first or write elsewhere (-o)")
        if overwrite:
            return
        if path.exists():
            raise FileExistsError(f"{path}: exists; pass --overwrite (overwrite=True) to replace it")
        if part.exists():
            raise FileExistsError(f"{part}: an unfinished run is there; continue it with granpde run --resume {path} "
                                  f"or pass --overwrite to replace it")

    @classmethod
    def reopen(cls, source, path, history: str | None = None, attrs: dict | None = None,
               step: bool = False, start: int | None = None) -> NetCDFWriter:
        """Append to the run file ``source`` (``path`` or ``path + ".part"``), as ``path + ".part"``.

        Call only after everything that could refuse the run: the file is
        moved and marked ``running`` here.  ``history``: a line added to the
        ``history`` attribute; ``attrs``: global attributes to replace (e.g.
        ``case_json`` of a run continued to a later ``t_end``); ``step``: keep
        ``solver_step`` (created, NaN at the times before, in a file without it); ``start``: the index of
        the first time to write (the file's length by default; the resumed record's successor when later
        records are incomplete: they are written over).
        """
        self = cls.__new__(cls)
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        source = Path(source)
        if source != self.part:
            os.replace(source, self.part)
        self.ds = netCDF4.Dataset(self.part, "a")
        self.fields = tuple(f for f in ("p", "v", "c") if f in self.ds.variables)
        self.boundary = "grain_in" in self.ds.variables
        self.P0 = float(self.ds.getncattr("P0"))
        self.step = bool(step)
        if self.step:
            self._create_step()
        self._start_buffer()
        if start is not None:
            self._written = min(int(start), self._written)
        self.ds.status = "running"
        if history:
            self.ds.history = f"{self.ds.history}\n{history}"
        for key, value in (attrs or {}).items():
            setattr(self.ds, key, value)
        self.ds.sync()
        return self

    def close(self, status: str = "complete", reason: str = "", **attrs) -> Path:
        """Mark the run's status and close; returns where the file now is.

        A run that ended (``complete``, ``stopped``) is moved to its final
        name; an ``interrupted`` one stays ``.part`` (to be resumed).  The buffered states are written first.
        """
        self.flush()
        self.ds.status = status
        self.ds.stop_reason = reason
        for key, value in attrs.items():
            setattr(self.ds, key, value)
        self.ds.close()
        if status == "interrupted":
            return self.part
        os.replace(self.part, self.path)
        return self.path


def open_run(path):
    """Open a run's netCDF as an :class:`xarray.Dataset` (coordinates z in m, time in s since the start).

    Times stay numbers (``decode_times=False``): xarray would turn "seconds
    since <start>" into dates.
    """
    import xarray as xr  # lazily: ``granpde run`` writes with netCDF4 and needs no xarray (0.25-0.35 s of import)

    return xr.open_dataset(path, decode_times=False)


def dataset_from_arrays(times, states, z, fields, attrs, P0, records=None):
    """An in-memory Dataset with the same layout and metadata as the file (without ``solver_step``).

    ``records``: one :data:`BOUNDARY_VARIABLES` dict per time (open tube).
    """
    states = np.asarray(states)
    coords = {
        "time": ("time", np.asarray(times, dtype=float)),
        "z": ("z", np.asarray(z, dtype=float)),
    }
    data_vars = {}
    for row, name in enumerate(fields):
        data_vars[name] = (("time", "z"), states[:, row, :])
    if "p" in fields:
        data_vars["pressure"] = (("time", "z"), P0 * (1.0 + states[:, fields.index("p"), :]))
    if records:
        for name in BOUNDARY_VARIABLES:
            data_vars[name] = (("time",), np.array([r[name] for r in records], dtype=float))
    import xarray as xr

    ds = xr.Dataset(data_vars, coords=coords, attrs=attrs)
    for name in list(ds.variables):
        ds[name].attrs.update(variable_attrs(BOUNDARY_VARIABLES if name in BOUNDARY_VARIABLES else VARIABLES, name))
    ds["time"].attrs.update(units=run_time_units(attrs), calendar="proleptic_gregorian", axis="T")
    ds["z"].attrs.update(positive="down", axis="Z")
    return ds
