"""Time integrators, chosen by name from :data:`SOLVERS`.

Every entry builds a py-pde solver object for a :class:`GranularFlowPDE`, so
all of them run under the same :class:`pde.Controller`, trackers and output.
Explicit fixed-step solvers take their default step from the linear stability
of the discretised model (the eigenvalues of its Jacobian at the basic state,
:func:`granpde.linear.grid_eigenvalues`) and refuse a step beyond it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pde

from . import linear

__all__ = ["SOLVERS", "SolverSpec", "SolverError", "make_solver", "explicit_dt_limit", "simple_limits"]


class SolverError(RuntimeError):
    """A solver cannot run the case as asked (message states why)."""


def _poly(*coef):
    def R(z):
        return sum(c * z**i for i, c in enumerate(coef))

    return R


@dataclass(frozen=True)
class SolverSpec:
    """A registered integrator.

    Parameters
    ----------
    build : callable
        ``build(model, case) -> pde.solvers.SolverBase``.
    fixed_step : bool
        Takes ``solver.dt`` as its step (else adaptive / tolerance driven).
    stability : callable, optional
        Stability function R(z) of an explicit fixed-step scheme; the default
        step is ``dt_safety`` times the largest stable step.
    description : str
    """

    build: Callable
    fixed_step: bool
    stability: Callable | None = None
    description: str = ""
    options: dict = field(default_factory=dict)


def _explicit(cls, adaptive=False):
    def build(model, case):
        return cls(model, adaptive=adaptive, tolerance=case.solver.rtol)

    return build


def _implicit(cls):
    def build(model, case):
        return cls(model, maxerror=case.solver.rtol)

    return build


def jacobian_sparsity(model, forcing: bool = True):
    """Structural sparsity of the discrete Jacobian, a scipy sparse matrix.

    From the kernels' partial derivatives (which fields a term reads, through
    which stencil); spectral derivatives, spectral filters and the held flow
    rate (a mean) couple a whole row.  ``forcing=False``: without the held
    flow rate's dense rows (the pattern of ``rhs_local``).
    """
    import scipy.sparse as sp

    fam = model.family
    n = model.case.domain.points
    nf = len(fam.fields)
    u0 = fam.basic_state(model.case)
    idx = np.arange(n)

    def band(offsets):
        cols = np.concatenate([(idx + off) % n for off in offsets])
        rows = np.tile(idx, len(offsets))
        return sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))

    def merge(a, b):
        return b if a is None else a.maximum(b)

    def dense():  # built only where needed: O(N^2)
        return sp.csr_matrix(np.ones((n, n)))

    blocks = [[None] * nf for _ in range(nf)]
    for term in fam.terms:
        lin = linear.term_linearisation(term, u0, model.prm)
        i = term.field
        for j in range(nf):
            offsets = set()
            if lin["u"][j] != 0 or lin["w"][j] != 0:
                offsets.add(0)
            for name in ("d1", "du", "d2"):
                if lin[name][j] != 0:
                    offsets |= {-2, -1, 0, 1, 2}
            if not offsets:
                continue
            if term.filtered or model.scheme == "spectral":
                blocks[i][j] = dense()
                continue
            blocks[i][j] = merge(blocks[i][j], band(sorted(offsets)))
    if getattr(fam, "flux_terms", None):
        # variable-c families: every field enters every equation away from the
        # uniform state (e.g. d(P_z/c)/dc = 0 only where P_z = 0), and the flux
        # differences reach two cells: a band of half-width 2 in every block
        five = band(range(-2, 3))
        for i in range(nf):
            for j in range(nf):
                blocks[i][j] = merge(blocks[i][j], five)
    if fam.holds_mean and forcing:
        from .closures import V

        for j in range(nf):
            if blocks[V][j] is not None and blocks[V][j].nnz:
                blocks[V][j] = dense()
    for i in range(nf):
        for j in range(nf):
            if blocks[i][j] is None:
                blocks[i][j] = sp.csr_matrix((n, n))
    out = sp.csr_matrix(sp.bmat(blocks))
    out.data[:] = 1.0
    return out


def _scipy(method, sparse=True):
    def build(model, case):
        kw = dict(method=method, rtol=case.solver.rtol, atol=case.solver.atol)
        if sparse:
            kw["jac_sparsity"] = jacobian_sparsity(model)
        return pde.ScipySolver(model, **kw)

    return build


def _etdrk4(model, case):
    from .etd import ETDRK4Solver

    return ETDRK4Solver(model)


def _rodas4(model, case):
    from .rosenbrock import RosenbrockSolver

    return RosenbrockSolver(model, rtol=case.solver.rtol, atol=case.solver.atol, jacobian=case.solver.jacobian)


def _etd_default_dt(model, case):
    from .etd import default_dt

    return default_dt(model, case)


def _compiled(method):
    def build(model, case):
        from .integrators import CompiledFixedStepSolver

        return CompiledFixedStepSolver(model, method=method)

    return build


EULER = _poly(1, 1)
RK4 = _poly(1, 1, 1 / 2, 1 / 6, 1 / 24)

#: The registry: name -> :class:`SolverSpec`.
SOLVERS: dict[str, SolverSpec] = {
    "euler": SolverSpec(_compiled("euler"), True, EULER, "explicit Euler, fixed step, cached compiled stepper"),
    "rk4": SolverSpec(_compiled("rk4"), True, RK4, "classical Runge-Kutta, fixed step, cached compiled stepper"),
    "pypde-euler": SolverSpec(_explicit(pde.EulerSolver), True, EULER, "py-pde explicit Euler, fixed step"),
    "pypde-rk4": SolverSpec(_explicit(pde.RungeKuttaSolver), True, RK4, "py-pde classical Runge-Kutta, fixed step"),
    "pypde-euler-adaptive": SolverSpec(_explicit(pde.EulerSolver, adaptive=True), False, None, "py-pde Euler with adaptive step (tolerance rtol)"),
    "pypde-rk45": SolverSpec(_explicit(pde.RungeKuttaSolver, adaptive=True), False, None, "py-pde adaptive Runge-Kutta-Fehlberg (tolerance rtol)"),
    "pypde-implicit": SolverSpec(_implicit(pde.ImplicitSolver), True, None, "py-pde backward Euler, fixed-point iteration (no Newton)"),
    "pypde-crank-nicolson": SolverSpec(_implicit(pde.CrankNicolsonSolver), True, None, "py-pde Crank-Nicolson, fixed-point iteration (no Newton)"),
    "scipy-bdf": SolverSpec(_scipy("BDF"), False, None, "scipy solve_ivp BDF with the structural jac_sparsity"),
    "scipy-lsoda": SolverSpec(_scipy("LSODA", sparse=False), False, None, "scipy solve_ivp LSODA"),
    "scipy-rk45": SolverSpec(_scipy("RK45", sparse=False), False, None, "scipy solve_ivp Dormand-Prince RK45"),
    "rodas4": SolverSpec(
        _rodas4, False, None, "Rosenbrock RODAS4, adaptive (rtol, atol), sparse Jacobian of the current state",
    ),
    "etdrk4": SolverSpec(
        _etdrk4, True, None, "exponential time differencing RK4 (linear part exact), fixed step, cached compiled stepper",
        options={"default_dt": _etd_default_dt},
    ),
}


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
    from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigs

    from .rosenbrock import SparseJacobian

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
        dev = np.max(np.abs(u - u0) / np.abs(model.basic_state_scale())[:, None])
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
    """Textbook explicit-step limits, s: diffusion dz^2/(2 B_1), acoustic dz/(v_0 + c_s)."""
    dz = case.dz
    out = {"diffusion": dz**2 / (2 * case.B1) if case.terms.pressure_diffusion else math.inf}
    out["acoustic"] = dz / (abs(case.v0) + case.c_s)
    return out


def resolve_dt(model, case, spec: SolverSpec, state: np.ndarray | None = None) -> float | None:
    """The step a solver will use: the case's, or the safe default; checked
    against the stability limit (at the basic state and at ``state``)."""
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
            f"choose rk4, etdrk4 or an implicit solver"
        )
    if dt is None:
        return case.solver.dt_safety * limit
    if dt > limit:
        lim = simple_limits(case)
        raise SolverError(
            f"solver.dt: {dt:.3g} s exceeds the stability limit {limit:.3g} s of {case.solver.name!r} on this grid "
            f"(diffusion dz^2/(2 B_1) = {lim['diffusion']:.3g} s, acoustic dz/(v_0 + c_s) = {lim['acoustic']:.3g} s); "
            f"reduce solver.dt or choose an implicit or exponential solver"
        )
    return dt


def fit_dt_to_interval(dt: float, interval: float) -> float:
    """The largest step <= dt that divides the output interval an integer number of times."""
    return interval / math.ceil(interval / dt * (1 - 1e-12))


def make_solver(model, case, state: np.ndarray | None = None):
    """(py-pde solver object, dt) for the case's ``solver.name``.

    ``state`` (n_fields, N): the initial state, whose own stability limit
    bounds an explicit step when it is far from uniform.  Fixed steps are
    shortened so that every output time is hit exactly.
    """
    name = case.solver.name
    if name not in SOLVERS:
        from .parameters import CaseError

        raise CaseError(f"solver.name: unknown solver {name!r} (known: {', '.join(SOLVERS)})")
    spec = SOLVERS[name]
    dt = resolve_dt(model, case, spec, state)
    if spec.fixed_step and dt is not None:
        dt = fit_dt_to_interval(dt, case.output.interval)
    return spec.build(model, case), dt
