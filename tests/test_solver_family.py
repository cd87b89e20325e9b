"""Every registered solver against an exact solution of a linear problem (scipy's METHODS loop).

With only the linear Darcy diffusion (B frozen at P_0) and the pressure
gradient switched on, the discretised model is exactly linear,

    p_t = B_1 D2 p,    v_t = -(P_0/(rho_s c_0)) D1 p,

so its solution is u^(t) = exp(A(k) t) u^(0) per grid wavenumber, with A(k)
the semi-discrete normal-mode matrix of :func:`granpde.linear.matrix` (which
is derived from the same kernels, and is exact here).  Each fixed-step solver
must converge at its registered order (``SolverSpec.order``) as the step
halves; an adaptive one must follow its tolerance; ETDRK4, whose linear part
is exact, must reproduce the solution to round-off at any step.
"""

import numpy as np
import pytest
from scipy.linalg import expm

from granpde import Case, linear
from granpde.model import GranularFlowPDE
from granpde.parameters import SOLVER_NAMES
from granpde.run import simulate
from granpde.solvers import SOLVERS, explicit_dt_limit

T_END = 4e-3
LINEAR = {
    "physics": {"tube_diameter": 0.01},
    "domain": {"points": 16, "length_over_D": 40.0},
    "terms": {
        "pressure_advection": False, "compression": False, "nonlinear_diffusion": False,
        "grain_advection": False, "grain_stress": False, "wall_stress": False,
    },
    "initial": {"modes": [{"field": "p", "n": 1, "amplitude": 1e-3}, {"field": "p", "n": 3, "amplitude": 5e-4},
                          {"field": "v", "n": 2, "amplitude": 1e-2}]},
    "output": {"t_end": T_END, "interval": T_END},
}
# py-pde compiles its steppers again on every solve (several seconds each)
SLOW = {name for name in SOLVERS if name.startswith("pypde-")}
# linear part integrated exactly: the linear problem is solved to round-off
EXACT_LINEAR = {"etdrk4"}


def linear_case(name, **solver):
    values = {k: dict(v) for k, v in LINEAR.items()}
    values["solver"] = {"name": name, **solver}
    return Case(values, name="linear-exact")


def exact_final_state(case):
    model = GranularFlowPDE(case)
    u0 = model.uniform_state()
    w_hat = np.fft.rfft(model.initial_data() - u0, axis=1)
    k = 2 * np.pi * np.fft.rfftfreq(case.domain.points, d=case.dz)
    A = linear.matrix(model, k, discrete=True)
    w_end = np.einsum("kij,jk->ik", np.stack([expm(a * T_END) for a in A]), w_hat)
    return model, u0 + np.fft.irfft(w_end, case.domain.points, axis=1)


def error(ds, model, exact):
    u = np.array([ds[f].values[-1] for f in model.fields])
    scale = model.basic_state_scale()[:, None]
    w0 = exact - model.uniform_state()
    return np.linalg.norm((u - exact) / scale) / np.linalg.norm(w0 / scale)


def test_the_problem_is_linear():
    """The check this file rests on: the rhs is linear in the perturbation (to round-off)."""
    model = GranularFlowPDE(linear_case("rk4"))
    u0 = model.uniform_state()
    w = model.initial_data() - u0
    f1, f2 = model.rhs(u0 + w), model.rhs(u0 + 2 * w)
    assert np.abs(f2 - 2 * f1).max() < 1e-9 * np.abs(f1).max()


def test_registry_names_are_the_parameter_table_choices():
    assert tuple(SOLVERS) == SOLVER_NAMES


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in SOLVERS]
)
def test_solver_converges_on_the_exact_linear_solution(name):
    spec = SOLVERS[name]
    model, exact = exact_final_state(linear_case(name))
    if name in EXACT_LINEAR:
        ds = simulate(linear_case(name, dt=T_END / 4))
        assert error(ds, model, exact) < 1e-11
    elif spec.fixed_step:
        # steps well inside the stability limit (implicit ones too: their
        # fixed-point iteration converges only near it)
        limit = explicit_dt_limit(model, SOLVERS["euler"].stability)
        n = int(np.ceil(T_END / (0.5 * limit)))
        errs = [error(simulate(linear_case(name, dt=T_END / m)), model, exact) for m in (n, 2 * n)]
        observed = np.log2(errs[0] / errs[1])
        assert errs[1] > 1e-13, errs  # above round-off, so the order means something
        assert spec.order - 0.3 < observed < spec.order + 0.7, (errs, observed)
    else:
        errs = [error(simulate(linear_case(name, rtol=rtol, atol=1e-3 * rtol)), model, exact)
                for rtol in (1e-4, 1e-7)]
        # first-order adaptive stepping (py-pde's Euler) reaches only ~1e-3 at rtol 1e-7
        assert errs[1] < (3e-3 if spec.order == 1 else 3e-5), errs
        assert errs[1] < 0.2 * errs[0] or errs[0] < 1e-9, errs
