"""ETDRK4 (granpde.solvers.etdrk4): phi-functions, exact linear part, order 4, agreement with rk4."""

import mpmath as mp
import numpy as np
import pytest
from scipy.linalg import expm

from granpde import Case
from granpde.model import GranularFlowPDE
from granpde.parameters import CaseError
from granpde.run import simulate
from granpde.solvers import SOLVERS, NonPhysicalState
from granpde.solvers import etdrk4 as etd

from .conftest import slow_except

# a short, clearly nonlinear scene (30 % speed wave) on a small spectral grid
BASE = {
    "domain": {"points": 32, "length_over_D": 32.0},
    "numerics": {"scheme": "spectral"},
    "initial": {"modes": [{"field": "v", "n": 1, "amplitude": 0.3}, {"field": "p", "n": 2, "amplitude": 1e-3}]},
    "output": {"t_end": 4e-3, "interval": 4e-3},
}

LINEAR_TERMS = {  # every nonlinear term off: p_t = B_1 p_zz, v_t = -P_0 p_z/(rho_s c_0)
    "pressure_advection": False, "compression": False, "nonlinear_diffusion": False,
    "grain_advection": False, "grain_stress": False, "wall_stress": False,
}


def make_case(solver="etdrk4", dt=None, **sections):
    values = {k: dict(v) for k, v in BASE.items()}
    for key, val in sections.items():
        values[key] = {**values.get(key, {}), **val}
    values["solver"] = {"name": solver, **({"dt": dt} if dt else {})}
    return Case(values, name="etd-test")


def rel_err(ds, ref):
    """Relative L2 error of the final perturbation (p, v/v_0)."""
    v0 = ref.attrs["v0"]

    def w(d):
        return np.concatenate([d.p.values[-1], d.v.values[-1] / v0 - 1.0])

    return np.linalg.norm(w(ds) - w(ref)) / np.linalg.norm(w(ref))


# ------------------------------------------------------------ phi-functions
@pytest.mark.parametrize("z", [-470.0, -470 + 19j, -5 + 19j, 1e-3, -1e-8 + 1e-9j, 2 + 1j, -4.7e4])
def test_contour_phi_functions_match_high_precision(z):
    """Contour means equal the closed forms (40 digits), also where they cancel (z -> 0)."""
    mp.mp.dps = 40
    zz = mp.mpc(z)
    e = mp.exp(zz)
    exact = {
        "Q": (mp.exp(zz / 2) - 1) / zz,
        "f1": (-4 - zz + e * (4 - 3 * zz + zz**2)) / zz**3,
        "f2": (2 + zz + e * (zz - 2)) / zz**3,
        "f3": (-4 - 3 * zz - zz**2 + e * (4 - zz)) / zz**3,
    }
    got = etd._scalar_functions(np.array([complex(z)]))
    for name, val in exact.items():
        val = complex(val)
        assert abs(got[name][0] - val) <= 1e-14 * abs(val), name


def test_block_coefficients_match_expm_route():
    """Eigen/contour blocks of the model's A(k) equal the augmented-expm ones;
    a near-defective block (eigenvector condition 1e8) takes the expm route."""
    model = GranularFlowPDE(make_case())
    A = etd.linear_operator(model)
    for h in (1e-6, 1e-4):
        a, b = etd.etd_coefficients(A, h), etd.etd_coefficients_expm(A, h)
        for name in a:
            # expm's phi_3 combinations lose ~1e-12 at |A h| ~ 50 (contour is exact there)
            assert np.abs(a[name] - b[name]).max() <= 1e-10 * np.abs(b[name]).max(), name
        assert np.abs(a["E"] - expm(A * h)).max() <= 1e-13
    jordan = np.array([[[-3.0, 1.0], [1e-16, -3.0]]], dtype=complex) * 1e3
    a, b = etd.etd_coefficients(jordan, 1e-3), etd.etd_coefficients_expm(jordan, 1e-3)
    for name in a:
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=1e-13 * np.abs(b[name]).max())


# ------------------------------------------------------- exact linear part
@pytest.mark.parametrize("scheme", slow_except(["spectral", "upwind2"], {"upwind2"}))
def test_linear_problem_step_is_exp_A_dt(scheme):
    """With every nonlinear term off, one step of any length is exp(A dt) to round-off.

    dt = 10 ms is 60 times the explicit diffusion limit dz^2/(2 B_1) = 0.17 ms of
    this grid; the reference applies scipy's expm of each block of A(k) to the
    rfft of the perturbation.
    """
    case = make_case(terms=LINEAR_TERMS, numerics={"scheme": scheme})
    model = GranularFlowPDE(case)
    state = model.initial_state()
    u0 = model.uniform_state()
    w_hat = np.fft.rfft(state.data - u0, axis=1)
    dt = 1e-2
    solver = etd.ETDRK4Solver(model)
    stepper = solver.make_stepper(state, dt)
    stepper(state, 0.0, dt)
    A = etd.linear_operator(model)
    expected = np.einsum("kij,jk->ik", expm(A * dt), w_hat)
    expected = np.fft.irfft(expected, model.case.domain.points, axis=1)
    got = state.data - u0
    scale = np.abs(expected).max(axis=1, keepdims=True)
    assert np.abs(got - expected).max() / scale.min() < 1e-12
    # and the step is far from the identity: the perturbation really evolved
    assert np.abs(expected - (np.asarray(model.initial_data()) - u0)).max() > 1e-3 * scale.min()


# ------------------------------------------------------- nonlinear problem
@pytest.fixture(scope="module")
def reference():
    return simulate(make_case(dt=1.25e-5))


def test_order_four_in_time(reference):
    """Errors against a 1/16-step reference fall by 2^4 per halving (observed order > 3.6)."""
    errs = [rel_err(simulate(make_case(dt=dt)), reference) for dt in (2e-4, 1e-4, 5e-5)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] > 1e-12, errs  # still above round-off, so the orders mean something
    assert np.all(orders > 3.6), (errs, orders)
    assert np.all(orders < 5.0), (errs, orders)


def test_agrees_with_rk4(reference):
    """granpde's explicit RK4 at a small step agrees to round-off level.

    Measured: RK4 at dt = 5 us and 2.5 us differ from the ETDRK4 reference by
    2.9e-13 and 1.5e-13, ETDRK4 at 12.5 us and 6.25 us by 1.7e-13: both are
    converged far below the bound.
    """
    rk4 = simulate(make_case(solver="rk4", dt=5e-6))
    assert rel_err(rk4, reference) < 1e-11
    # the scene is not trivial: the final state is far from the initial one
    assert rel_err(reference.isel(time=[0]), reference) > 1e-2


def test_registered_and_default_step():
    spec = SOLVERS["etdrk4"]
    assert spec.fixed_step
    case = make_case()
    model = GranularFlowPDE(case)
    assert spec.options["default_dt"](model, case) == pytest.approx(case.dz / (abs(case.v0) + case.c_s))


def test_nonphysical_state_stops_with_last_good_state():
    """A pressure wave deeper than P_0 stops the run naming the pressure."""
    case = make_case(dt=1e-4, initial={"modes": [{"field": "p", "n": 1, "amplitude": 1.2}]})
    model = GranularFlowPDE(case)
    state = model.initial_state()
    stepper = etd.ETDRK4Solver(model).make_stepper(state, 1e-4)
    with pytest.raises(NonPhysicalState, match="pressure P") as info:
        stepper(state, 0.0, 1e-3)
    assert info.value.t_good == 0.0
    np.testing.assert_array_equal(info.value.u_good, model.initial_data())
    # a run of it is refused before it starts, naming the keys (an impossible value, not a stop)
    with pytest.raises(CaseError, match=r"initial\.modes.*not physical: pressure P"):
        simulate(case)
