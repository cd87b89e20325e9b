"""granpde's own compiled fixed-step integrators, as py-pde solvers.

py-pde builds and numba-compiles a new stepper for every solve (measured here:
about 7 s for its Runge-Kutta stepper on every call, warm or cold).  These
steppers are generated next to the right-hand side in the on-disk kernel
module (:func:`granpde.kernels.compile_kernels`, template ``granpde/templates/stepper.py``) and cached by numba, so a
repeated run starts in well under a second.  They check every step for a
non-finite or non-physical state and stop with the last good one.
"""

from __future__ import annotations

import numpy as np
from pde.solvers.base import SolverBase

from . import control
from .checks import NonPhysicalState, describe_problem

__all__ = ["METHODS", "CompiledFixedStepSolver"]

#: fixed-step methods available in the generated module: name -> (function, order)
METHODS = {"euler": ("advance_euler", 1), "rk4": ("advance_rk4", 4)}


class CompiledFixedStepSolver(SolverBase):
    """Fixed-step explicit integration with granpde's cached compiled steppers.

    Parameters
    ----------
    pde : GranularFlowPDE
    method : {"euler", "rk4"}
        Forward Euler (order 1) or classical Runge-Kutta (order 4).
    """

    name = "granpde-fixed"

    def __init__(self, pde, method: str = "rk4", **kwargs):
        super().__init__(pde, backend="numba")
        self.method = method
        self.info["method"] = method
        #: the time the steps are counted from (None: the first stepper call's start); a resumed run sets
        #: its file's first time (:func:`granpde.solvers.resume_step`)
        self.origin: float | None = None

    def warm_up(self, data, dt) -> None:
        """Compile (or load from the cache) the stepping loop: zero steps from ``data``."""
        model = self.pde
        advance = getattr(model.kernels, METHODS[self.method][0])
        advance(np.ascontiguousarray(data, dtype=float), float(dt), 0, model.prm, model.mult, model.dz)

    def make_stepper(self, state, dt=None):
        if dt is None:
            raise ValueError("CompiledFixedStepSolver needs a time step")
        model = self.pde
        advance = getattr(model.kernels, METHODS[self.method][0])
        prm, mult, dz = model.prm, model.mult, model.dz
        self.info.update(dt=float(dt), steps=0, dt_adaptive=False, stochastic=False)

        # Steps are counted from the first call (from :attr:`origin`, a resumed run's first stored time,
        # when it is set), so that splitting an interval (e.g. by a tracker) never changes the number of
        # steps, and a resumed run's times t0 + steps dt are the uninterrupted run's
        origin = {}

        def stepper(state, t_start, t_end):
            if not origin:
                origin["t0"] = t_start if self.origin is None else float(self.origin)
                origin["n0"] = round((t_start - origin["t0"]) / dt)
            t0 = origin["t0"]
            n0 = origin["n0"]
            n = max(1, round((t_end - t0) / dt) - n0 - self.info["steps"])
            ctl = control.current()
            u, left = np.ascontiguousarray(state.data), n
            # calls of bounded wall time, so that a stop request is seen at any
            # grid size; the state passes through, so the chunking does not
            # change the result
            for k in ctl.chunks(n):
                u, prev, done, code = advance(u, dt, k, prm, mult, dz)
                self.info["steps"] += done
                left -= k
                if code:
                    t_good = t0 + (n0 + self.info["steps"]) * dt
                    raise NonPhysicalState(describe_problem(model, u, code, t_good + dt), t_good, prev)
                if left:
                    ctl.poll(t0 + (n0 + self.info["steps"]) * dt)
            state.data[:] = u
            return t0 + (n0 + self.info["steps"]) * dt

        return stepper
