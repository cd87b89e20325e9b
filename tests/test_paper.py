"""The paper's printed linear theory (granpde.analysis.paper) against granpde's own.

Physics-note facts checked here: 2 (factor 2 in the wall linearisation),
3 (Hurwitz-Bilharz stability of the resistive sign), 4 (the published band),
5 (the printed quartic's misprints), 6 (-i omega in the matrix).
"""

import math

import numpy as np
import pytest
import sympy as sp

from granpde import closures, linear, load_case
from granpde.analysis import paper
from granpde.model import GranularFlowPDE

from .conftest import CASES


@pytest.fixture(scope="module")
def fig3():
    return load_case(CASES / "paper_fig3.toml")


@pytest.fixture(scope="module")
def resistive(fig3):
    return fig3.with_overrides({"closure.wall_stress_sign": "resistive"})


KD = np.concatenate([np.linspace(0.002, 0.2, 45), np.linspace(0.25, 5.0, 20)])


# ------------------------------------------------------------ coefficients
def test_printed_coefficients_and_normalisations(fig3):
    # the paper's numbers, evaluated here from its formulas (eqs. 10-12) by hand
    rho, c, d, D, W = 2500.0, 0.6, 0.125e-3, 10e-3, 5e-3
    mu_s, b, kappa = math.tan(math.radians(32.0)), 0.072 / D, 0.5
    B1, B3, B5 = paper.printed_B(fig3)
    assert pytest.approx(1.4 * 1e5 * 0.4**2 * d**2 / (1.8e-5 * 180 * c**2), rel=1e-14) == B1
    assert pytest.approx(0.300, abs=5e-4) == B1  # physics note: B_1 ~ 0.300 m^2/s
    assert pytest.approx(rho / kappa * b, rel=1e-14) == B3
    assert pytest.approx(2 * rho * mu_s / D * b, rel=1e-14) == B5
    assert fig3.v0 == pytest.approx(4 * W / (c * rho * math.pi * D**2), rel=1e-14)
    assert paper.t_d(fig3) == pytest.approx(18 * 1.8e-5 / (9.81 * d * rho), rel=1e-14)
    assert paper.t_d(fig3) == pytest.approx(1.06e-4, rel=5e-3)
    assert paper.kD(fig3, 15.0) == pytest.approx(0.15)
    assert paper.k_from_kD(fig3, 0.15) == pytest.approx(15.0)
    # the published sign flips B_5, exact coefficients double it (physics note facts 2, 4)
    assert paper.effective_B(fig3)[2] == pytest.approx(-B5)
    exact = fig3.with_overrides({"closure.coefficients": "exact", "closure.wall_stress_sign": "resistive"})
    assert paper.effective_B(exact)[2] == pytest.approx(2 * B5)


def test_wall_linearisation_is_twice_the_printed_B5(fig3):
    """Fact 2: d/dv [(2/R) (1/2) rho_s mu_s b v^2] = (4/D) rho_s mu_s b v_0 = 2 B_5 v_0."""
    rho_c = fig3.physics.grain_density * fig3.physics.compactness
    _, _, B5 = paper.printed_B(fig3)
    slopes = {}
    for coef in ("exact", "published"):
        case = fig3.with_overrides({"closure.coefficients": coef, "closure.wall_stress_sign": "resistive"})
        model = GranularFlowPDE(case)
        term = next(t for t in model.family.terms if t.name == "wall_stress")
        lin = linear.term_linearisation(term, model.family.basic_state(case), model.prm)
        slopes[coef] = lin["u"][closures.I_V]
    # the wall term per unit grain mass, differentiated by central differences of the formula
    sigma = lambda v: (2 / fig3.R) * 0.5 * fig3.physics.grain_density * fig3.mu_s * fig3.b * v**2  # noqa: E731
    h = 1e-6 * fig3.v0
    exact_slope = -(sigma(fig3.v0 + h) - sigma(fig3.v0 - h)) / (2 * h) / rho_c
    assert slopes["exact"] == pytest.approx(exact_slope, rel=1e-9)
    assert slopes["exact"] == pytest.approx(-(4 / fig3.D) * fig3.physics.grain_density * fig3.mu_s * fig3.b * fig3.v0 / rho_c, rel=1e-12)
    assert slopes["published"] == pytest.approx(-B5 * fig3.v0 / rho_c, rel=1e-12)
    assert slopes["exact"] / slopes["published"] == pytest.approx(2.0, rel=1e-12)


# ------------------------------------------ the paper's quadratic == granpde
@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"closure.wall_stress_sign": "resistive"},
        {"closure.coefficients": "exact"},
        {"closure.plug_length": "spectral", "physics.plug_length_a": 2e-3},
        {"closure.plug_length": "fixed", "physics.plug_length_a": 2e-3, "closure.plug_wavelength": 0.1},
    ],
    ids=["fig3", "resistive", "exact", "spectral-a", "fixed-a"],
)
def test_retyped_quadratic_equals_linearised_closures(fig3, overrides):
    """The paper's determinant (retyped) has the roots of A(k) built from the running kernels."""
    case = fig3.with_overrides(overrides)
    k = paper.k_from_kD(case, KD)
    omega, _ = linear.dispersion(case, k)
    quad = paper.quadratic_roots(case, k)
    np.testing.assert_allclose(omega, quad, rtol=1e-9, atol=1e-9 * np.abs(quad).max())


# -------------------------------------------------------------- fact 6
def test_real_equations_are_the_determinant_with_minus_i_omega():
    """The paper's two real equations (its A_1..A_8) are Re/Im of det with -i omega, not -omega."""
    wr, wi, k = sp.symbols("omega_r omega_i k", real=True)
    B1, B3, B5, rc, v0, gp = sp.symbols("B1 B3 B5 rho_c v0 gP", positive=True)
    A = {
        "A1": B3 * v0 + 2 * rc * v0, "A2": rc * B1, "A3": B5 * v0, "A4": 2 * rc, "A5": B5 * v0**2,
        "A6": rc * v0 * B1 + B3 * B1 * v0, "A7": B3 * v0 / rc + 2 * v0,
        "A8": -(v0**2) - B3 * v0**2 / rc + v0 * B5 * B1 / rc + gp / rc,
    }
    eq1 = -(wr**2) + wi**2 + A["A7"] * k * wr + (B5 * v0 / rc + B1 * k**2) * wi + A["A8"] * k**2
    eq2 = wr * (A["A2"] * k**2 + A["A3"] + A["A4"] * wi) - A["A1"] * k * wi - A["A6"] * k**3 - A["A5"] * k
    w = wr + sp.I * wi

    def det(first):
        m11 = first + v0 * sp.I * k + B1 * k**2
        m22 = rc * (-sp.I * w + v0 * sp.I * k) + B3 * v0 * sp.I * k + B5 * v0
        return sp.expand((m11 * m22 - gp * sp.I * k * sp.I * k) / rc)

    good = det(-sp.I * w)
    assert sp.simplify(sp.re(good) - eq1) == 0
    assert sp.simplify(sp.im(good) + eq2 / rc) == 0
    bad = det(-w)  # the (1,1) entry as printed
    assert sp.simplify(sp.re(bad) - eq1) != 0


# -------------------------------------------------------------- fact 5
def _quartic_by_resultant():
    """Eliminate omega_r from the paper's real equations with sympy (independent of paper.py).

    Returns a function of the A's, B_1 and k giving the quartic's coefficients
    (highest power of omega_i first).
    """
    wr, wi, k = sp.symbols("wr wi k")
    names = ("A1", "A2", "A3", "A4", "A5", "A6", "A7", "A8", "A9", "B1")
    A = dict(zip(names, sp.symbols(names)))
    eq1 = -(wr**2) + wi**2 + A["A7"] * k * wr + (A["A9"] + A["B1"] * k**2) * wi + A["A8"] * k**2
    eq2 = wr * (A["A2"] * k**2 + A["A3"] + A["A4"] * wi) - A["A1"] * k * wi - A["A6"] * k**3 - A["A5"] * k
    coeffs = sp.Poly(sp.resultant(eq1, eq2, wr), wi).all_coeffs()
    f = sp.lambdify([*A.values(), k], coeffs)
    return lambda a, kk: np.array(f(*(a[n] for n in names), kk), dtype=float)


@pytest.mark.parametrize("kd", [0.005, 0.05, 0.15, 1.0])
def test_correct_quartic_is_the_resultant(fig3, kd):
    k = kd / fig3.D
    C = paper.correct_quartic(fig3, k)[:, 0]
    a = {n: float(np.asarray(v).ravel()[0]) for n, v in paper.A_coefficients(fig3, k).items()}
    R = _quartic_by_resultant()(a, k)
    assert R.size == 5
    np.testing.assert_allclose(C / C[0], R / R[0], rtol=1e-10, atol=1e-12 * np.abs(R / R[0]).max())


@pytest.mark.parametrize("sign", ["published", "resistive"])
def test_correct_quartic_real_roots_are_im_omega(fig3, sign):
    """Fact 5: the correct quartic's real roots are Im omega of the quadratic's two roots (only those)."""
    case = fig3.with_overrides({"closure.wall_stress_sign": sign})
    k = paper.k_from_kD(case, KD)
    roots = paper.quartic_real_roots(paper.correct_quartic(case, k))
    im = paper.quadratic_roots(case, k).imag
    assert np.all(np.isnan(roots[2:]))  # exactly two real roots at every k
    np.testing.assert_allclose(roots[:2], im, rtol=1e-6, atol=1e-8 * np.abs(im).max())


def test_printed_quartic_differs(fig3):
    """Fact 5: printed C_3, C_4 differ by 2 A_2 A_3 (1 - k^2) and A_7 A_1 A_2 (k^3 - k^4)."""
    k = paper.k_from_kD(fig3, KD)
    P, C = paper.printed_quartic(fig3, k), paper.correct_quartic(fig3, k)
    a = paper.A_coefficients(fig3, k)
    np.testing.assert_array_equal(P[[0, 1, 4]], C[[0, 1, 4]])
    np.testing.assert_allclose(P[2] - C[2], 2 * a["A2"] * a["A3"] * (1 - k**2), rtol=1e-6)
    np.testing.assert_allclose(P[3] - C[3], a["A7"] * a["A1"] * a["A2"] * (k**3 - k**4), rtol=1e-6, atol=1e-6 * np.abs(C[3]).max())
    # the differences are not homogeneous in k: they vanish only at k = 1 m^-1 (kD = 0.01 for D = 10 mm)
    one = paper.quartic_real_roots(paper.printed_quartic(fig3, [1.0]))[:, 0]
    np.testing.assert_allclose(one[:2], paper.quadratic_roots(fig3, [1.0]).imag[:, 0], rtol=1e-6)
    # elsewhere the printed roots are not the growth rates: at kD = 0.05 it has no real root at all,
    # at kD = 0.15 its roots miss Im omega by far more than round-off
    pr = paper.quartic_real_roots(paper.printed_quartic(fig3, paper.k_from_kD(fig3, [0.05, 0.15])))
    assert np.all(np.isnan(pr[:, 0]))
    im = paper.quadratic_roots(fig3, paper.k_from_kD(fig3, [0.15])).imag[:, 0]
    assert np.max(np.abs(pr[:2, 1] - im)) > 1e-2 * np.abs(im).max()


# ------------------------------------------------------ facts 3 and 4
def test_hurwitz_bilharz_criterion_matches_roots():
    """The quadratic Hurwitz-Bilharz conditions agree with the roots of random complex quadratics."""
    rng = np.random.default_rng(3)
    a1 = rng.normal(size=2000) + 1j * rng.normal(size=2000)
    a0 = rng.normal(size=2000) + 1j * rng.normal(size=2000)
    d1 = a1.real
    d2 = a1.real**2 * a0.real + a1.real * a1.imag * a0.imag - a0.imag**2
    disc = np.sqrt(a1 * a1 - 4 * a0)
    stable = np.maximum(((-a1 + disc) / 2).real, ((-a1 - disc) / 2).real) < 0
    assert stable.any() and (~stable).any()
    np.testing.assert_array_equal((d1 > 0) & (d2 > 0), stable)


def test_resistive_sign_hurwitz_positive(resistive):
    k = np.logspace(-3, 4, 300)
    for coef in ("published", "exact"):
        d1, d2 = paper.hurwitz_bilharz(resistive.with_overrides({"closure.coefficients": coef}), k)
        assert np.all(d1 > 0) and np.all(d2 > 0)
    assert paper.cutoff_k(resistive).size == 0


def test_published_cutoffs(fig3):
    """Delta_2 = 0 gives the two branches' cut-offs; the larger is the band's edge kD = 0.1508."""
    kc = paper.cutoff_k(fig3) * fig3.D
    assert kc.size == 2
    assert kc[1] == pytest.approx(0.1508, abs=2e-4)
    # each is a zero of a branch's growth rate
    growth = paper.quadratic_roots(fig3, kc / fig3.D).imag
    assert np.min(np.abs(growth), axis=0) == pytest.approx([0, 0], abs=1e-9)
    band = linear.unstable_band(fig3, np.linspace(0, 0.2, 201) / fig3.D)
    assert band[0][1] * fig3.D == pytest.approx(kc[1], rel=1e-9)
