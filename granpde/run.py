"""Running a case: set-up, pre-flight, the stepping under signal control, the file, the outcome.

:func:`simulate` is assembled from parts that each do one thing:

- :class:`SignalGuard`: SIGINT/SIGTERM handlers that, once stepping, only set
  the run's stop flag (:class:`granpde.solvers.control.RunControl`); the step
  loops poll it between steps or between chunks of compiled steps, so a
  signal is honoured within about :data:`granpde.solvers.control.CHUNK_SECONDS`
  at any grid size.  During set-up (before the file exists) a signal stops
  at once.
- :func:`_prepare`, :func:`_open_writer`, :func:`_drive`: set-up (model,
  solver, pre-flight, compilation), the file (opened only after everything
  that can refuse the run), the stepping under py-pde's controller.
- :func:`preflight`: steps, memory and a rough wall time before the first
  step (step cost measured on the compiled right-hand side); refuses absurd
  runs (:class:`CaseError`, exit 2) unless ``force``.
- :class:`StateRecorder` (py-pde tracker): stores every output time in memory
  and in the :class:`granpde.io.NetCDFWriter`.
- :func:`outcome`: maps how the stepping ended to ``(status, reason)``.
- :class:`Progress`: simulated time, rate and ETA (a ``\\r`` line on a
  terminal, a line every few seconds otherwise).

File names: a run that ends ``complete`` or ``stopped`` (a diagnosed
non-physical state or a solver failure) is moved to its final name; an
``interrupted`` one, and one whose process was killed (``status =
"running"``), stays ``NAME.part`` and is continued by :func:`resume`.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time as _time
from dataclasses import dataclass
from pathlib import Path

import netCDF4
import numpy as np
import pde
from pde.trackers.base import TrackerBase
from pde.trackers.interrupts import FixedInterrupts

from ._version import command_line
from .case import Case, text_with_overrides
from .closures import K_FORCE
from .io import (
    BOUNDARY_VARIABLES,
    NetCDFWriter,
    being_written,
    dataset_from_arrays,
    global_attributes,
    parse_overrides_text,
    utc_stamp,
)
from .model import GranularFlowPDE
from .parameters import CaseError, coerce
from .solvers import SOLVERS, NonPhysicalState, control, make_solver, next_step, resume_step
from .solvers.checks import StalledRun, check_state

__all__ = ["simulate", "resume", "warm_up", "kernels_cached", "RunStopped", "StateRecorder", "SignalGuard", "Progress", "preflight",
           "Estimate", "EXIT_STATUS", "find_run"]

#: exit status of ``granpde run`` for a run stopped by a signal (128 + signal number, the shell's convention)
EXIT_STATUS = {"SIGINT": 130, "SIGTERM": 143}


class RunStopped(RuntimeError):
    """The run ended before t_end.

    Attributes
    ----------
    dataset : xarray.Dataset or None
        Every state reached (None when stopped before the first).
    path : Path or None
        The file holding them.
    status : str
        ``"interrupted"`` (a signal) or ``"stopped"`` (non-physical state, solver failure).
    signal : str or None
        ``"SIGINT"`` / ``"SIGTERM"`` for an interrupted run.
    cause : BaseException or None
        What the stepping raised, if anything (a non-physical state, a solver failure, or the machine's:
        ``MemoryError``, ``OSError``).
    """

    def __init__(self, message, dataset=None, path=None, status="stopped", signal=None, cause=None):
        super().__init__(message)
        self.dataset = dataset
        self.path = path
        self.status = status
        self.signal = signal
        self.cause = cause


# ------------------------------------------------------------------ signals
class SignalGuard:
    """SIGINT and SIGTERM set the stop flag of ``ctl`` while the guard is active.

    During set-up (``ctl.immediate``: compilation, pre-flight; no file yet)
    and on a second signal the handler raises :class:`KeyboardInterrupt`
    instead (a stop at once).  A signal the parent process set
    to be ignored (a background job of a non-interactive shell) stays ignored,
    and outside the main thread nothing is installed.
    """

    SIGNALS = ("SIGINT", "SIGTERM")

    def __init__(self, ctl: control.RunControl, say: bool = False):
        self.ctl = ctl
        self.say = say
        self.previous: dict[int, object] = {}

    def _handle(self, signum, frame):
        name = signal.Signals(signum).name
        if self.ctl.stop is not None:
            raise KeyboardInterrupt(name)
        self.ctl.request_stop(name)
        if self.ctl.immediate:
            raise KeyboardInterrupt(name)
        if self.say:  # os.write: print() is not reentrant and may be running
            os.write(2, f"\ngranpde: {name}: stopping after the current step (again to force)\n".encode())

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        for name in self.SIGNALS:
            num = getattr(signal, name)
            prev = signal.getsignal(num)
            if prev is signal.SIG_IGN:
                continue
            self.previous[num] = prev
            signal.signal(num, self._handle)
        return self

    def __exit__(self, *exc):
        for num, prev in self.previous.items():
            signal.signal(num, prev)
        self.previous.clear()
        return False


# ----------------------------------------------------------------- progress
def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    if s < 60:
        return f"{s:.0f} s" if s >= 10 else f"{s:.1f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


class Progress:
    """Readable progress: simulated time with units, rate in simulated s per wall s, ETA.

    Parameters
    ----------
    t_start, t_end : float
        Simulated span, s.
    stream : file, optional
        Default ``sys.stderr``.
    tty : bool, optional
        One ``\\r``-rewritten line (a terminal) or a line every ``every`` s
        (a log file); default: ``stream.isatty()``.
    every : float
        Seconds between two lines when not a terminal.

    Notes
    -----
    The rate is measured over the last :attr:`window` s of wall time (the
    first chunk of a run may include compilation).
    """

    window = 10.0

    def __init__(self, t_start: float = 0.0, t_end: float = 0.0, stream=None, tty: bool | None = None,
                 every: float = 10.0):
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else bool(tty)
        self.every = float(every)
        self.set_span(t_start, t_end)
        self.open_line = False

    def set_span(self, t_start: float, t_end: float) -> None:
        """The simulated span, s (known once the case is)."""
        self.t_start, self.t_end = float(t_start), float(t_end)
        self.samples: list[tuple[float, float]] = []
        self.last = -math.inf

    def note(self, text: str) -> None:
        """A line of its own (ends a pending ``\\r`` line)."""
        self._end_line()
        print(f"granpde: {text}", file=self.stream, flush=True)

    def start(self, t: float) -> None:
        """Stepping starts at simulated time t: the rate is measured from the first report on
        (the first step may include compilation or a Jacobian's set-up)."""
        self.samples = []

    def rate(self, t: float, now: float) -> float:
        """Simulated s per wall s over the last :attr:`window` s (nan before two samples)."""
        self.samples.append((now, t))
        while len(self.samples) > 2 and now - self.samples[1][0] >= self.window:
            self.samples.pop(0)
        w0, t0 = self.samples[0]
        return (t - t0) / (now - w0) if now > w0 and t > t0 else math.nan

    def line(self, t: float, rate: float) -> str:
        span = self.t_end - self.t_start
        frac = (t - self.t_start) / span if span > 0 else 1.0
        eta = (self.t_end - t) / rate if rate > 0 else math.nan
        speed = f"{rate:.3g} simulated s per wall s, ETA {_duration(eta)}" if rate > 0 else "measuring speed"
        return f"t = {t:.6g} s of {self.t_end:.6g} s ({100 * frac:.1f} %), {speed}"

    def update(self, t: float) -> None:
        now = _time.perf_counter()
        rate = self.rate(float(t), now)
        if self.tty:
            print(f"\r{self.line(t, rate)}\x1b[K", end="", file=self.stream, flush=True)
            self.open_line = True
        elif now - self.last >= self.every and rate > 0:
            self.last = now
            print(f"granpde: {self.line(t, rate)}", file=self.stream, flush=True)

    def _end_line(self) -> None:
        if self.open_line:
            print(file=self.stream, flush=True)
            self.open_line = False

    def close(self) -> None:
        self._end_line()


# ---------------------------------------------------------------- pre-flight
#: right-hand-side evaluations per step (for the wall-time estimate; the
#: others' steps are set by their tolerances)
RHS_PER_STEP = {"euler": 1, "pypde-euler": 1, "rk4": 4, "pypde-rk4": 4, "etdrk4": 4,
                "pypde-implicit": 2, "pypde-crank-nicolson": 2}


def available_memory() -> float:
    """Memory the run may use, bytes (``MemAvailable``, else the physical memory)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return math.inf


@dataclass
class Estimate:
    """What a run will cost (rough: set-up, output and the machine's load are not in it)."""

    steps: int | None  #: None for tolerance-driven solvers
    dt: float | None
    frames: int
    memory: float  #: bytes
    step_seconds: float | None  #: measured rhs cost times rhs per step
    wall_seconds: float | None

    def text(self, solver: str) -> str:
        steps = (f"{self.steps:.3g} {solver} steps of {self.dt:.3g} s" if self.steps is not None
                 else f"{solver}: steps set by the tolerances")
        wall = f", about {_duration(self.wall_seconds)} of stepping" if self.wall_seconds is not None else ""
        per = f" ({self.step_seconds * 1e3:.3g} ms per step, measured right-hand side)" if self.step_seconds else ""
        return f"pre-flight: {steps}, {self.frames} stored states, about {self.memory / 2**20:.0f} MiB{wall}{per}"


def _memory(model, case, frames: int) -> float:
    nf, n = len(model.fields), case.domain.points
    state = nf * n * 8.0
    # frames kept by the recorder, then stacked once for the Dataset (and P from p)
    total = 3 * frames * state
    name = case.solver.name
    if name == "etdrk4":
        total += 8 * (n // 2 + 1) * nf * nf * 16 + 20 * state
    elif name in ("rodas4", "rodas5p", "scipy-bdf"):
        dense = model.scheme == "spectral" or any(t.filtered for t in model.family.terms)
        nnz = (nf * n) ** 2 if dense else nf * nf * 5 * n
        # pattern, values, CSC copies and the LU fill of the cell-major band
        total += 4 * 12 * nnz + 8 * 12 * nf * 10 * n + 12 * state
    else:
        total += 12 * state
    return total


def preflight(model, case, dt, t_start: float, u: np.ndarray, force: bool = False) -> Estimate:
    """Estimate steps, memory and wall time; refuse an absurd run.

    Raises
    ------
    CaseError
        Naming the key to change, when the steps exceed ``solver.max_steps``
        or the memory exceeds ``solver.max_memory`` of what is available;
        not when ``force``.
    """
    span = case.output.t_end - t_start
    frames = stored_count(t_start, case.output.t_end, case.output.interval)
    spec = SOLVERS[case.solver.name]
    steps = math.ceil(span / dt * (1 - 1e-12)) if spec.fixed_step and dt else None
    memory = _memory(model, case, frames)
    if not force:
        if steps is not None and steps > case.solver.max_steps:
            raise CaseError(
                f"solver.max_steps: the run needs {steps:.3g} steps of {dt:.3g} s ({case.solver.name}), more than "
                f"solver.max_steps = {case.solver.max_steps:.3g}; use a stiff solver (solver.name = etdrk4 or rodas4), "
                f"fewer domain.points or a shorter output.t_end, or pass --force to run anyway"
            )
        avail = available_memory()
        if memory > case.solver.max_memory * avail:
            raise CaseError(
                f"domain.points: the run needs about {memory / 2**30:.3g} GiB, more than solver.max_memory = "
                f"{case.solver.max_memory:g} of the {avail / 2**30:.3g} GiB available; use fewer domain.points, "
                f"a longer output.interval or a shorter output.t_end, or pass --force to run anyway"
            )
    step_seconds = wall = None
    per = RHS_PER_STEP.get(case.solver.name)
    if per is not None and steps is not None:
        x = np.ascontiguousarray(u, dtype=float)
        model.rhs(x)  # compiled (or loaded) before timing
        reps, start = 0, _time.perf_counter()
        while reps < 3 or (_time.perf_counter() - start < 0.02 and reps < 1000):
            model.rhs(x)
            reps += 1
        step_seconds = per * (_time.perf_counter() - start) / reps
        wall = step_seconds * steps
    return Estimate(steps, dt, frames, memory, step_seconds, wall)


# ------------------------------------------------------------------ recorder
class StateRecorder(TrackerBase):
    """Stores the state at every output time and checks that it is physical.

    A non-finite value, P <= 0 or a compactness outside [0, c_max) stops the run
    (py-pde ``StopIteration``) with a message naming the time, the place and
    the quantity; the offending state is not stored, so the last stored state
    is the last good one.  After storing, it polls the run control (the stop
    point of solvers that do not poll themselves).

    ``step``: a callable giving the adaptive solver's proposed next step at the
    time of a stored state (:func:`granpde.solvers.next_step`), written with it
    (``solver_step``) when the writer keeps it; None for solvers that carry none.
    """

    def __init__(self, interrupts, model: GranularFlowPDE, writer: NetCDFWriter | None = None, step=None,
                 stored_until: float | None = None):
        super().__init__(interrupts=interrupts)
        self.model = model
        self.writer = writer
        self.step = step
        #: a resumed run's last stored time: its first interrupt, there to absorb py-pde's first call (which
        #: fires an interrupt up to half py-pde's step early, as the uninterrupted run's t = 0 output does),
        #: is not stored again
        self.stored_until = stored_until
        self.times: list[float] = []
        self.states: list[np.ndarray] = []
        #: the open tube's boundary record (fluxes and their integrals) per stored time
        self.records: list[dict] = []
        self.problem: str | None = None

    def handle(self, field, t: float) -> None:
        if self.stored_until is not None and t <= self.stored_until:
            return
        data = field.data
        problem = check_state(self.model, data, t)
        if problem is not None:
            self.problem = problem
            raise StopIteration(problem)
        self.store(t, data)
        try:
            control.poll(t)
        except control.Stalled as err:  # the state just stored says where the solution is hard
            raise StalledRun.at(self.model, err, t, data) from None

    def store(self, t: float, data: np.ndarray) -> None:
        self.times.append(float(t))
        cells = np.array(self.model.cells(data), copy=True)
        self.states.append(cells)
        record = self.model.boundary_record(data) if self.model.boundary == "open" else None
        if record is not None:
            self.records.append(record)
        if self.writer is not None:
            self.writer.append(t, cells, record, step=self.step() if self.step is not None else None)


def _solver_info(case, dt) -> dict:
    s = case.solver
    return {"name": s.name, "dt": dt if dt is not None else "adaptive", "rtol": s.rtol, "atol": s.atol}


def stored_count(t_start: float, t_end: float, interval: float) -> int:
    """The number of :func:`output_times` (start included), counted without making them (an absurd
    interval must be refused by the memory it would take, not take it)."""
    n = math.floor((t_end - t_start) / interval * (1 + 1e-12))
    if n < 0:
        return 1
    return n + 1 + (1 if t_start + interval * n < t_end - 1e-12 * t_end else 0)


def output_times(t_start: float, t_end: float, interval: float, include_start: bool = True,
                 after: float | None = None) -> np.ndarray:
    """Output times on the lattice t_start + i*interval, plus t_end.

    ``after``: only the times beyond it (a resumed run: ``t_start`` is then the first stored time of the
    file, so that the resumed run's output times are the uninterrupted run's to the bit; ``t_start +
    interval * i`` computed from the resume time instead differed in the last bit at most times, and an
    adaptive solver's last step of an interval, shortened to hit it, with them).  A lattice time within
    ``1e-6 interval`` of ``after`` counts as reached (py-pde's adaptive and fixed steppers return the
    time they summed up to, a few ulps or one ``dt_min`` from the lattice).
    """
    n = math.floor((t_end - t_start) / interval * (1 + 1e-12))
    times = t_start + interval * np.arange(0 if include_start else 1, n + 1)
    if after is not None:
        times = times[times > after + 1e-6 * interval]
    if times.size == 0 or times[-1] < t_end - 1e-12 * t_end:
        times = np.append(times, t_end)
    return times


# ------------------------------------------------------------------- outcome
def outcome(ctl: control.RunControl, recorder: StateRecorder, controller, error: BaseException | None,
            t_start: float) -> tuple[str, str]:
    """``(status, reason)`` of a run from how its stepping ended.

    A requested stop wins over whatever the interrupted code raised (an
    exception surfacing from a compiled call, py-pde's own KeyboardInterrupt
    handling): the run was interrupted.
    """
    if ctl.stop is not None:
        return "interrupted", f"interrupted by {ctl.stop}"
    if isinstance(error, NonPhysicalState):  # and StalledRun: the state reached is stored
        return "stopped", str(error)
    if isinstance(error, control.Stalled):  # a solver that does not hand over its state: the last output's is kept
        t_last = recorder.times[-1] if recorder.times else t_start
        return "stopped", f"{error} (the last stored state is at t = {t_last:.6g} s)"
    if isinstance(error, KeyboardInterrupt):  # a SIGINT not delivered through the guard
        return "interrupted", "interrupted by SIGINT"
    if error is not None:
        # the solver's message rarely says when: name the last good output time
        t_last = recorder.times[-1] if recorder.times else t_start
        return "stopped", (f"{type(error).__name__}: {str(error).rstrip('.')} "
                           f"(after t = {t_last:.6g} s, the last stored state)")
    if recorder.problem is not None:
        return "stopped", recorder.problem
    if not controller.info.get("successful", False):
        return "interrupted", controller.info.get("stop_reason", "interrupted")
    return "complete", "reached t_end"


#: generated solver modules next to the kernels (prefix of :func:`granpde.kernels.load_companion`)
COMPANIONS = {"rodas4": "granpde_jac", "rodas5p": "granpde_jac", "etdrk4": "granpde_etd"}
#: the Rosenbrock solvers (granpde.solvers.rodas4: one compiled try, one analytic Jacobian)
ROSENBROCK = ("rodas4", "rodas5p")


def kernels_cached(case) -> bool:
    """Whether numba's on-disk cache holds the machine code of a case's kernels (and of its
    solver's generated loops); else the first call compiles them (seconds to minutes)."""
    from .closures import family
    from .jacobian import module_name, supported
    from .model import kernel_module

    fam = family(case)
    # writes and imports; compiles nothing (and, remembered, generates nothing: model.kernel_module)
    module = kernel_module(fam, case.numerics.scheme, case.domain.boundary)
    cache = Path(module.__file__).parent / "__pycache__"
    found = any(cache.glob(f"{module.__name__}.rhs-*.nbi"))
    if case.solver.name in ROSENBROCK and case.solver.threads > 1:
        # and the parallel kernel module (solver.threads; granpde.solvers.rodas4.parallel_kernels)
        par = kernel_module(fam, case.numerics.scheme, case.domain.boundary, parallel=True)
        found = found and any(cache.glob(f"{par.__name__}.rhs_local-*.nbi"))
    prefix = COMPANIONS.get(case.solver.name)
    if case.solver.name in ROSENBROCK and case.numerics.scheme != "spectral" and case.closure.plug_length == "fixed":
        # the compiled step (granpde.solvers.rodas4.compiled_step_module) on the banded systems (a spectral
        # scheme or the spectral plug-length filter couples every cell: SuperLU and the Python step)
        found = found and any(cache.glob(f"granpde_ros_{module.__name__.rsplit('_', 1)[-1]}_*.nbi"))
    if case.solver.name in ROSENBROCK and case.solver.jacobian in ("auto", "analytic") and not supported(
            fam, case.numerics.scheme, case.domain.boundary, case.domain.points):
        # the analytic Jacobian (granpde.jacobian) instead of the coloured-difference companion
        # (alone, or with the rhs in one pass: rhs_split_jacobian, the compiled loop's)
        jac = module_name(fam, case.numerics.scheme)
        found = found and any(any(cache.glob(f"{jac}.{fn}-*.nbi")) for fn in ("jacobian_local", "rhs_split_jacobian"))
        if (fam.forcing_gradient is not None and case.domain.boundary == "periodic" and case.numerics.scheme != "spectral"
                and case.closure.plug_length == "fixed"):
            # and the compiled adaptive loop (granpde.solvers.rodas4.CompiledLoop) of a held forcing
            found = found and any(cache.glob(f"granpde_rosloop_{module.__name__.rsplit('_', 1)[-1]}_*.nbi"))
        return found
    if prefix is not None:
        found = found and any(cache.glob(f"{prefix}_{module.__name__.rsplit('_', 1)[-1]}_*.nbi"))
    return found


def warm_up(case) -> dict:
    """Compile (or load from the on-disk caches) everything a run of ``case`` calls, by one tiny step.

    numba compiles at the first call, so this is a run of 1e-9 t_end without
    output; it writes nothing outside the kernel and numba caches.  Returns
    ``{"cached_before": bool, "seconds": float}``.
    """
    cached = kernels_cached(case)
    start = _time.perf_counter()
    tau = 1e-9 * case.output.t_end
    try:
        simulate(case.with_overrides({"output.t_end": tau, "output.interval": tau}))
    except RunStopped:  # a first step that fails is the real run's business
        pass
    return {"cached_before": bool(cached), "seconds": _time.perf_counter() - start}


# ------------------------------------------------------------------ simulate
def simulate(case, output=None, overwrite: bool = False, progress=False, initial=None,
             t_start: float = 0.0, force: bool = False, dataset: bool = True, _resume=None):
    """Integrate a case and return its stored states.

    Parameters
    ----------
    case : granpde.Case
    output : str or Path, optional
        netCDF file written incrementally while the run goes on (as
        ``output + ".part"`` until it ends; see the module notes for names).
    overwrite : bool
        Replace an existing output file (and an unfinished ``.part``).
    progress : bool or Progress
        Report set-up, pre-flight, progress and a summary on stderr (or to
        the given :class:`Progress`).
    initial : ndarray, optional
        Initial state (n_fields, N) instead of the case's ``[initial]``.
    t_start : float
        Start time, s.
    force : bool
        Run even when the pre-flight estimate exceeds the case's limits.
    dataset : bool
        Build and return the Dataset (``False``: return None, and ``RunStopped.dataset`` is None; for
        ``granpde run``, which only writes the file: building it imported dask through xarray, 0.6 s).

    Returns
    -------
    xarray.Dataset or None
        Variables ``P`` (Pa), ``p``, ``v`` (m/s) [, ``c``] on (time, z).

    Raises
    ------
    RunStopped
        The run ended early (non-physical state, solver failure, signal);
        its ``dataset`` holds what was computed and the file is closed with
        the reason in its ``stop_reason`` attribute.
    CaseError
        Invalid or refused before the first step (no file written).
    """
    if progress is True:
        progress = Progress()
    report = progress or None
    if report is not None:
        report.set_span(t_start, case.output.t_end)
    ctl = control.RunControl(progress=report.update if report is not None else None,
                             stall_rate=case.solver.stall_rate, stall_window=case.solver.stall_window)
    with control.active(ctl), SignalGuard(ctl, say=report is not None):
        try:
            ctl.immediate = True  # set-up: a signal stops at once, nothing is written yet
            if output is not None and _resume is None:
                NetCDFWriter.check_target(output, overwrite)  # before any work
            run = _prepare(case, initial, t_start, force, report, resumed=_resume)
            ctl.poll()
        except (control.Interrupted, KeyboardInterrupt):
            sig = ctl.stop or "SIGINT"
            if report is not None:
                report.close()
            raise RunStopped(f"run interrupted: interrupted by {sig} during set-up (nothing written)",
                             status="interrupted", signal=sig) from None
        ctl.immediate = False
        try:
            writer = _open_writer(run, output, overwrite, _resume)
            return _drive(run, ctl, writer, report, first_output=_resume is None, dataset=dataset,
                          t_first=(_resume or {}).get("t_first"))
        finally:
            if report is not None:
                report.close()


@dataclass
class _Prepared:
    """A run ready to step: model, solver, step, initial state, attributes."""

    case: object
    model: GranularFlowPDE
    solver: object
    dt: float | None
    data: np.ndarray
    t_start: float
    attrs: dict
    wall0: float
    #: the step handed to py-pde's Controller (``dt``, or a resumed py-pde adaptive solver's next step)
    controller_dt: float | None = None


def _prepare(case, initial, t_start, force, report, resumed: dict | None = None) -> _Prepared:
    """Model, solver and step, pre-flight, compilation: everything that can refuse or take long before the file.

    ``resumed``: a resumed run's ``step`` (the adaptive solver's next step stored at ``t_start``) and
    ``t_first`` (the file's first time), handed to the solver (:func:`granpde.solvers.resume_step`).
    """
    wall0 = _time.perf_counter()
    if report is not None and not kernels_cached(case):
        report.note("compiling kernels (first run only)")
    model = GranularFlowPDE(case)
    data = model.initial_data() if initial is None else np.asarray(initial, dtype=float)
    if initial is None:
        # the case's own initial state: a perturbation too large for it (P <= 0, c outside [0, c_max)) is an
        # impossible value of [initial], refused before the file, not a run stopped at t = 0 with no state
        problem = check_state(model, data, t_start)
        if problem is not None:
            raise CaseError(f"initial.modes, initial.noise_amplitude: the initial state is not physical: {problem} "
                            "(amplitudes are relative: p to P_0, v to v_0, c to c_0)")
    if data.shape[1] == model.n_cells < model.n_state:
        # cells only: nothing has crossed the ends yet, the inlet clock starts now
        zero = dict.fromkeys(("air_in", "air_out", "grain_in", "grain_out"), 0.0)
        data = model.with_boundary_columns(data, {**zero, "inlet_clock": t_start})
    # a new run's step is checked against the stability limit at its initial state too; a resumed run's step was
    # checked so when it started, and the uninterrupted run keeps it: not against the state it resumes from (a
    # steepened one has a lower limit: an extended or interrupted run was refused, naming a solver.dt never set)
    solver, dt = make_solver(model, case, data if resumed is None else None)
    est = preflight(model, case, dt, t_start, data, force=force)
    if report is not None:
        report.note(est.text(case.solver.name))
    if hasattr(solver, "warm_up"):  # compile the stepping loop here, not inside the first interval
        solver.warm_up(data, dt)
    attrs = global_attributes(case, _solver_info(case, dt))
    attrs["force"] = float(model.prm[K_FORCE])
    attrs["force_units"] = "m s-2"
    resumed = resumed or {}
    controller_dt = resume_step(solver, dt, step=resumed.get("step"), origin=resumed.get("t_first"))
    return _Prepared(case, model, solver, dt, data, float(t_start), attrs, wall0, controller_dt)


def _open_writer(run: _Prepared, output, overwrite: bool, resume_from: dict | None):
    """The run's netCDF writer (None without output): new, or the resumed file reopened for append."""
    step = SOLVERS[run.case.solver.name].carries_step
    try:
        if resume_from is not None:
            return NetCDFWriter.reopen(resume_from["path"], output, history=resume_from.get("history"),
                                       attrs=resume_from.get("attrs"), step=step, start=resume_from.get("rows"))
        if output is None:
            return None
        return NetCDFWriter(output, run.model.z, run.model.fields, run.attrs, run.case.P0, overwrite=overwrite,
                            boundary=run.model.boundary == "open", step=step)
    except FileExistsError:
        raise
    except OSError as err:  # a place check_target could not see through (a read-only or special file system)
        raise CaseError(f"{output}: cannot write the run file ({err.strerror or err})") from None


def _drive(run: _Prepared, ctl, writer, report, first_output: bool = True, dataset: bool = True,
           t_first: float | None = None):
    """Step under py-pde's controller, close the file with the outcome, return the Dataset or raise RunStopped.

    ``t_first``: a resumed run's first stored time, the origin of its output times' lattice."""
    case, model = run.case, run.model
    if t_first is None:
        times = output_times(run.t_start, case.output.t_end, case.output.interval, include_start=first_output)
        stored_until = None
    else:
        # the resume time as the first interrupt (not stored again): py-pde's first call fires the
        # interrupt within half its step of the start, which would otherwise be the next output time,
        # stored early under the resume time's value (an interval under half py-pde's adaptive step)
        after = output_times(t_first, case.output.t_end, case.output.interval, after=run.t_start)
        times, stored_until = np.concatenate([[run.t_start], after]), run.t_start
    step = (lambda: next_step(run.solver)) if SOLVERS[case.solver.name].carries_step else None
    recorder = StateRecorder(FixedInterrupts(times), model, writer, step=step, stored_until=stored_until)
    # the run ends at its last output time: t_end, or the lattice time within 1e-12 t_end of it (0.35 with
    # interval 0.05 is 7 * 0.05 = 0.35000000000000003), so that a run stopped at such a t_end holds the state
    # that the run to a later t_end has there, and --resume continues it to the bit
    controller = pde.Controller(run.solver, t_range=(run.t_start, float(times[-1])), tracker=[recorder])
    if report is not None:
        report.start(run.t_start)
    wall = _time.perf_counter()
    error = None
    try:
        controller.run(model.state_from_data(run.data), dt=run.controller_dt)
    except NonPhysicalState as err:
        error = err
        # the last good state (one step before the problem) joins the record
        if not recorder.times or err.t_good > recorder.times[-1]:
            recorder.store(err.t_good, err.u_good)
    except (Exception, KeyboardInterrupt) as err:  # solver failure or a stop: keep what was computed
        error = err
    status, reason = outcome(ctl, recorder, controller, error, run.t_start)
    extra = {"wall_time_s": _time.perf_counter() - wall,
             "t_final": recorder.times[-1] if recorder.times else run.t_start}
    frames = writer.n_times if writer is not None else len(recorder.times)
    path = writer.close(status, reason, **extra) if writer is not None else None
    attrs = {**run.attrs, "status": status, "stop_reason": reason, **extra}
    ds = (dataset_from_arrays(recorder.times, recorder.states, model.z, model.fields, attrs, case.P0, recorder.records)
          if recorder.times and dataset else None)
    if report is not None:
        where = f" in {path}" if path is not None else ""
        report.note(f"{status}: {frames} stored states up to t = {extra['t_final']:.6g} s{where} "
                    f"({_duration(_time.perf_counter() - run.wall0)} wall)")
    if status != "complete":
        raise RunStopped(f"run {status}: {reason}", dataset=ds, path=path, status=status,
                         signal=ctl.stop if status == "interrupted" else None, cause=error)
    return ds


# -------------------------------------------------------------------- resume
#: the open tube's boundary variables that are the state's extra columns (the first five of BOUNDARY_VARIABLES)
_STATE_COLUMNS = tuple(BOUNDARY_VARIABLES)[:5]


def find_run(path) -> tuple[Path, Path]:
    """``(file to read, final name)`` of a run named ``RUN.nc`` or ``RUN.nc.part``.

    ``RUN.nc`` finds ``RUN.nc.part`` when only that exists (a killed or
    interrupted run); both existing is ambiguous and refused.
    """
    path = Path(path)
    if path.name.endswith(".part"):
        final = path.with_name(path.name[: -len(".part")])
        if not path.exists():
            raise CaseError(f"{path}: no such run file")
        return path, final
    part = path.with_name(path.name + ".part")
    if path.exists() and part.exists():
        raise CaseError(f"{path}: both {path.name} and {part.name} exist; resume one of them by its full name")
    if part.exists():
        return part, path
    if path.exists():
        return path, path
    raise CaseError(f"{path}: no such run file (nor {part.name})")


def _complete_record(nc, fields, i: int) -> bool:
    """Whether stored time ``i`` of an open run file has its time and every state row written and finite."""
    names = ["time", *fields, *(name for name in _STATE_COLUMNS if name in nc.variables)]
    for name in names:
        row = nc[name][i]
        if np.ma.getmaskarray(row).any() or not np.all(np.isfinite(np.ma.getdata(row))):
            return False
    return True


def resume(path, progress=False, t_end: float | None = None, force: bool = False, dataset: bool = True,
           stall: dict | None = None):
    """Continue a run from the last state stored in its file.

    The case is rebuilt from the file's ``case_json`` attribute (every key, as
    validated); the run goes on from the last stored time and appends to the
    same file, which ends at its final name when the run completes.  The
    result is bit-identical to the uninterrupted run's, for every registered
    solver, adaptive ones included (docs/robustness.md, *Resume is exact*):
    the state is stored in float64 (the open tube's inlet clock and boundary
    integrals with it); the output times are the uninterrupted run's lattice,
    from the file's first time (:func:`output_times`); the adaptive solvers'
    proposed next step, stored at every output time (``solver_step``), is
    handed back (:func:`granpde.solvers.resume_step`); granpde's euler/rk4
    count their steps from the file's first time.  Not bit-identical: a file
    without ``solver_step`` (written before issue 17 session 10; the adaptive
    controller then starts from its initial guess, within the tolerances), and
    a run stopped at a ``t_end`` that is not an output time of the longer run.
    Everything is checked before the file is opened for writing: a
    refused resume leaves it byte-identical.

    Parameters
    ----------
    path : str or Path
        ``RUN.nc`` (finds ``RUN.nc.part``) or ``RUN.nc.part``.
    t_end : float, optional
        A new ``output.t_end`` beyond the stored one: continue a finished or
        stopped run further (recorded in ``history``, ``case_json``, ``case_text`` and ``overrides``).
    stall : dict, optional
        New values of the stall guard, ``{"stall_rate": R, "stall_window": S}``
        (either): a run the guard stopped goes on under another guard or
        none (``stall_rate`` 0); recorded in ``history``, ``case_json``, ``case_text`` and ``overrides``.

    Returns
    -------
    xarray.Dataset
        The newly computed states (from the resume time on).
    """
    source, final = find_run(path)
    if being_written(source):
        raise CaseError(f"{source}: another process is writing it (the run is still going?); let it end or stop it "
                        "(Ctrl-C, SIGTERM) before resuming")
    try:
        with netCDF4.Dataset(source) as nc:
            status = nc.getncattr("status")
            values = json.loads(nc.getncattr("case_json"))
            text = nc.getncattr("case_text")
            name = nc.getncattr("case_name")
            applied = nc.getncattr("overrides") if "overrides" in nc.ncattrs() else ""
            fields = [f for f in ("p", "v", "c") if f in nc.variables]
            n = len(nc.dimensions["time"])
            # the last complete record: a write cut off (kill -9 or a full disk inside a flush) can leave times
            # whose state rows were never written (fill values, which read as finite 9.97e36 in a masked array)
            while n > 0 and not _complete_record(nc, fields, n - 1):
                n -= 1
            if n == 0:
                raise CaseError(f"{source}: holds no stored state to resume from")
            t_first, t_last = float(nc["time"][0]), float(nc["time"][n - 1])
            u_last = np.array([np.asarray(nc[f][n - 1, :], dtype=float) for f in fields])
            # the adaptive solver's proposed next step at t_last (files before issue 17 session 10 have none)
            step = float(np.ma.filled(nc["solver_step"][n - 1], np.nan)) if "solver_step" in nc.variables else math.nan
            step = step if math.isfinite(step) and step > 0 else None
            if "grain_in" in nc.variables:
                # the open tube: the state's extra columns, stored as they were
                record = {name: float(nc[name][n - 1]) for name in _STATE_COLUMNS}
                u_last = GranularFlowPDE.with_boundary_columns(u_last, record)
            dt_stored = nc.getncattr("solver_dt") if "solver_dt" in nc.ncattrs() else None
            dt_stored = float(dt_stored) if isinstance(dt_stored, (float, np.floating)) else None
    except (OSError, KeyError, AttributeError, ValueError) as err:
        raise CaseError(f"{source}: not a granpde run file that can be resumed ({err})") from None
    if not np.all(np.isfinite(u_last)):
        raise CaseError(f"{source}: its last stored state is not finite; nothing to resume from")
    history = f"{utc_stamp()} {command_line()} (resumed at t = {t_last!r} s"
    changed: dict = {}  # the keys this resume changes, as overrides of the case as run so far
    if t_end is not None:
        if not t_end > t_last:
            raise CaseError(f"output.t_end: must exceed the last stored time {t_last:.6g} s to continue, got {t_end}")
        values = {**values, "output": {**values.get("output", {}), "t_end": float(t_end)}}
        history += f", continued to t_end = {float(t_end)!r} s"
        changed["output.t_end"] = float(t_end)
    if stall:
        stall = {key: coerce("solver", key, value) for key, value in stall.items()}  # checked and typed, naming the key
        values = {**values, "solver": {**values.get("solver", {}), **stall}}
        history += ", " + ", ".join(f"solver.{k} = {v!r}" for k, v in stall.items())
        changed.update({f"solver.{k}": v for k, v in stall.items()})
    history += ")"
    if t_end is None and status == "complete":
        raise CaseError(f"{source}: run is already complete (status = complete); "
                        f"continue it with --set output.t_end=T beyond {t_last:.6g} s")
    case = Case(values, text=text, name=name)
    if case.solver.dt is None and isinstance(dt_stored, float):
        # the step of the interrupted run (its default was set by the state it
        # started from, not by the state it resumes from)
        case = Case({**values, "solver": {**values.get("solver", {}), "dt": dt_stored}}, text=text, name=name)
    if not fields:
        raise CaseError(f"{source}: holds no state variables (p, v, c) to resume from")
    attrs = None
    if changed:
        # the file's provenance says what the run now is: the case text with the new values written in
        # (text_with_overrides, as for --set) and the overrides list with them, beside case_json
        listed = {**parse_overrides_text(applied), **{k: json.dumps(v) for k, v in changed.items()}}
        attrs = {"case_json": json.dumps(case.as_dict()), "case_text": text_with_overrides(text, changed),
                 "overrides": "; ".join(f"{k}={v}" for k, v in listed.items())}
    return simulate(case, output=final, progress=progress, initial=u_last, t_start=t_last, force=force,
                    dataset=dataset, _resume={"path": source, "history": history, "attrs": attrs, "step": step,
                                              "t_first": t_first, "rows": n})
