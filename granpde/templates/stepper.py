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
    turns a code into a message.  Element loops rather than np.all/np.min/np.max
    (each of those is a generic implementation numba types and compiles anew
    in every kernel module: most of this function's cold compile).
    """
    nf, m = u.shape
    for r in range(nf):
        for j in range(m):
            if not np.isfinite(u[r, j]):
                return 1
    n = m - N_EXTRA  # the cells (the extra columns are flux integrals)
    for j in range(n):
        if u[_c.I_P, j] <= -1.0:
            return 2
    if nf > _c.I_C:
        # the granular pressure Pi0 c/(c_max - c) changes sign past c_max
        for j in range(n):
            if u[_c.I_C, j] < 0.0 or u[_c.I_C, j] >= prm[_c.K_CMAX]:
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
    u = u.copy()
    prev = u.copy()
    for i in range(n):
        _s.copy_into(prev, u)
        k = rhs(u, prm, mult, dz)
        _s.axpy_into(u, u, dt, k)
        code = problem_code(u, prm)
        if code:
            return u, prev, i, code
    return u, prev, n, 0


@njit(cache=True)
def advance_rk4(u, dt, n, prm, mult, dz):
    """``n`` classical Runge-Kutta steps of ``dt``; returns as :func:`advance_euler`.

    The stages are element loops (u + (dt/2) k1, ..., u + (dt/6)(k1 + 2 k2 + 2 k3 + k4),
    the same sums in the same order as the array expressions they replace: numba
    compiles each array expression as a kernel of its own).
    """
    u = u.copy()
    prev = u.copy()
    nf, m = u.shape
    x = np.empty((nf, m))
    half = 0.5 * dt
    sixth = dt / 6.0
    for i in range(n):
        _s.copy_into(prev, u)
        k1 = rhs(u, prm, mult, dz)
        _s.axpy_into(x, u, half, k1)
        k2 = rhs(x, prm, mult, dz)
        _s.axpy_into(x, u, half, k2)
        k3 = rhs(x, prm, mult, dz)
        _s.axpy_into(x, u, dt, k3)
        k4 = rhs(x, prm, mult, dz)
        for r in range(nf):
            for j in range(m):
                u[r, j] = u[r, j] + sixth * (k1[r, j] + 2.0 * k2[r, j] + 2.0 * k3[r, j] + k4[r, j])
        code = problem_code(u, prm)
        if code:
            return u, prev, i, code
    return u, prev, n, 0
