"""The plug-train closure: linearisation, linear theory, growth, conservation, saturation."""

import math

import numpy as np
import pytest

from granpde import closures, linear, load_case, stencils
from granpde.analysis import plugs as diagnostics
from granpde.model import GranularFlowPDE
from granpde.run import simulate

from .conftest import CASES, slow_except

CASE = CASES / "plug_train.toml"


@pytest.fixture(scope="module")
def small():
    """The shipped case on 32 points (same compiled kernels as the full case)."""
    return GranularFlowPDE(load_case(CASE, {"domain.points": 32}))


@pytest.fixture(scope="module")
def filtered():
    """Spectral plug-length factor on the wall stress only, gravity forcing."""
    case = load_case(
        CASE,
        {
            "domain.points": 32,
            "closure.plug_length": "spectral",
            "closure.filter_grain_stress": False,
            "physics.plug_length_a": 5e-3,
            "forcing.mode": "gravity",
        },
    )
    return GranularFlowPDE(case)


def test_family_fields_and_terms(small):
    fam = small.family
    assert fam.fields == ("p", "v", "c")
    assert {t.name for t in fam.flux_terms} == {"compression", "pressure_diffusion", "grain_continuity"}
    assert fam.holds_mean and fam.forcing is closures.force_grain_flux


@pytest.mark.parametrize("which", slow_except(["small", "filtered"], {"small"}))
def test_linearisation_matches_numerical_jacobian(which, request):
    """The three-field A(k) (complex step + symbols, flux terms included) equals
    the finite-difference Jacobian of the compiled rhs, block by block.

    Central differences with a relative step 1e-6 are accurate to ~1e-10 of
    the block's largest entry here; 1e-7 leaves room and is still far below
    the O(1) error of any wrong symbol or missing term.
    """
    model = request.getfixturevalue(which)
    J_lin = linear.grid_jacobian(model)
    J_num = linear.numerical_jacobian(model)
    n = model.case.domain.points
    scale = np.abs(J_num).max()
    for a in range(3):
        for b in range(3):
            blk = np.s_[a * n : (a + 1) * n, b * n : (b + 1) * n]
            assert np.abs(J_lin[blk] - J_num[blk]).max() <= 1e-7 * scale, (a, b)


def _hand_matrix(case, k):
    """Continuous A(k) of the plug-train closure, derived by hand (docs/plugs.md).

    Perturbations (p, v, c) ~ exp(ikz) about (0, v_0, c_0), a = 0, held flux:
        p_t = -v0 ik p - gamma/(1-c0) ik v - B1 k^2 p
        v_t = -P0/(rho c0) ik p - [v0 (1 + b/(kappa c0)) ik + 2g/v0 + eta k^2/(rho c0)] v
              - [Pi'(c0) ik/(rho c0) + g (n-1)/c0] c
        c_t = -c0 ik v - v0 ik c
    """
    ph = case.physics
    v0, c0, g, rho, n = case.v0, ph.compactness, ph.gravity, ph.grain_density, ph.wall_exponent
    dpi = ph.granular_pressure * ph.max_compactness / (ph.max_compactness - c0) ** 2
    ik = 1j * k
    A = np.zeros((k.size, 3, 3), dtype=complex)
    A[:, 0, 0] = -v0 * ik - case.B1 * k**2
    A[:, 0, 1] = -ph.gamma / (1 - c0) * ik
    A[:, 1, 0] = -ph.p_atm / (rho * c0) * ik
    A[:, 1, 1] = -v0 * (1 + case.b / (ph.redirection * c0)) * ik - 2 * g / v0 - ph.grain_viscosity * k**2 / (rho * c0)
    A[:, 1, 2] = -dpi * ik / (rho * c0) - g * (n - 1) / c0
    A[:, 2, 1] = -c0 * ik
    A[:, 2, 2] = -v0 * ik
    return A


def test_continuous_matrix_matches_hand_derivation(small):
    k = np.linspace(0.05, 8.0, 40) / small.case.D
    A = linear.matrix(small, k)
    H = _hand_matrix(small.case, k)
    assert np.abs(A - H).max() <= 1e-9 * np.abs(H).max()


@pytest.mark.slow  # a kernel variant of its own
def test_unstable_band_with_short_wave_cutoff(small):
    """A finite band grows (kinematic-wave instability); short waves are cut off by
    eta, the longest waves are stabilised by the air's acoustic coupling."""
    D = small.case.D
    kD = np.linspace(0.02, 10.0, 1000)
    omega, _ = linear.dispersion(small, kD / D)
    growth = omega[0].imag
    unstable = kD[growth > 0]
    assert unstable.size and 0.1 < unstable.min() < 0.4  # long-wave cut-off (measured 0.21)
    assert np.all(np.diff(np.nonzero(growth > 0)[0]) == 1)  # one connected band
    assert 2.0 < unstable.max() < 4.0  # cut-off (measured 2.70)
    assert np.all(growth[kD > 4.0] < 0)
    i = int(np.argmax(growth))
    assert 0.8 < kD[i] < 1.5 and growth[i] > 0.3
    # with no grain viscosity the band has no cut-off within kD < 10
    nov = GranularFlowPDE(small.case.with_overrides({"physics.grain_viscosity": 0.0}))
    assert np.all(linear.dispersion(nov, kD[kD > 1] / D)[0][0].imag > 0)


@pytest.mark.slow
def test_growth_matches_semidiscrete_theory():
    """Small-amplitude nonlinear run (rk4) grows at the semi-discrete rate (< 1e-3)."""
    from granpde.analysis.verify import measure

    case = load_case(
        CASE,
        {
            "domain.points": 32,  # dz = 0.78 D: the mode kD = 1.005 grows on this grid
            "domain.length_over_D": 25.0,
            "solver.name": "rk4",
            "output.t_end": 0.5,
            "output.interval": 5e-4,
            "initial.noise_amplitude": 0.0,
        },
    )
    meas = measure(case, modes=[4])
    top = [m for m in meas.modes if m.branch == 0][0]
    assert top.omega_semidiscrete.imag > 0
    assert abs(top.omega.imag - top.omega_semidiscrete.imag) < 1e-3 * abs(top.omega_semidiscrete.imag)


def _random_state(model, seed=3):
    rng = np.random.default_rng(seed)
    n = model.case.domain.points
    u = model.uniform_state()
    u[0] += 1e-3 * rng.standard_normal(n)
    u[1] *= 1 + 0.5 * rng.standard_normal(n)
    u[2] = rng.uniform(0.2, 0.63, n)
    return u


def test_conservation_to_roundoff(small):
    """Semi-discrete: sum c, sum (1-c) rho_a and the held flux sum c v have zero rate."""
    u = _random_state(small)
    du = small.rhs(u)
    p, v, c = u
    pt, vt, ct = du
    gamma = small.case.physics.gamma
    eps = np.finfo(float).eps * u.shape[1]
    assert abs(ct.sum()) <= 10 * eps * np.abs(ct).max()
    rho = (1 + p) ** (1 / gamma)
    air = (1 - c) * rho * pt / (gamma * (1 + p)) - rho * ct
    assert abs(air.sum()) <= 10 * eps * np.abs(air).max()
    flux = ct * v + c * vt
    assert abs(flux.sum()) <= 10 * eps * np.abs(flux).max()


def test_grain_mass_conserved_in_a_run(small):
    case = small.case.with_overrides({"solver.name": "rk4", "output.t_end": 2e-3, "output.interval": 1e-3})
    ds = simulate(case, initial=_mild_state(small))
    mass = ds["c"].mean("z").values
    assert np.abs(mass - mass[0]).max() <= 1e-14


def _mild_state(model):
    u = model.uniform_state()
    z = model.grid.axes_coords[0]
    k = 2 * np.pi * 3 / model.case.length
    u[2] += 0.02 * np.sin(k * z)
    u[1] *= 1 + 0.05 * np.cos(k * z)
    return u


def test_positivity_clip():
    """One Euler step at |v| dt/dz <= 1/2 keeps c >= 0 at a front into empty cells;
    the unclipped third-order face values would make it negative."""
    n, dz = 16, 1e-3
    c = np.where(np.arange(n) < 8, 0.6, 0.0)
    v = np.full(n, 0.05)
    dt = 0.5 * dz / 0.05
    vf = stencils.face_average(v)
    new = c - dt * stencils.face_divergence(stencils.face_upwind3(c, vf) * vf, dz)
    assert new.min() >= 0.0
    assert abs(new.sum() - c.sum()) < 1e-14
    raw = (-np.roll(c, 1) + 5 * c + 2 * np.roll(c, -1)) / 6
    assert (c - dt * stencils.face_divergence(raw * vf, dz)).min() < 0


def test_face_symbols_match_operators():
    n, dz = 24, 0.01
    z = dz * np.arange(n)
    for m in (1, 5, 11):
        k = 2 * np.pi * m / (n * dz)
        e = np.exp(1j * k * z)
        for op, f in [
            ("average", lambda u: stencils.face_average(u)),
            ("gradient", lambda u: stencils.face_gradient(u, dz)),
            ("divergence", lambda u: stencils.face_divergence(u, dz)),
        ]:
            out = f(e.real) + 1j * f(e.imag)
            assert np.allclose(out, stencils.face_symbol(op, k, dz) * e, atol=1e-12 * max(1, k))
        # upwind3 is linear while the clip is inactive: test on a positive state
        base = 1.0 + 0.01 * e
        vel = np.ones(n)
        out = stencils.face_upwind3(base.real, vel) - 1.0 + 1j * (stencils.face_upwind3(1.0 + 0.01 * e.imag, vel) - 1.0)
        assert np.allclose(out, 0.01 * stencils.face_symbol("upwind3", k, dz, 1.0) * e, atol=1e-13)
        out = stencils.face_upwind3(base.real, -vel) - 1.0 + 1j * (stencils.face_upwind3(1.0 + 0.01 * e.imag, -vel) - 1.0)
        assert np.allclose(out, 0.01 * stencils.face_symbol("upwind3", k, dz, -1.0) * e, atol=1e-13)


def test_paper_family_unchanged():
    """The paper family has no flux terms and its generated rhs has no face code."""
    from granpde.kernels import _rhs_source

    model = GranularFlowPDE(load_case(CASES / "default.toml", {"domain.points": 16}))
    assert model.family.flux_terms == []
    assert "face_" not in _rhs_source(model.family, model.scheme)


@pytest.mark.slow
def test_short_plug_train_saturates():
    """A small domain (two wavelengths of the fastest mode) saturates into two plugs:
    bounded, physical, stationary, flux held, mass conserved."""
    case = load_case(
        CASE,
        {
            "domain.points": 32,
            "domain.length_over_D": 12.5,
            "solver.name": "etdrk4",
            "output.t_end": 15.0,
            "output.interval": 0.1,
            "initial.modes": [{"field": "c", "n": 2, "amplitude": 1e-2}],
        },
    )
    ds = simulate(case)
    s = diagnostics.summary(ds)
    c = ds["c"].values
    assert c.min() > 0 and c.max() < case.physics.max_compactness
    assert (ds["pressure"].values > 0).all()
    assert s["saturated"] and s["n_plugs"] == 2
    assert s["wavelength_over_D"] == pytest.approx(6.25)
    assert 0.015 < s["amplitude"] < 0.03  # rms of c: well above the seed (0.006)
    assert s["celerity"] < 0  # plugs travel up the tube (lab frame)
    assert s["grain_mass_drift"] < 1e-13
    assert s["flux_drift"] < 1e-3
    assert math.isclose(s["celerity"], s["celerity_phase"], rel_tol=0.02)


def test_info_reports_plug_train_balance(small):
    """granpde info: the wall stress balances gravity at the basic state; flux terms listed."""
    from granpde.cli.info import info_dict

    d = info_dict(small.case)
    assert d["wall_stress_at_v0"] == pytest.approx(d["gravity_force"], rel=1e-12)
    assert {"grain_continuity", "compression", "pressure_diffusion"} <= set(d["terms"])
