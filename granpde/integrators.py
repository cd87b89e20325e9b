"""granpde's own compiled fixed-step integrators, as py-pde solvers.

py-pde builds and numba-compiles a new stepper for every solve (measured here:
about 7 s for its Runge-Kutta stepper on every call, warm or cold).  These
steppers are generated next to the right-hand side in the on-disk kernel
module (:func:`granpde.model.compile_kernels`) and cached by numba, so a
repeated run starts in well under a second.  They check every step for a
non-finite or non-physical state and stop with the last good one.
"""

from __future__ import annotations

import numpy as np
from pde.solvers.base import SolverBase

__all__ = ["STEPPER_SOURCE", "CompiledFixedStepSolver", "NonPhysicalState", "describe_problem", "state_summary"]

#: Source appended to each generated kernel module (after ``rhs``).
STEPPER_SOURCE = '''

@njit(cache=True)
def problem_code(u, prm):
    """0: fine; 1: non-finite; 2: P <= 0; 3: compactness outside [0, c_max)."""
    if not np.all(np.isfinite(u)):
        return 1
    if np.min(u[0]) <= -1.0:
        return 2
    if u.shape[0] > 2:
        # the granular pressure Pi0 c/(c_max - c) changes sign past c_max
        if np.min(u[2]) < 0.0 or np.max(u[2]) >= prm[_c.K_CMAX]:
            return 3
    return 0


@njit(cache=True)
def step_euler(u, dt, prm, mult, dz):
    return u + dt * rhs(u, prm, mult, dz)


@njit(cache=True)
def step_rk4(u, dt, prm, mult, dz):
    k1 = rhs(u, prm, mult, dz)
    k2 = rhs(u + (0.5 * dt) * k1, prm, mult, dz)
    k3 = rhs(u + (0.5 * dt) * k2, prm, mult, dz)
    k4 = rhs(u + dt * k3, prm, mult, dz)
    return u + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# One loop per method, not a loop taking the step function as an argument:
# numba cannot cache a function that receives a dispatcher.
@njit(cache=True)
def advance_euler(u, dt, n, prm, mult, dz):
    prev = u.copy()
    for i in range(n):
        prev[:] = u
        u = step_euler(u, dt, prm, mult, dz)
        code = problem_code(u, prm)
        if code:
            return u, prev, i, code
    return u, prev, n, 0


@njit(cache=True)
def advance_rk4(u, dt, n, prm, mult, dz):
    prev = u.copy()
    for i in range(n):
        prev[:] = u
        u = step_rk4(u, dt, prm, mult, dz)
        code = problem_code(u, prm)
        if code:
            return u, prev, i, code
    return u, prev, n, 0
'''

#: fixed-step methods available in the generated module: name -> (function, order)
METHODS = {"euler": ("advance_euler", 1), "rk4": ("advance_rk4", 4)}


class NonPhysicalState(RuntimeError):
    """A step produced a non-finite or non-physical state.

    Attributes
    ----------
    t_good : float
        Time of the last good state, s.
    u_good : ndarray
        The last good state, shape (n_fields, N).
    """

    def __init__(self, message, t_good, u_good):
        super().__init__(message)
        self.t_good = t_good
        self.u_good = u_good


_QUANTITY = {1: "non-finite value", 2: "pressure P <= 0", 3: "compactness outside [0, c_max)"}


def describe_problem(model, u, code, t) -> str:
    """One line naming the time, the place and the quantity."""
    z = model.grid.axes_coords[0]
    fields = model.fields
    if code == 1:
        bad = ~np.isfinite(u)
        row, i = np.unravel_index(int(np.argmax(bad)), u.shape)
        what = f"non-finite {fields[row]}"
    elif code == 2:
        i = int(np.argmin(u[0]))
        what = f"pressure P = {model.case.P0 * (1 + u[0, i]):.6g} Pa <= 0"
    else:
        c = u[2]
        i = int(np.argmin(c)) if c.min() < 0 else int(np.argmax(c))
        what = f"compactness c = {c[i]:.6g} outside [0, c_max = {model.case.physics.max_compactness:g})"
    return f"{what} at t = {t:.6g} s, z = {z[i]:.6g} m"


def state_summary(model, u: np.ndarray) -> str:
    """Extremes of a state (n_fields, N) that tell why a solver stalls (P, v, c, where).

    Leads with the limit the state is running into, if any: P -> 0 (below
    1e-3 P_0) or c -> c_max (within 1e-4).
    """
    z = model.grid.axes_coords[0]
    i = int(np.argmin(u[0]))
    parts = [f"min P = {model.case.P0 * (1 + u[0, i]):.6g} Pa at z = {z[i]:.4g} m"]
    lead = "pressure P -> 0: " if 1 + u[0, i] < 1e-3 else ""
    j = int(np.argmax(np.abs(u[1])))
    parts.append(f"max |v| = {abs(u[1, j]):.4g} m/s at z = {z[j]:.4g} m")
    if u.shape[0] > 2:
        k = int(np.argmax(u[2]))
        cmax = model.case.physics.max_compactness
        parts.append(f"max c = {u[2, k]:.7g} at z = {z[k]:.4g} m, {cmax - u[2, k]:.2g} below c_max = {cmax:g}")
        lead = lead or ("compactness c -> c_max: " if cmax - u[2, k] < 1e-4 else "")
    return lead + ", ".join(parts)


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

    def make_stepper(self, state, dt=None):
        if dt is None:
            raise ValueError("CompiledFixedStepSolver needs a time step")
        model = self.pde
        advance = getattr(model.kernels, METHODS[self.method][0])
        prm, mult, dz = model.prm, model.mult, model.dz
        self.info.update(dt=float(dt), steps=0, dt_adaptive=False, stochastic=False)

        # Steps are counted from the first call, so that splitting an interval
        # (e.g. by the progress tracker) never changes the number of steps.
        origin = {}

        def stepper(state, t_start, t_end):
            t0 = origin.setdefault("t0", t_start)
            done_before = self.info["steps"]
            n = max(1, round((t_end - t0) / dt) - done_before)
            u, prev, done, code = advance(np.ascontiguousarray(state.data), dt, n, prm, mult, dz)
            self.info["steps"] += done
            if code:
                t_bad = t0 + (done_before + done + 1) * dt
                raise NonPhysicalState(describe_problem(model, u, code, t_bad), t0 + (done_before + done) * dt, prev)
            state.data[:] = u
            return t0 + self.info["steps"] * dt

        return stepper
