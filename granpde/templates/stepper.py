"""Fixed-step loops (Euler, RK4) and the admissibility check, appended to every kernel module.

Template: :func:`granpde.kernels.template` uses the text after the marker
line, appended to the generated kernel module after ``rhs``.  The lines above the marker only name, for linters and editors,
what the generated module provides.
"""

import numpy as np
from numba import njit

from granpde import closures as _c
from granpde import stencils as _s

rhs = None  # generated: du/dt of the enabled terms
N_EXTRA = 0  # generated: state columns after the cells (the open tube's boundary-flux integrals)

# --- template ---
@njit(cache=True)
def problem_code(u, prm):
    """Admissibility of a state, stated once for every solver.

    0: admissible; 1: non-finite; 2: P <= 0 (p <= -1); 3: compactness
    outside [0, c_max).  :func:`granpde.solvers.checks.describe_problem`
    turns a code into a message.
    """
    if not np.all(np.isfinite(u)):
        return 1
    n = u.shape[1] - N_EXTRA  # the cells (the extra columns are flux integrals)
    if np.min(u[_c.I_P, :n]) <= -1.0:
        return 2
    if u.shape[0] > _c.I_C:
        # the granular pressure Pi0 c/(c_max - c) changes sign past c_max
        if np.min(u[_c.I_C, :n]) < 0.0 or np.max(u[_c.I_C, :n]) >= prm[_c.K_CMAX]:
            return 3
    return 0


# One loop per method with its step written in it, not a loop taking the
# step function as an argument: numba cannot cache a function that receives a
# dispatcher.  Not a separate step function either: numba re-optimises the
# whole linked right-hand side for every compiled entry point, so each extra
# one costs a second or two of compilation per kernel variant.
@njit(cache=True)
def advance_euler(u, dt, n, prm, mult, dz):
    """``n`` forward-Euler steps of ``dt``; stops at the first inadmissible state.

    Returns (u, prev, steps, code): the last state, the one before it, the
    steps taken and :func:`problem_code` of the last state (0: all admissible).
    """
    prev = u.copy()
    for i in range(n):
        _s.copy_into(prev, u)
        u = u + dt * rhs(u, prm, mult, dz)
        code = problem_code(u, prm)
        if code:
            return u, prev, i, code
    return u, prev, n, 0


@njit(cache=True)
def advance_rk4(u, dt, n, prm, mult, dz):
    """``n`` classical Runge-Kutta steps of ``dt``; returns as :func:`advance_euler`."""
    prev = u.copy()
    for i in range(n):
        _s.copy_into(prev, u)
        k1 = rhs(u, prm, mult, dz)
        k2 = rhs(u + (0.5 * dt) * k1, prm, mult, dz)
        k3 = rhs(u + (0.5 * dt) * k2, prm, mult, dz)
        k4 = rhs(u + dt * k3, prm, mult, dz)
        u = u + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        code = problem_code(u, prm)
        if code:
            return u, prev, i, code
    return u, prev, n, 0
