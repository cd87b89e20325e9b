"""Time integrators, chosen by name from :data:`SOLVERS`.

Every entry builds a py-pde solver object for a :class:`GranularFlowPDE`, so
all of them run under the same :class:`pde.Controller`, trackers and output.
Explicit fixed-step solvers take their default step from the linear stability
of the discretised model (the eigenvalues of its Jacobian at the basic state,
:func:`granpde.linear.grid_eigenvalues`) and refuse a step beyond it
(:mod:`granpde.solvers.limits`).

Modules: :mod:`~granpde.solvers.checks` (admissible states, errors),
:mod:`~granpde.solvers.limits` (step limits), :mod:`~granpde.solvers.sparsity`
(Jacobian pattern, colouring, values), :mod:`~granpde.solvers.fixed_step`
(rk4, euler), :mod:`~granpde.solvers.etdrk4`, :mod:`~granpde.solvers.rodas4`,
:mod:`~granpde.solvers.banded` (banded LU), :mod:`~granpde.solvers.heap` (malloc thresholds),
:mod:`~granpde.solvers.scipy_bdf` (scipy's BDF with its difference array initialised).
A new solver is a module here plus one :class:`SolverSpec` row in :data:`SOLVERS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pde
from pde.solvers.base import AdaptiveSolverBase

from ..parameters import SOLVER_NAMES, CaseError
from .checks import NonPhysicalState, SolverError
from .etdrk4 import ETDRK4Solver
from .etdrk4 import default_dt as _etd_default_dt
from .fixed_step import CompiledFixedStepSolver
from .limits import EULER, RK4, explicit_dt_limit, fit_dt_to_interval, resolve_dt, simple_limits
from .rodas4 import RosenbrockSolver
from .scipy_bdf import ZeroStartBDF
from .sparsity import jacobian_sparsity

__all__ = [
    "EULER",
    "RK4",
    "SOLVERS",
    "NonPhysicalState",
    "SolverError",
    "SolverSpec",
    "explicit_dt_limit",
    "fit_dt_to_interval",
    "jacobian_sparsity",
    "make_solver",
    "next_step",
    "resolve_dt",
    "resume_step",
    "simple_limits",
]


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
    order : int, optional
        Order of accuracy in time (of the step for adaptive solvers; None for
        variable-order ones).
    options : dict
        ``default_dt(model, case)``: a default step for a fixed-step solver
        without a stability function.
    carries_step : bool
        An adaptive solver whose step-size controller carries its proposed step from one output
        interval to the next (:func:`next_step`): the run file stores it at every output time
        (``solver_step``) and a resume hands it back (:func:`resume_step`), so that the step
        sequence, and the result, continue bit for bit.  False for fixed steps and for scipy's
        ``solve_ivp``, which py-pde starts afresh in every output interval (its own initial step).
    """

    build: Callable
    fixed_step: bool
    stability: Callable | None = None
    description: str = ""
    order: int | None = None
    options: dict = field(default_factory=dict)
    carries_step: bool = False


def _explicit(cls, adaptive=False):
    def build(model, case):
        return cls(model, adaptive=adaptive, tolerance=case.solver.rtol)

    return build


def _implicit(cls):
    def build(model, case):
        return cls(model, maxerror=case.solver.rtol)

    return build


def _scipy(method, sparse=True):
    def build(model, case):
        kw = dict(method=method, rtol=case.solver.rtol, atol=case.solver.atol)
        if sparse:
            kw["jac_sparsity"] = jacobian_sparsity(model)
        return pde.ScipySolver(model, **kw)

    return build


def _etdrk4(model, case):
    if model.boundary == "open":
        raise SolverError(
            "solver.name: etdrk4 takes its linear part diagonal in Fourier space, which needs the periodic domain; "
            "for domain.boundary = open choose rodas4, rk4, euler or a scipy solver"
        )
    return ETDRK4Solver(model)


def _rosenbrock(method):
    def build(model, case):
        s = case.solver
        return RosenbrockSolver(model, rtol=s.rtol, atol=s.atol, jacobian=s.jacobian, method=method,
                                error_norm=s.error_norm, threads=s.threads)

    return build


def _compiled(method):
    def build(model, case):
        return CompiledFixedStepSolver(model, method=method)

    return build


#: The registry: name -> :class:`SolverSpec`.
SOLVERS: dict[str, SolverSpec] = {
    "euler": SolverSpec(_compiled("euler"), True, EULER, "explicit Euler, fixed step, cached compiled stepper", order=1),
    "rk4": SolverSpec(_compiled("rk4"), True, RK4, "classical Runge-Kutta, fixed step, cached compiled stepper", order=4),
    "pypde-euler": SolverSpec(_explicit(pde.EulerSolver), True, EULER, "py-pde explicit Euler, fixed step", order=1),
    "pypde-rk4": SolverSpec(_explicit(pde.RungeKuttaSolver), True, RK4, "py-pde classical Runge-Kutta, fixed step", order=4),
    "pypde-euler-adaptive": SolverSpec(_explicit(pde.EulerSolver, adaptive=True), False, None, "py-pde Euler with adaptive step (tolerance rtol)", order=1,
                                          carries_step=True),
    "pypde-rk45": SolverSpec(_explicit(pde.RungeKuttaSolver, adaptive=True), False, None, "py-pde adaptive Runge-Kutta-Fehlberg (tolerance rtol)", order=4,
                                carries_step=True),
    "pypde-implicit": SolverSpec(_implicit(pde.ImplicitSolver), True, None, "py-pde backward Euler, fixed-point iteration (no Newton)", order=1),
    "pypde-crank-nicolson": SolverSpec(_implicit(pde.CrankNicolsonSolver), True, None, "py-pde Crank-Nicolson, fixed-point iteration (no Newton)", order=2),
    # ZeroStartBDF: scipy's BDF without its read of uninitialised memory (a spurious RuntimeWarning now and then)
    "scipy-bdf": SolverSpec(_scipy(ZeroStartBDF), False, None, "scipy solve_ivp BDF with the structural jac_sparsity", order=None),
    "scipy-lsoda": SolverSpec(_scipy("LSODA", sparse=False), False, None, "scipy solve_ivp LSODA", order=None),
    "scipy-rk45": SolverSpec(_scipy("RK45", sparse=False), False, None, "scipy solve_ivp Dormand-Prince RK45", order=4),
    "rodas4": SolverSpec(
        _rosenbrock("rodas4"), False, None, "Rosenbrock RODAS4, adaptive (rtol, atol), sparse Jacobian of the current state",
        order=4, carries_step=True,
    ),
    "rodas5p": SolverSpec(
        _rosenbrock("rodas5p"), False, None,
        "Rosenbrock Rodas5P (Steinebach 2023), order 5(4), 8 stages, as rodas4 otherwise", order=5, carries_step=True,
    ),
    "etdrk4": SolverSpec(
        _etdrk4, True, None, "exponential time differencing RK4 (linear part exact), fixed step, cached compiled stepper",
        order=4, options={"default_dt": _etd_default_dt},
    ),
}


if tuple(SOLVERS) != SOLVER_NAMES:  # pragma: no cover - a developer's slip, caught by any import
    raise ImportError("granpde.solvers.SOLVERS and granpde.parameters.SOLVER_NAMES list different solvers")


def make_solver(model, case, state: np.ndarray | None = None):
    """(py-pde solver object, dt) for the case's ``solver.name``.

    ``state`` (n_fields, N): the initial state, whose own stability limit
    bounds an explicit step when it is far from uniform.  Fixed steps are
    shortened so that every output time is hit exactly.
    """
    name = case.solver.name
    if name not in SOLVERS:
        raise CaseError(f"solver.name: unknown solver {name!r} (known: {', '.join(SOLVERS)})")
    spec = SOLVERS[name]
    dt = resolve_dt(model, case, spec, state)
    if spec.fixed_step and dt is not None:
        dt = fit_dt_to_interval(dt, case.output.interval)
    return spec.build(model, case), dt


def _pypde_adaptive(solver) -> bool:
    return isinstance(solver, AdaptiveSolverBase) and bool(getattr(solver, "adaptive", False))


def next_step(solver) -> float | None:
    """The step an adaptive solver will try first in its next output interval, s: its step-size
    controller's state at the end of its last stepper call (None before the first call, and for a
    solver that carries no step over output intervals: fixed steps, scipy's ``solve_ivp``).

    For rodas4/rodas5p the controller's proposal ``h`` (the rejection flag is reset at every step,
    and a last step shortened to hit the output time does not shrink it); for py-pde's adaptive
    solvers ``info["dt"]``, from which their stepper starts.
    """
    if isinstance(solver, RosenbrockSolver):
        return solver.proposed_step
    if _pypde_adaptive(solver):
        dt = solver.info.get("dt")
        return float(dt) if dt else None
    return None


def resume_step(solver, dt: float | None, step: float | None = None, origin: float | None = None) -> float | None:
    """Before its stepper is made, hand a resumed run's solver what carries over output intervals;
    returns the ``dt`` to give py-pde's ``Controller``.

    ``step``: the step :func:`next_step` gave at the resume time (None: an old file, or the run's first
    time; nothing handed over).  rodas4/rodas5p take it as their controller's first step
    (``first_step``); py-pde's adaptive solvers start from the ``dt`` their stepper is made with (the
    uninterrupted run's ``info["dt"]`` there).  The Controller also sets its trackers' time tolerance
    (half that ``dt``) from it, once, where the uninterrupted run set it from its initial ``dt``; the
    resumed run's first interrupt at the resume time absorbs the difference at the start
    (``granpde.run.StateRecorder.stored_until``).  ``origin``: the run's first stored time, from which granpde's compiled
    euler/rk4 count their steps (their times ``origin + steps dt``).
    """
    if origin is not None and isinstance(solver, CompiledFixedStepSolver):
        solver.origin = float(origin)
    if step is None:
        return dt
    if isinstance(solver, RosenbrockSolver):
        solver.first_step = float(step)
        return dt
    if _pypde_adaptive(solver):
        return float(step)
    return dt
