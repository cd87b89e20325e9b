"""Explicit step limits from the eigenvalues of the discrete Jacobian, and the step a solver uses."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigs

from .. import linear
from .checks import SolverError
from .sparsity import SparseJacobian

__all__ = ["EULER", "RK4", "explicit_dt_limit", "fit_dt_to_interval", "resolve_dt", "simple_limits", "state_eigenvalues"]


def _poly(*coef):
    def R(z):
        return sum(c * z**i for i, c in enumerate(coef))

    return R


EULER = _poly(1, 1)
RK4 = _poly(1, 1, 1 / 2, 1 / 6, 1 / 24)


#: a state further than this (max relative deviation from the uniform state)
#: gets its own Jacobian eigenvalues in the explicit step limit
STATE_LIMIT_DEVIATION = 0.05
#: up to this many unknowns the eigenvalues at a state are computed densely
DENSE_EIG_MAX = 400


def state_eigenvalues(model, u: np.ndarray) -> np.ndarray:
    """Eigenvalues of the discrete Jacobian at state u (n_fields, N), 1/s.

    All of them (dense) up to :data:`DENSE_EIG_MAX` unknowns, else the 40 of
    largest modulus (ARPACK on the sparse Jacobian plus the forcing's rank
    one), which are the ones an explicit step limit depends on.
    """
    jac = SparseJacobian(model)
    m = u.size
    if m <= DENSE_EIG_MAX:
        return np.linalg.eigvals(jac.dense(u))
    J = jac.local(u)
    g = jac.forcing_row(u, J)
    ev = jac.e_v

    def mv(x):
        y = J @ x
        return y if g is None else y + ev * (g @ x)

    try:
        return eigs(LinearOperator((m, m), matvec=mv, dtype=float), k=40, which="LM", return_eigenvectors=False, tol=1e-6)
    except ArpackNoConvergence as err:
        return np.asarray(err.eigenvalues)


def explicit_dt_limit(model, stability: Callable, u: np.ndarray | None = None) -> float:
    """Largest step for which every decaying discrete eigenvalue stays stable, s.

    The eigenvalues are those of the Jacobian at the uniform basic state and,
    when a state ``u`` deviates from it by more than
    :data:`STATE_LIMIT_DEVIATION` (e.g. a saturated plug train used as
    initial data), those at ``u`` too: a plug train's loose regions diffuse
    air faster than the uniform state does.  Modes with Re(lambda) > 0 (a
    physical instability) are left out: their amplification is the physics,
    and how well a step resolves it is a question of accuracy, not
    stability.  Returns 0 when no positive step is stable (e.g. forward
    Euler with eigenvalues on the imaginary axis).  The limit is not
    re-evaluated as the state evolves during a run.
    """
    lam = linear.grid_eigenvalues(model)
    if u is not None:
        u = np.asarray(u, dtype=float)
        u0 = model.uniform_state()
        dev = np.max(np.abs(model.cells(u) - model.cells(u0)) / np.abs(model.basic_state_scale())[:, None])
        if dev > STATE_LIMIT_DEVIATION:
            lam = np.concatenate([lam, state_eigenvalues(model, u)])
    lam = lam[(np.abs(lam) > 0) & (lam.real <= 0)]
    if lam.size == 0:
        return math.inf

    def ok(h):
        return bool(np.all(np.abs(stability(h * lam)) <= 1.0))

    lo, hi = 0.0, 10.0 / np.abs(lam).max()
    while ok(hi):
        lo, hi = hi, 2 * hi
        if hi > 1e6:
            return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def simple_limits(case) -> dict[str, float]:
    """Textbook explicit-step limits, s: diffusion dz^2/(2 B_1), acoustic dz/(v_0 + c_s), and with a
    compactness diffusivity D_c (``physics.grain_diffusivity``) grain diffusion dz^2/(2 D_c)."""
    dz = case.dz
    out = {"diffusion": dz**2 / (2 * case.B1) if case.terms.pressure_diffusion else math.inf}
    out["acoustic"] = dz / (abs(case.v0) + case.c_s)
    d_c = case.grain_diffusivity if case.closure.model == "plug_train" else 0.0
    out["grain_diffusion"] = dz**2 / (2 * d_c) if d_c > 0 else math.inf
    return out


def resolve_dt(model, case, spec, state: np.ndarray | None = None) -> float | None:
    """The step a solver will use: the case's, or the safe default; checked
    against the stability limit (at the basic state and at ``state``).

    ``spec``: the solver's :class:`granpde.solvers.SolverSpec`."""
    dt = case.solver.dt
    if dt is None and "default_dt" in spec.options:
        return spec.options["default_dt"](model, case)
    if spec.stability is None:
        if dt is None and spec.fixed_step:
            # implicit fixed-step solvers: default to the explicit Euler limit
            # (their fixed-point iteration does not converge much beyond it)
            dt = case.solver.dt_safety * explicit_dt_limit(model, EULER, state)
        return dt
    limit = explicit_dt_limit(model, spec.stability, state)
    textbook = min(simple_limits(case).values())
    if not limit > 1e-6 * textbook:
        # e.g. forward Euler with eigenvalues on the imaginary axis: stable only
        # for steps that round-off in the eigenvalues allows
        raise SolverError(
            f"solver.name: {case.solver.name!r} has no stable step on this scene (undamped oscillatory modes: "
            f"eigenvalue limit {limit:.3g} s against the textbook limit {textbook:.3g} s); "
            f"choose {_others(case.solver.name)}"
        )
    if dt is None:
        if case.solver.dt_safety > 1:
            # as a solver.dt above the limit, below: the step would be unstable
            raise SolverError(
                f"solver.dt_safety: {case.solver.dt_safety:g} times the stability limit {limit:.3g} s of "
                f"{case.solver.name!r} is an unstable step (at most 1); lower it or choose an implicit or exponential solver"
            )
        return case.solver.dt_safety * limit
    if dt > limit:
        lim = simple_limits(case)
        raise SolverError(
            f"solver.dt: {dt:.3g} s exceeds the stability limit {limit:.3g} s of {case.solver.name!r} on this grid "
            f"(diffusion dz^2/(2 B_1) = {lim['diffusion']:.3g} s, acoustic dz/(v_0 + c_s) = {lim['acoustic']:.3g} s"
            + (f", grain diffusion dz^2/(2 D_c) = {lim['grain_diffusion']:.3g} s" if math.isfinite(lim["grain_diffusion"]) else "")
            + "); "
            "reduce solver.dt or choose an implicit or exponential solver"
        )
    return dt


def fit_dt_to_interval(dt: float, interval: float) -> float:
    """The largest step <= dt that divides the output interval an integer number of times."""
    return interval / math.ceil(interval / dt * (1 - 1e-12))


def _others(name: str) -> str:
    """The solvers to suggest instead of ``name`` when it has no stable step (not itself)."""
    named = [s for s in ("rk4", "etdrk4") if s != name]
    return ", ".join(named) + " or an implicit solver (rodas4, rodas5p, scipy-bdf)"
