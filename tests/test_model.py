"""The compiled model: steady basic state, invariants, convergence, term switches."""

import math

import numpy as np
import pytest

from granpde import Case, closures
from granpde.model import GranularFlowPDE
from granpde.run import simulate

from .conftest import slow_except


def small_case(**sections):
    values = {"domain": {"points": 64, "length_over_D": 32.0}, "output": {"t_end": 2e-3, "interval": 1e-3}}
    for key, val in sections.items():
        values.setdefault(key, {}).update(val)
    return Case(values, name="test")


def test_basic_state_is_steady_with_balanced_forcing():
    case = small_case(forcing={"mode": "balanced"}, output={"t_end": 0.05, "interval": 0.05})
    ds = simulate(case)
    assert ds.sizes["time"] == 2
    steps = ds.attrs["t_final"] / ds.attrs["solver_dt"]
    assert steps > 1000  # many steps
    p, v = ds.p.values[-1], ds.v.values[-1]
    assert np.all(p == 0.0)
    assert np.max(np.abs(v - case.v0)) < 1e-16


def test_basic_state_drifts_under_gravity():
    """Gravity exceeds the wall term at v_0 (physics note fact 1): not steady."""
    case = small_case(forcing={"mode": "gravity"})
    model = GranularFlowPDE(case)
    dvdt = model.rhs(model.uniform_state())[closures.I_V]
    rho_c = case.physics.grain_density * case.physics.compactness
    wall = case.mu_s * case.b * case.physics.grain_density * case.v0**2 / case.R
    np.testing.assert_allclose(dvdt, (rho_c * case.physics.gravity - wall) / rho_c, rtol=1e-12)
    assert rho_c * case.physics.gravity == pytest.approx(14715, rel=1e-4)
    assert wall == pytest.approx(4052, rel=1e-3)


def test_flow_rate_forcing_holds_the_mean_speed():
    case = small_case(forcing={"mode": "flow_rate"}, closure={"wall_stress_sign": "published"},
                      initial={"modes": [{"field": "v", "n": 3, "amplitude": 0.05}, {"field": "p", "n": 1, "amplitude": 1e-3}]})
    ds = simulate(case)
    np.testing.assert_allclose(ds.v.mean("z").values, case.v0, rtol=1e-13)


@pytest.mark.parametrize("scheme", slow_except(["upwind2", "spectral"], {"upwind2"}))
def test_translation_invariance(scheme):
    modes = [{"field": "v", "n": 2, "amplitude": 0.2, "phase": 0.3}, {"field": "p", "n": 5, "amplitude": 1e-3}]
    case = small_case(initial={"modes": modes}, numerics={"scheme": scheme})
    model = GranularFlowPDE(case)
    u0 = model.initial_data()
    shift = 7
    a = simulate(case, initial=u0)
    b = simulate(case, initial=np.roll(u0, shift, axis=1))
    assert np.max(np.abs(a.v.values[-1] - case.v0)) > 1e-4  # something happened
    np.testing.assert_allclose(np.roll(a.v.values, shift, axis=1), b.v.values, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.roll(a.p.values, shift, axis=1), b.p.values, rtol=0, atol=1e-15)


def exact_rhs(case, z, p, pz, pzz, v, vz):
    """The paper's equations written out independently of granpde's kernels."""
    ph = case.physics
    c = ph.compactness
    rho_c = ph.grain_density * c
    P0 = ph.p_atm
    dpdt = -v * pz - ph.gamma * (1 + p) / (1 - c) * vz + case.B1 * (1 + p) * pzz
    force = case.mu_s * case.b * case.v0**2 / (case.R * c)  # balanced: wall stress at v_0 per rho_s c
    dvdt = (-P0 * pz / rho_c - v * vz - case.b / (ph.redirection * c) * v * vz
            - case.mu_s * case.b * v**2 / (case.R * c) + force)
    return np.array([dpdt, dvdt])


@pytest.mark.parametrize("scheme,order", slow_except([("upwind2", 2), ("centred", 2), ("upwind1", 1)], {("upwind2", 2)}))
def test_rhs_converges_at_scheme_order(scheme, order):
    """Manufactured smooth state: discrete RHS error against the exact one falls as dz^order."""
    errors = []
    for n in (128, 256, 512, 1024):
        case = small_case(domain={"points": n}, numerics={"scheme": scheme})
        model = GranularFlowPDE(case)
        z = model.grid.axes_coords[0]
        k = 2 * np.pi * 2 / case.length
        a, bb = 1e-3, 0.3
        p, pz, pzz = a * np.sin(k * z), a * k * np.cos(k * z), -a * k**2 * np.sin(k * z)
        v = case.v0 * (1 + bb * np.cos(k * z))
        vz = -case.v0 * bb * k * np.sin(k * z)
        exact = exact_rhs(case, z, p, pz, pzz, v, vz)
        got = model.rhs(np.array([p, v]))
        errors.append(np.max(np.abs(got - exact), axis=1) / np.max(np.abs(exact), axis=1))
    errors = np.array(errors)
    rates = np.log2(errors[:-1] / errors[1:])[-1]  # finest pair: asymptotic regime
    assert np.all(rates > order - 0.1), rates  # every equation at least at the order
    assert np.min(rates) < order + 0.3, rates  # and the scheme is not better than claimed


def test_spectral_rhs_is_exact_for_resolved_modes():
    case = small_case(numerics={"scheme": "spectral"})
    model = GranularFlowPDE(case)
    z = model.grid.axes_coords[0]
    k = 2 * np.pi * 3 / case.length
    p = 1e-3 * np.sin(k * z)
    v = case.v0 * (1 + 0.2 * np.cos(k * z))
    exact = exact_rhs(case, z, p, 1e-3 * k * np.cos(k * z), -1e-3 * k**2 * np.sin(k * z), v, -0.2 * case.v0 * k * np.sin(k * z))
    got = model.rhs(np.array([p, v]))
    np.testing.assert_allclose(got, exact, rtol=1e-9, atol=1e-9 * np.abs(exact).max())


@pytest.mark.slow  # a kernel variant of its own
def test_linear_solution_converges_in_time_domain():
    """A decaying linear travelling wave (diffusion + advection only) against its exact solution."""
    errors = []
    for n in (32, 64, 128):
        case = small_case(
            domain={"points": n},
            terms={"compression": False, "pressure_gradient": False, "grain_advection": False,
                   "grain_stress": False, "wall_stress": False, "nonlinear_diffusion": False},
            forcing={"mode": "gravity"}, physics={"gravity": 0.0},
            initial={"modes": [{"field": "p", "n": 2, "amplitude": 1e-3}]},
            solver={"dt": 1e-6}, output={"t_end": 4e-3, "interval": 4e-3},
        )
        ds = simulate(case)
        z, t = ds.z.values, ds.time.values[-1]
        k = 2 * np.pi * 2 / case.length
        exact = 1e-3 * np.exp(-case.B1 * k**2 * t) * np.cos(k * (z - case.v0 * t))
        errors.append(np.max(np.abs(ds.p.values[-1] - exact)))
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(rates > 1.85), rates


TERMS = ["pressure_advection", "compression", "pressure_diffusion", "pressure_gradient",
         "grain_advection", "grain_stress", "wall_stress"]


@pytest.fixture(scope="module")
def switch_state():
    case = small_case(forcing={"mode": "gravity"}, closure={"plug_length": "spectral"}, physics={"plug_length_a": 0.01})
    model = GranularFlowPDE(case)
    z = model.grid.axes_coords[0]
    rng = np.random.default_rng(1)
    u = model.uniform_state() + np.array([1e-3, 0.1 * case.v0])[:, None] * rng.standard_normal((2, z.size))
    return case, model, u


@pytest.mark.parametrize("name", slow_except(TERMS, set()))  # each a kernel variant of its own
def test_switching_off_a_term_removes_exactly_that_term(switch_state, name):
    from granpde import stencils

    case, full, u = switch_state
    off = GranularFlowPDE(case.with_overrides({f"terms.{name}": False}))
    assert name not in [t.name for t in off.family.terms]
    diff = full.rhs(u) - off.rhs(u)
    term = next(t for t in full.family.terms if t.name == name)
    dz = case.dz
    d1 = np.array([stencils.d1_centred(r, dz) for r in u])
    du = np.array([stencils.d1_upwind2(r, u[1], dz) for r in u])
    d2 = np.array([stencils.d2_centred(r, dz) for r in u])
    alone = term.kernel(u, d1, du, d2, full.prm)
    if term.filtered:
        alone = np.fft.irfft(np.fft.rfft(alone) * full.mult, u.shape[1])
    expected = np.zeros_like(u)
    expected[term.field] = alone
    assert np.max(np.abs(alone)) > 0
    np.testing.assert_allclose(diff, expected, rtol=1e-12, atol=1e-12 * np.abs(alone).max())


def test_switched_off_term_is_not_compiled():
    from granpde.kernels import _rhs_source

    case = small_case(terms={"grain_stress": False})
    src = _rhs_source(closures.family(case), "upwind2")
    assert "grain_stress" not in src
    assert "wall_stress" in src


def test_coefficient_conventions_scale_the_wall_term():
    base = small_case(forcing={"mode": "gravity"})
    pub = base.with_overrides({"closure.coefficients": "published"})
    anti = base.with_overrides({"closure.wall_stress_sign": "published"})
    u = GranularFlowPDE(base).uniform_state()
    g = base.physics.gravity
    w_exact = g - GranularFlowPDE(base).rhs(u)[1, 0]
    w_pub = g - GranularFlowPDE(pub).rhs(u)[1, 0]
    w_anti = g - GranularFlowPDE(anti).rhs(u)[1, 0]
    assert w_pub == pytest.approx(0.5 * w_exact, rel=1e-13)
    assert w_anti == pytest.approx(-w_exact, rel=1e-13)


def test_fixed_plug_length_factor():
    a, lam = 0.01, 0.2
    base = small_case(forcing={"mode": "gravity"})
    fixed = base.with_overrides({"physics.plug_length_a": a, "closure.plug_wavelength": lam})
    u = GranularFlowPDE(base).uniform_state()
    g = base.physics.gravity
    ratio = (g - GranularFlowPDE(fixed).rhs(u)[1, 0]) / (g - GranularFlowPDE(base).rhs(u)[1, 0])
    assert ratio == pytest.approx(math.exp(-a * 2 * math.pi / lam), rel=1e-13)
