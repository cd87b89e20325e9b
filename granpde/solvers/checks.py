"""Admissible states: what every solver checks, and how a problem is reported.

The check itself is compiled once, ``problem_code(u, prm)`` in the kernel
module (``granpde/templates/stepper.py``): 0 for an admissible state, 1 for a
non-finite value, 2 for P <= 0, 3 for a compactness outside [0, c_max).  The
compiled loops call it every step; :func:`check_state` calls the same function
from Python for the solvers whose loops are not granpde's.
"""

from __future__ import annotations

import numpy as np

from ..closures import I_C, I_P, I_V

__all__ = ["NonPhysicalState", "SolverError", "StalledRun", "check_state", "describe_problem", "front_summary",
           "state_summary"]


class SolverError(RuntimeError):
    """A solver cannot run the case as asked (message states why)."""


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


class StalledRun(NonPhysicalState):
    """The stall guard fired (:class:`granpde.solvers.control.Stalled`): the state is admissible, the steps too small.

    ``t_good``, ``u_good``: the state reached, kept as the run's last one.
    """

    @classmethod
    def at(cls, model, guard, t: float, u: np.ndarray, prefix: str = "") -> StalledRun:
        """The guard's message (``guard``, a ``Stalled``) with ``prefix`` (e.g. the solver and its last step), the
        sharpest front and the extremes of the state ``u`` reached at ``t`` (kept as a copy)."""
        u = np.array(u, dtype=float, copy=True)
        return cls(f"{prefix}{guard}; the sharpest front: {front_summary(model, u)}; {state_summary(model, u)}", t, u)


def describe_problem(model, u, code, t) -> str:
    """One line naming the time, the place and the quantity."""
    u = model.cells(u)  # the open tube's extra columns are flux integrals, not cells
    z = model.z
    fields = model.fields
    if code == 1:
        bad = ~np.isfinite(u)
        row, i = np.unravel_index(int(np.argmax(bad)), u.shape)
        what = f"non-finite {fields[row]}"
    elif code == 2:
        i = int(np.argmin(u[I_P]))
        what = f"pressure P = {model.case.P0 * (1 + u[I_P, i]):.6g} Pa <= 0"
    else:
        c = u[I_C]
        i = int(np.argmin(c)) if c.min() < 0 else int(np.argmax(c))
        what = f"compactness c = {c[i]:.6g} outside [0, c_max = {model.case.physics.max_compactness:g})"
    return f"{what} at t = {t:.6g} s, z = {z[i]:.6g} m"


def state_summary(model, u: np.ndarray) -> str:
    """Extremes of a state (n_fields, N) that tell why a solver stalls (P, v, c, where).

    Leads with the limit the state is running into, if any: P -> 0 (below
    1e-3 P_0) or c -> c_max (within 1e-4).
    """
    u = model.cells(u)
    z = model.z
    i = int(np.argmin(u[I_P]))
    parts = [f"min P = {model.case.P0 * (1 + u[I_P, i]):.6g} Pa at z = {z[i]:.4g} m"]
    lead = "pressure P -> 0: " if 1 + u[I_P, i] < 1e-3 else ""
    j = int(np.argmax(np.abs(u[I_V])))
    parts.append(f"max |v| = {abs(u[I_V, j]):.4g} m/s at z = {z[j]:.4g} m")
    if u.shape[0] > I_C:
        k = int(np.argmax(u[I_C]))
        cmax = model.case.physics.max_compactness
        parts.append(f"max c = {u[I_C, k]:.7g} at z = {z[k]:.4g} m, {cmax - u[I_C, k]:.2g} below c_max = {cmax:g}")
        lead = lead or ("compactness c -> c_max: " if cmax - u[I_C, k] < 1e-4 else "")
    return lead + ", ".join(parts)


def check_state(model, u: np.ndarray, t: float) -> str | None:
    """None for an admissible state (n_fields, N), else the one-line problem at time t (s)."""
    code = model.kernels.problem_code(np.ascontiguousarray(u, dtype=float), model.prm)
    return describe_problem(model, u, code, t) if code else None


def front_summary(model, u: np.ndarray) -> str:
    """The sharpest front of a state (n_fields, N): the largest jump of c (v for the paper's family) between two
    neighbouring cells, where, and its share of the field's range over the tube.

    A step-size collapse on a stiff but admissible state is most often a front one cell wide: the grid no
    longer resolves it.
    """
    u = model.cells(u)
    row = I_C if u.shape[0] > I_C else I_V
    f = u[row]
    jumps = np.abs(np.diff(f))
    if jumps.size == 0:
        return "one cell: no front"
    i = int(np.argmax(jumps))
    span = float(np.ptp(f))
    share = f", {jumps[i] / span:.0%} of its range over the tube" if span > 0 else ""
    name = model.fields[row]
    unit = " m/s" if row == I_V else ""
    return (f"{name} jumps {jumps[i]:.3g}{unit} between z = {model.z[i]:.6g} and {model.z[i + 1]:.6g} m{share}")
