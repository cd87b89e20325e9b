"""Running a case: model + solver + output, returning an xarray Dataset."""

from __future__ import annotations

import json
import math
import signal
import time as _time

import netCDF4
import numpy as np
import pde
from pde.trackers.base import TrackerBase
from pde.trackers.interrupts import FixedInterrupts

from ._version import command_line
from .case import Case
from .closures import K_FORCE
from .io import NetCDFWriter, dataset_from_arrays, global_attributes, utc_stamp
from .model import GranularFlowPDE
from .parameters import CaseError
from .solvers import NonPhysicalState, make_solver
from .solvers.checks import check_state

__all__ = ["RunStopped", "StateRecorder", "resume", "simulate"]


class RunStopped(RuntimeError):
    """The run stopped before t_end; ``dataset`` holds every state reached."""

    def __init__(self, message, dataset=None, path=None):
        super().__init__(message)
        self.dataset = dataset
        self.path = path


class StateRecorder(TrackerBase):
    """Stores the state at every output time and checks that it is physical.

    A non-finite value, P <= 0 or a compactness outside [0, c_max) stops the run
    (py-pde ``StopIteration``) with a message naming the time, the place and
    the quantity; the offending state is not stored, so the last stored state
    is the last good one.
    """

    def __init__(self, interrupts, model: GranularFlowPDE, writer: NetCDFWriter | None = None, stop=None):
        super().__init__(interrupts=interrupts)
        self.model = model
        self.writer = writer
        self.times: list[float] = []
        self.states: list[np.ndarray] = []
        #: the open tube's boundary record (fluxes and their integrals) per stored time
        self.records: list[dict] = []
        self.problem: str | None = None
        self.stop = {"signal": None} if stop is None else stop

    @property
    def signal(self) -> str | None:
        """Name of the signal that asked the run to stop, if any."""
        return self.stop["signal"]

    def handle(self, field, t: float) -> None:
        if self.signal is not None:
            # a signal whose KeyboardInterrupt was swallowed (e.g. inside numba's compiler)
            raise StopIteration(f"interrupted by {self.signal}")
        data = field.data
        problem = check_state(self.model, data, t)
        if problem is not None:
            self.problem = problem
            raise StopIteration(problem)
        self.store(t, data)

    def store(self, t: float, data: np.ndarray) -> None:
        self.times.append(float(t))
        cells = np.array(self.model.cells(data), copy=True)
        self.states.append(cells)
        record = self.model.boundary_record(data) if self.model.boundary == "open" else None
        if record is not None:
            self.records.append(record)
        if self.writer is not None:
            self.writer.append(t, cells, record)


def _solver_info(case, dt) -> dict:
    s = case.solver
    info = {"name": s.name, "dt": dt if dt is not None else "adaptive", "rtol": s.rtol, "atol": s.atol}
    return info


def output_times(t_start: float, t_end: float, interval: float, include_start: bool = True) -> np.ndarray:
    """Output times on the lattice t_start + i*interval, plus t_end."""
    n = math.floor((t_end - t_start) / interval * (1 + 1e-12))
    times = t_start + interval * np.arange(0 if include_start else 1, n + 1)
    if times.size == 0 or times[-1] < t_end - 1e-12 * t_end:
        times = np.append(times, t_end)
    return times


def simulate(case, output=None, overwrite: bool = False, progress: bool = False, initial=None,
             t_start: float = 0.0, _resume_writer=None):
    """Integrate a case and return its stored states.

    Parameters
    ----------
    case : granpde.Case
    output : str or Path, optional
        netCDF file written incrementally while the run goes on.
    overwrite : bool
        Replace an existing output file.
    progress : bool
        Show py-pde's progress bar.
    initial : ndarray, optional
        Initial state (n_fields, N) instead of the case's ``[initial]``.
    t_start : float
        Start time, s.

    Returns
    -------
    xarray.Dataset
        Variables ``P`` (Pa), ``p``, ``v`` (m/s) [, ``c``] on (time, z).

    Raises
    ------
    RunStopped
        The run stopped early (non-physical state, solver failure, signal);
        its ``dataset`` holds what was computed and the file is closed with
        the reason in its ``stop_reason`` attribute.
    """
    model = GranularFlowPDE(case)
    data = model.initial_data() if initial is None else np.asarray(initial, dtype=float)
    if data.shape[1] == model.n_cells < model.n_state:
        # cells only: nothing has crossed the ends yet, the inlet clock starts now
        zero = dict.fromkeys(("air_in", "air_out", "grain_in", "grain_out"), 0.0)
        data = model.with_boundary_columns(data, {**zero, "inlet_clock": t_start})
    solver, dt = make_solver(model, case, data)
    state = model.state_from_data(data)
    info = _solver_info(case, dt)
    attrs = global_attributes(case, info)
    attrs["force"] = float(model.prm[K_FORCE])
    attrs["force_units"] = "m s-2"
    z = model.z
    stop = {"signal": None}
    previous = signal.getsignal(signal.SIGTERM)

    def _sigterm(signum, frame):
        stop["signal"] = "SIGTERM"
        raise KeyboardInterrupt("SIGTERM")

    try:
        signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:  # not in the main thread
        previous = None
    if _resume_writer is not None:
        writer = _resume_writer
    else:
        try:
            writer = NetCDFWriter(output, z, model.fields, attrs, case.P0, overwrite=overwrite,
                                  boundary=model.boundary == "open") if output else None
        except BaseException:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            raise
    t_end = case.output.t_end
    # a resumed run already holds its start state
    times = output_times(t_start, t_end, case.output.interval, include_start=_resume_writer is None)
    recorder = StateRecorder(FixedInterrupts(times), model, writer, stop)
    trackers = [recorder]
    if progress:
        trackers.append("progress")
    controller = pde.Controller(solver, t_range=(t_start, t_end), tracker=trackers)

    wall = _time.perf_counter()
    status, reason = "complete", "reached t_end"
    try:
        controller.run(state, dt=dt)
        if recorder.problem is not None:
            status, reason = "stopped", recorder.problem
        elif recorder.signal is not None:
            status, reason = "interrupted", f"interrupted by {recorder.signal}"
        elif not controller.info.get("successful", False):
            status, reason = "interrupted", controller.info.get("stop_reason", "interrupted")
    except NonPhysicalState as err:
        status, reason = "stopped", str(err)
        # the last good state (one step before the problem) joins the record
        if not recorder.times or err.t_good > recorder.times[-1]:
            recorder.store(err.t_good, err.u_good)
    except KeyboardInterrupt:  # raised outside py-pde's loop (e.g. while compiling)
        status, reason = "interrupted", "User interrupted simulation"
    except Exception as err:  # solver failure: keep what was computed
        if stop["signal"] is not None:
            # SIGTERM's KeyboardInterrupt raised inside a compiled call surfaces as a SystemError
            status, reason = "interrupted", f"interrupted by {stop['signal']}"
        else:
            # the solver's message rarely says when: name the last good output time
            t_last = recorder.times[-1] if recorder.times else t_start
            status, reason = "stopped", f"{type(err).__name__}: {str(err).rstrip('.')} (after t = {t_last:.6g} s, the last stored state)"
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    wall = _time.perf_counter() - wall
    extra = {"wall_time_s": wall, "t_final": recorder.times[-1] if recorder.times else t_start}
    path = writer.close(status, reason, **extra) if writer is not None else None
    attrs.update(status=status, stop_reason=reason, **extra)
    ds = (dataset_from_arrays(recorder.times, recorder.states, z, model.fields, attrs, case.P0, recorder.records)
          if recorder.times else None)
    if status != "complete":
        raise RunStopped(f"run {status}: {reason}", dataset=ds, path=path)
    return ds


def resume(path, progress: bool = False):
    """Continue an unfinished run from the last state stored in its file.

    The case is rebuilt from the file's ``case_json`` attribute (every key, as
    validated), the run goes on from the last stored time and appends to the
    same file.  For fixed-step solvers the result is bit-identical to an
    uninterrupted run: the state is stored in float64 and the step count per
    output interval is the same.

    Returns
    -------
    xarray.Dataset
        The newly computed states (from the resume time on).
    """
    try:
        with netCDF4.Dataset(path) as nc:
            status = nc.getncattr("status")
            values = json.loads(nc.getncattr("case_json"))
            text = nc.getncattr("case_text")
            name = nc.getncattr("case_name")
            fields = [f for f in ("p", "v", "c") if f in nc.variables]
            n = len(nc.dimensions["time"])
            if n == 0:
                raise CaseError(f"{path}: holds no stored state to resume from")
            t_last = float(nc["time"][n - 1])
            u_last = np.array([np.asarray(nc[f][n - 1, :], dtype=float) for f in fields])
            if "grain_in" in nc.variables:
                # the open tube: the state's extra columns, stored as they were
                record = {name: float(nc[name][n - 1]) for name in ("air_in", "air_out", "grain_in", "grain_out", "inlet_clock")}
                u_last = GranularFlowPDE.with_boundary_columns(u_last, record)
            dt_stored = nc.getncattr("solver_dt") if "solver_dt" in nc.ncattrs() else None
            dt_stored = float(dt_stored) if isinstance(dt_stored, (float, np.floating)) else None
    except (OSError, KeyError, AttributeError) as err:
        raise CaseError(f"{path}: not a granpde run file that can be resumed ({err})") from None
    if status == "complete":
        raise CaseError(f"{path}: run is already complete (status = complete)")
    case = Case(values, text=text, name=name)
    if case.solver.dt is None and isinstance(dt_stored, float):
        # the step of the interrupted run (its default was set by the state it
        # started from, not by the state it resumes from)
        case = Case({**values, "solver": {**values.get("solver", {}), "dt": dt_stored}}, text=text, name=name)
    writer = NetCDFWriter(path, None, fields, {}, case.P0, append=True)
    writer.ds.history = f"{writer.ds.history}\n{utc_stamp()} {command_line()} (resumed at t = {t_last!r} s)"
    return simulate(case, progress=progress, initial=u_last, t_start=t_last, _resume_writer=writer)
