"""granpde.linear: the dispersion relation derived from the running closures.

The strongest checks compare the semi-discrete theory with a finite-difference
Jacobian of the compiled right-hand side the simulator integrates.  Grids are
small (N = 24-32) and term sets are shared, so that few kernels compile.
"""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import assume as hyp_assume
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from granpde import Case, linear, load_case
from granpde.analysis import dispersion as linear_results
from granpde.analysis import paper
from granpde.model import GranularFlowPDE

from .conftest import CASES, slow_except

ALL_TERMS = linear_results._PAPER_TERMS


@pytest.fixture(scope="module")
def fig3():
    return load_case(CASES / "paper_fig3.toml")


@pytest.fixture(scope="module")
def fig3_kD():
    return np.unique(np.concatenate([np.linspace(0, 5, 1001), np.linspace(0, 0.2, 401)]))


# ------------------------------------------------------ paper_fig3 (issue)
def test_fig3_unstable_band(fig3, fig3_kD):
    """Unstable exactly for 0 < kD < 0.1508 (+-0.002): lambda/D > 41.7."""
    bands = linear.unstable_band(fig3, fig3_kD / fig3.D)
    assert len(bands) == 1
    lo, hi = (x * fig3.D for x in bands[0])
    assert lo == 0.0
    assert hi == pytest.approx(0.1508, abs=2e-3)
    assert 2 * np.pi / hi == pytest.approx(41.7, abs=0.1)
    growth = linear.top_growth(fig3, fig3_kD[1:] / fig3.D)
    inside = fig3_kD[1:] < hi - 1e-9
    assert np.all(growth[inside] > 0) and np.all(growth[~inside] < 0)


def test_fig3_fastest_growth_at_long_wave_end(fig3, fig3_kD):
    res = linear_results.analyse(fig3, fig3_kD / fig3.D)
    fast = res["fastest"]
    assert fast["at_long_wave_end"]
    assert fast["kD"] == pytest.approx(fig3_kD[1])
    assert fast["growth_td"] == pytest.approx(0.0067, abs=1e-4)
    # k -> 0+: the upper branch tends to omega_i = |delta| = B_5 v_0/(rho_s c) (physics note fact 7)
    delta = paper.printed_B(fig3)[2] * fig3.v0 / (fig3.physics.grain_density * fig3.physics.compactness)
    assert fast["long_wave_limit"] == pytest.approx(delta, rel=1e-6)
    assert fast["long_wave_limit_td"] == pytest.approx(0.0067, abs=1e-4)
    # growth decreases monotonically from the long-wave end: no interior maximum on the top branch
    top = res["omega"][0].imag[1:]
    assert np.all(np.diff(top[res["kD"][1:] < 0.14]) < 0)


def test_fig3_resistive_sign_is_stable(fig3):
    case = fig3.with_overrides({"closure.wall_stress_sign": "resistive"})
    kD = np.logspace(-4, 2, 600)
    assert np.max(linear.top_growth(case, kD / case.D)) < 0
    assert linear.unstable_band(case, kD / case.D) == []


# ---------------------------------------------- property test: resistive
_POS = dict(allow_nan=False, allow_infinity=False)


@st.composite
def resistive_cases(draw):
    logu = lambda lo, hi: 10 ** draw(st.floats(lo, hi, **_POS))  # noqa: E731
    physics = {
        "tube_diameter": logu(-3, -1),
        "mass_flow_rate": logu(-5, -1),
        "grain_density": logu(2.5, 4),
        "compactness": draw(st.floats(0.05, 0.9, **_POS)),
        "redirection": logu(-1, 0.5),
        "friction_angle_deg": draw(st.floats(5, 80, **_POS)),
        "surface_tension": logu(-4, -0.5),
        "p_atm": logu(3, 6),
        "gamma": draw(st.floats(1.0, 1.7, **_POS)),
        "air_viscosity": logu(-6, -4),
        "plug_length_a": draw(st.sampled_from([0.0, 1e-3, 1e-2])),
    }
    # grains smaller than the tube: d/D in [1e-4, 0.5]
    physics["grain_diameter"] = physics["tube_diameter"] * logu(-4, np.log10(0.5))
    closure = {
        "wall_stress_sign": "resistive",
        "coefficients": draw(st.sampled_from(["exact", "published"])),
        "plug_length": draw(st.sampled_from(["fixed", "spectral"])),
    }
    # the loader refuses d > D/10 and c >= max_compactness: those draws are not cases
    hyp_assume(physics["grain_diameter"] <= 0.1 * physics["tube_diameter"] and physics["compactness"] < 0.64)
    return Case({"physics": physics, "closure": closure, "domain": {"points": 32}})


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(resistive_cases())
def test_resistive_sign_never_grows(case):
    """Facts 3: with the resisting wall stress no branch grows, for any positive parameters."""
    # the continuous theory differentiates the kernels' source: nothing compiles per example
    # (that it is the compiled code's Jacobian is the business of the Jacobian tests below)
    k = np.logspace(-4, 3, 120) / case.D
    lam = np.linalg.eigvals(linear.matrix(linear.LinearisedCase(case), k))
    scale = np.abs(lam).max(axis=1)
    assert np.all(lam.real <= 1e-10 * scale[:, None])
    # the same parameters with the published sign grow at long waves (so the test can fail):
    # omega_i -> |delta| = |B_5| v_0/(rho_s c) for k << |delta|/c_s, sqrt(|delta|/B_1)
    flipped = case.with_overrides({"closure.wall_stress_sign": "published"})
    B1, _, _ = paper.effective_B(flipped, 0.0)
    # |d/dv| of the wall term chi mu_s b E v^2/(R c_0), written out here
    chi = 1.0 if case.closure.coefficients == "exact" else 0.5
    a = case.physics.plug_length_a

    def wall_rate(k):
        E = math.exp(-a * k) if case.closure.plug_length == "spectral" else math.exp(-a * 2 * math.pi / case.plug_wavelength)
        return 2 * chi * case.mu_s * case.b * E * case.v0 / (case.R * case.physics.compactness)

    delta = wall_rate(0.0)
    k_long = 1e-3 * min(delta / case.c_s, np.sqrt(delta / B1))
    delta = wall_rate(k_long)
    # The asymptote holds for flows slower than the mixture's sound speed.  Hypothesis found
    # scenes far outside (v_0 = 509 m/s against c_s = 2.3 m/s) where the computed top growth
    # jumps from 7e7 1/s at kD = 1e-6 to -3.2 1/s at kD = 3.2e-6: not a long-wave limit there.
    # With v_0 < c_s, 3000 drawn scenes all agree to 1e-3.
    if case.v0 < case.c_s:
        assert linear.top_growth(flipped, [k_long])[0] == pytest.approx(delta, rel=1e-3)


# ---------------------------------------- semi-discrete vs continuous
@pytest.mark.parametrize("scheme,order", [("upwind1", 1), ("upwind2", 2), ("centred", 2)])
def test_semidiscrete_growth_converges_at_scheme_order(fig3, scheme, order):
    """Growth rate of the unstable branch on the grid -> continuous one, error ~ dz^order."""
    case = fig3.with_overrides({"numerics.scheme": scheme})
    k = 2 * np.pi * np.array([1, 2, 4]) / case.length  # grid modes inside the band (kD < 0.15)
    conv = linear.semidiscrete_convergence(case, k, points=(200, 400, 800, 1600), branch=0)
    err = conv["growth_error"]
    assert np.all(np.diff(err) < 0)
    assert conv["growth_order"][-1] == pytest.approx(order, abs=0.05)
    assert np.all(np.abs(conv["growth_order"] - order) < 0.1)
    # on the case's own grid (N = 400) the discretisation error is small against the growth rate
    exact = linear.dispersion(case, k)[0][0].imag
    assert err[1] < 0.03 * exact.min()


def test_spectral_scheme_has_the_continuous_dispersion(fig3):
    case = fig3.with_overrides({"numerics.scheme": "spectral", "domain.points": 64})
    k = linear.semidiscrete_dispersion(case)[0][1:-1]  # resolved modes (no Nyquist)
    cont, _ = linear.dispersion(case, k)
    disc, _ = linear.dispersion(case, k, discrete=True)
    np.testing.assert_allclose(disc, cont, rtol=1e-13)


# ------------------------------------------- the code that runs: Jacobians
def _match_eigenvalues(a, b):
    cost = np.abs(a[:, None] - b[None, :])
    i, j = linear_sum_assignment(cost)
    return cost[i, j]


JACOBIAN_CASES = {
    "upwind2-flow_rate": {"numerics.scheme": "upwind2"},
    "upwind1": {"numerics.scheme": "upwind1"},
    "centred": {"numerics.scheme": "centred"},
    "spectral": {"numerics.scheme": "spectral"},
    "spectral-filter-a": {
        "numerics.scheme": "spectral",
        "closure.plug_length": "spectral",
        "physics.plug_length_a": 0.02,
        "closure.wall_stress_sign": "resistive",
        "closure.coefficients": "exact",
        "forcing.mode": "balanced",
    },
    "upwind2-fixed-a-gravity": {"physics.plug_length_a": 0.02, "closure.plug_wavelength": 0.1, "forcing.mode": "gravity"},
}


@pytest.mark.parametrize("name", slow_except(list(JACOBIAN_CASES), {"upwind2-flow_rate", "upwind2-fixed-a-gravity"}))
def test_semidiscrete_theory_is_the_jacobian_of_the_compiled_rhs(fig3, name):
    """A(k) on the grid == finite-difference Jacobian of model.rhs (matrix and spectrum)."""
    case = fig3.with_overrides({"domain.points": 32, "domain.length_over_D": 64.0, **JACOBIAN_CASES[name]})
    model = GranularFlowPDE(case)
    J_fd = linear.numerical_jacobian(model)
    J = linear.grid_jacobian(model)
    scale = np.abs(J_fd).max()
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-8 * scale)
    lam = linear.grid_eigenvalues(model)
    lam_fd = np.linalg.eigvals(J_fd)
    assert lam.size == lam_fd.size == 2 * 32
    assert _match_eigenvalues(lam, lam_fd).max() < 1e-7 * np.abs(lam_fd).max()


# ------------------------------------------------- term switches
COMBOS = {
    "all": {},
    "no-closures": {"terms.grain_stress": False, "terms.wall_stress": False},
    "frozen-B-no-advection": {"terms.nonlinear_diffusion": False, "terms.pressure_advection": False, "terms.grain_advection": False},
    "decoupled": {"terms.compression": False, "terms.pressure_gradient": False},
    "no-diffusion": {"terms.pressure_diffusion": False},
}


def _hand_matrix(case, k, on):
    """A(k) of the paper family in (p, v), written out term by term (for the test only)."""
    ph = case.physics
    rc = ph.grain_density * ph.compactness
    chi = 1.0 if case.closure.coefficients == "exact" else 0.5
    s = 1.0 if case.closure.wall_stress_sign == "resistive" else -1.0
    E = np.exp(-ph.plug_length_a * 2 * np.pi / case.plug_wavelength)
    A = np.zeros((k.size, 2, 2), complex)
    ik = 1j * k
    if on["pressure_advection"]:
        A[:, 0, 0] += -case.v0 * ik
    if on["pressure_diffusion"]:
        A[:, 0, 0] += -case.B1 * k**2
    if on["compression"]:
        A[:, 0, 1] += -ph.gamma / (1 - ph.compactness) * ik
    if on["pressure_gradient"]:
        A[:, 1, 0] += -ph.p_atm / rc * ik
    if on["grain_advection"]:
        A[:, 1, 1] += -case.v0 * ik
    if on["grain_stress"]:
        A[:, 1, 1] += -case.b * E / (ph.redirection * ph.compactness) * case.v0 * ik
    if on["wall_stress"]:
        A[:, 1, 1] += -s * chi * 2 * case.mu_s * case.b * E * case.v0 / (case.R * ph.compactness)
    return A


@pytest.mark.parametrize("name", slow_except(list(COMBOS), {"all"}))
def test_term_switches(fig3, name):
    case = fig3.with_overrides({"domain.points": 24, "physics.plug_length_a": 1e-3, **COMBOS[name]})
    on = {t: case.get(f"terms.{t}") for t in ALL_TERMS}
    model = GranularFlowPDE(case)
    assert [t.name for t in model.family.terms] == [t for t in ALL_TERMS if on[t]]
    k = np.linspace(0.5, 300, 40)
    np.testing.assert_allclose(linear.matrix(model, k), _hand_matrix(case, k, on), rtol=1e-10, atol=1e-12)
    J_fd = linear.numerical_jacobian(model)
    np.testing.assert_allclose(linear.grid_jacobian(model), J_fd, rtol=0, atol=1e-8 * np.abs(J_fd).max())
    omega, vec = linear.dispersion(model, k)
    assert omega.shape == (2, k.size) and vec.shape == (2, 2, k.size)
    assert np.all(np.diff(omega.imag, axis=0) <= 0)  # sorted by growth rate, descending
    # eigenvectors: A v = lambda v with omega = i lambda
    A = linear.matrix(model, k)
    for b in range(2):
        lhs = np.einsum("kij,jk->ik", A, vec[b])
        np.testing.assert_allclose(lhs, (-1j * omega[b]) * vec[b], atol=1e-9 * np.abs(A).max())


# -------------------------------------------------------------- CLI
def test_cli_dispersion_json_and_netcdf(fig3, tmp_path, capsys):
    import xarray as xr

    from granpde.cli import main

    out = tmp_path / "d.nc"
    assert main(["dispersion", str(CASES / "paper_fig3.toml"), "--kD", "0:0.2:101", "--kD", "0:5:51", "-o", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    (lo, hi), = data["unstable_band_kD"]
    assert lo == 0.0 and hi == pytest.approx(0.1508, abs=2e-3)
    assert data["fastest"]["at_long_wave_end"] and data["fastest"]["growth_td"] == pytest.approx(0.0067, abs=2e-4)
    ds = xr.load_dataset(out)
    assert ds.sizes["kD"] == len(data["kD"]) == 101 + 51 - 3  # union of the grids (0, 0.1, 0.2 shared)
    np.testing.assert_allclose(ds["omega_i"].values, np.array(data["omega_i"]))
    assert "quartic_printed" in ds and "quartic_correct" in ds
    np.testing.assert_allclose(ds.attrs["band_kD_high"], hi)
    # semi-discrete on the case's grid (upwind2, dz = D/2): the same edge up to the discretisation error
    assert main(["dispersion", str(CASES / "paper_fig3.toml"), "--kD", "0:0.2:41", "--discrete", "--json"]) == 0
    disc = json.loads(capsys.readouterr().out)
    assert disc["discrete"]
    (dlo, dhi), = disc["unstable_band_kD"]
    assert dhi != hi and dhi == pytest.approx(hi, rel=2e-3)


def test_cli_dispersion_text_resistive_and_errors(capsys, tmp_path):
    from granpde.cli import main

    png = tmp_path / "one.png"
    args = ["dispersion", str(CASES / "paper_fig3.toml"), "--set", "closure.wall_stress_sign=resistive", "--kD", "0:1:21", "--plot", str(png)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "unstable band: none" in text and "least damped" in text
    assert png.stat().st_size > 10_000
    assert main(["dispersion", str(CASES / "paper_fig3.toml"), "--kD", "0.2:0.1:5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--kD" in err


def test_plot_dispersion(fig3, tmp_path):
    from granpde.plotting import dispersion, save

    kD = np.linspace(0, 0.5, 51)
    ds = [linear_results.dispersion_dataset(c, kD / c.D) for c in (fig3, fig3.with_overrides({"closure.wall_stress_sign": "resistive"}))]
    png = save(dispersion(ds), tmp_path / "fig.png")
    assert png.stat().st_size > 10_000


def test_every_term_combination_continuous(fig3):
    """All 2^8 [terms] settings: A(k) of the linearised kernels == the hand-written one (no compile needed)."""
    import itertools

    names = (*ALL_TERMS, "nonlinear_diffusion")
    k = np.linspace(0.5, 300, 7)
    base = fig3.with_overrides({"physics.plug_length_a": 1e-3, "closure.coefficients": "exact"})
    for flags in itertools.product((True, False), repeat=len(names)):
        case = base.with_overrides({f"terms.{n}": f for n, f in zip(names, flags)})
        on = dict(zip(names, flags))
        A = linear.matrix(linear.LinearisedCase(case), k)
        np.testing.assert_allclose(A, _hand_matrix(case, k, on), rtol=1e-10, atol=1e-12, err_msg=str(on))
