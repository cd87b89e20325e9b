"""Run control shared by every step loop: stop requests and progress, polled between steps.

A signal handler must not raise while numba code runs (an exception raised
inside a compiled call surfaces as ``SystemError`` or worse), so the run
layer's handlers only call :meth:`RunControl.request_stop`; the step loops
poll the control between steps (Python loops) or between chunks of compiled
steps (:meth:`RunControl.chunks`, each chunk sized from the measured wall
time per step to last at most :data:`CHUNK_SECONDS`) and the poll raises
:class:`Interrupted`.  Outside a run (``current()`` with nothing active) the
control never stops, reports nothing and does not chunk.

A solver may also offer ``warm_up(data, dt)``: compile (or load from numba's
cache) everything its stepper calls, so that the run layer does it during
set-up, where a signal stops the run at once (:attr:`RunControl.immediate`).

Interface for a solver's stepper::

    ctl = control.current()
    for n in ctl.chunks(n_total):      # compiled loop: chunks of n steps
        ...advance n steps...
        ctl.poll(t)                    # raises Interrupted; reports progress
"""

from __future__ import annotations

import collections
import contextlib
import time

__all__ = ["CHUNK_SECONDS", "Interrupted", "RunControl", "Stalled", "current", "active", "poll"]

#: wall time a chunk of compiled steps is sized to, s (a stop waits at most about this long)
CHUNK_SECONDS = 0.2
#: a chunk grows by at most this factor over the last measured one (the first
#: chunk is one step, which may include compilation)
CHUNK_GROWTH = 8
#: seconds between two progress reports
PROGRESS_SECONDS = 0.2


class Interrupted(Exception):
    """A stop was requested (``signal``: e.g. ``"SIGINT"``) and the loop stopped at time ``t``."""

    def __init__(self, signal: str, t: float | None = None):
        at = "" if t is None else f" at t = {t:.6g} s"
        super().__init__(f"interrupted by {signal}{at}")
        self.signal = signal
        self.t = t


class Stalled(Exception):
    """The run simulated less than ``rate * window`` seconds over its last ``window`` seconds of CPU time.

    Attributes
    ----------
    t : float
        Simulated time when the guard fired, s.
    advanced : float
        Simulated time gained over the last ``span`` CPU seconds (at least ``window``), s.
    span : float
        CPU s.
    rate, window : float
        The guard (``solver.stall_rate``, simulated s per CPU s; ``solver.stall_window``, CPU s).
    """

    def __init__(self, t: float, advanced: float, span: float, rate: float, window: float):
        super().__init__(f"stalled: the run advanced {advanced:.3g} s over its last {span:.4g} s of CPU time "
                         f"({advanced / span:.3g} simulated s per CPU s; solver.stall_rate = {rate:g} over "
                         f"solver.stall_window = {window:g} s), at t = {t:.6g} s")
        self.t, self.advanced, self.span, self.rate, self.window = t, advanced, span, rate, window


class RunControl:
    """Stop flag, progress hook and stall guard of one run.

    Parameters
    ----------
    progress : callable, optional
        ``progress(t)`` with the simulated time, s; called from :meth:`poll`
        at most every :data:`PROGRESS_SECONDS`.
    chunk_seconds : float
        Target wall time of one chunk of compiled steps, s.
    stall_rate : float
        Simulated s per CPU s below which :meth:`poll` raises :class:`Stalled`,
        judged over the last ``stall_window`` CPU seconds (0: never).
    stall_window : float
        CPU s.
    clock : callable
        CPU time of the process, s (``time.process_time``; a test passes its own).

    Notes
    -----
    CPU time, not wall time: a run that shares its core with others is slowed
    in wall time, not in CPU time, and should not be stopped for that.  The
    guard keeps samples ``(cpu, t)`` about every ``stall_window / 32`` CPU
    seconds and compares the newest with the newest one at least a window old,
    so it fires at most ~1.03 windows after the rate fell (sooner after a
    deep fall: as soon as the last window's gain is below rate * window).
    """

    def __init__(self, progress=None, chunk_seconds: float = CHUNK_SECONDS, stall_rate: float = 0.0,
                 stall_window: float = 150.0, clock=time.process_time):
        self.progress = progress
        self.chunk_seconds = float(chunk_seconds)
        self.stop: str | None = None
        #: the run layer's signal handler raises KeyboardInterrupt at once
        #: instead of setting the flag (set during set-up: nothing to save yet)
        self.immediate = False
        self._last_report = time.perf_counter()
        self._chunk = 1
        self.stall_rate = float(stall_rate)
        self.stall_window = float(stall_window)
        self._clock = clock
        self._samples: collections.deque[tuple[float, float]] = collections.deque()

    def _check_stall(self, t: float) -> None:
        cpu = self._clock()
        samples = self._samples
        if not samples or cpu - samples[-1][0] >= self.stall_window / 32:
            samples.append((cpu, t))
        while len(samples) > 1 and samples[1][0] <= cpu - self.stall_window:
            samples.popleft()
        cpu0, t0 = samples[0]
        if cpu - cpu0 >= self.stall_window and t - t0 < self.stall_rate * (cpu - cpu0):
            raise Stalled(t, t - t0, cpu - cpu0, self.stall_rate, self.stall_window)

    def request_stop(self, signal: str) -> None:
        """Ask the loops to stop at their next poll (safe from a signal handler: sets a flag)."""
        if self.stop is None:
            self.stop = signal

    def poll(self, t: float | None = None) -> None:
        """Raise :class:`Interrupted` if a stop was requested, :class:`Stalled` if the run is too slow (CPU time);
        report progress now and then."""
        if self.stop is not None:
            raise Interrupted(self.stop, t)
        if self.stall_rate > 0 and t is not None:
            self._check_stall(t)
        if self.progress is not None and t is not None:
            now = time.perf_counter()
            if now - self._last_report >= PROGRESS_SECONDS:
                self._last_report = now
                self.progress(t)

    def chunks(self, n_total: int):
        """Split ``n_total`` compiled steps into calls of at most :attr:`chunk_seconds` each.

        Yields chunk lengths; the wall time between two yields is taken as the
        cost of the chunk just yielded.  The caller polls after each chunk
        and may ``break`` (e.g. on a non-physical state).
        """
        done = 0
        while done < n_total:
            want = self._chunk
            k = min(want, n_total - done)
            start = time.perf_counter()
            yield k
            per_step = (time.perf_counter() - start) / k
            done += k
            # resize from a full chunk, or from a short one that shows the full
            # one would be too long (the first chunk may include compilation);
            # the size carries over to the next output interval
            if k == want or per_step * want > self.chunk_seconds:
                target = self.chunk_seconds / per_step if per_step > 0 else want * CHUNK_GROWTH
                self._chunk = max(1, min(int(target), want * CHUNK_GROWTH))


class _Idle(RunControl):
    """The control outside a run: never stops, reports nothing, does not chunk."""

    def request_stop(self, signal: str) -> None:  # no run to stop
        pass

    def chunks(self, n_total: int):
        yield n_total


_IDLE = _Idle()
_ACTIVE: list[RunControl] = []


def current() -> RunControl:
    """The control of the run in progress (an idle one outside runs)."""
    return _ACTIVE[-1] if _ACTIVE else _IDLE


@contextlib.contextmanager
def active(ctl: RunControl):
    """Make ``ctl`` the current control for the duration of a ``with`` block."""
    _ACTIVE.append(ctl)
    try:
        yield ctl
    finally:
        _ACTIVE.remove(ctl)


def poll(t: float | None = None) -> None:
    """``current().poll(t)``."""
    current().poll(t)
