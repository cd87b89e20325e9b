"""Grain-scale laws of the closure constants: physics.capillary_law and physics.viscosity_law.

The laws only set constants of the kernels (b, eta), so the simulator, the
linear module and the analytic Jacobian see them through the constants
vector; these tests check the values, the linearisation of the grain-stress
and viscosity terms against their exact symbols, and the validation.
"""

import math

import numpy as np
import pytest

from granpde import CaseError, closures, linear, load_case

from .conftest import CASES

RUN01 = CASES / "table1" / "run01.toml"


@pytest.mark.parametrize("law", ["gamma_over_D", "weber", "weber_bond"])
def test_capillary_law_values(law):
    case = load_case(RUN01, {"physics.capillary_law": law})
    ph = case.physics
    gam, rho, D, v0 = ph.surface_tension, ph.grain_density, case.D, case.v0
    expected = {
        "gamma_over_D": gam / D,
        "weber": gam / (rho * v0**2 * D),
        "weber_bond": gam / (rho * D * (v0**2 + ph.gravity * ph.grain_diameter)),
    }[law]
    assert case.b == pytest.approx(expected, rel=1e-14)
    assert closures.constants(case)[closures.K_B] == pytest.approx(expected, rel=1e-14)


def test_weber_law_falls_with_the_flow_rate():
    """b = Gamma/(rho_s v_0^2 D): doubling W quarters b; weber_bond tends to Gamma/(rho_s g d D) as W -> 0."""
    case = load_case(RUN01, {"physics.capillary_law": "weber"})
    double = case.with_overrides({"physics.mass_flow_rate": 2 * case.physics.mass_flow_rate})
    assert double.b == pytest.approx(case.b / 4, rel=1e-12)
    slow = load_case(RUN01, {"physics.capillary_law": "weber_bond", "physics.mass_flow_rate": 1e-9})
    ph = slow.physics
    assert slow.b == pytest.approx(ph.surface_tension / (ph.grain_density * ph.gravity * ph.grain_diameter * slow.D), rel=1e-9)


def test_viscosity_law_inertial_value():
    case = load_case(RUN01, {"physics.viscosity_law": "inertial", "physics.grain_viscosity_number": 7.0})
    ph = case.physics
    d = ph.grain_diameter
    expected = 7.0 * ph.grain_density * d * math.sqrt(ph.gravity * d)
    assert case.eta == pytest.approx(expected, rel=1e-14)
    assert closures.constants(case)[closures.K_ETA] == pytest.approx(expected, rel=1e-14)
    assert load_case(RUN01).eta == load_case(RUN01).physics.grain_viscosity


@pytest.mark.parametrize("law", ["weber", "weber_bond"])
def test_grain_stress_symbol_with_capillary_law(law):
    """The grain-stress term -(b/(kappa c)) v v_z adds exactly -i k (b/(kappa c_0)) v_0 to A_vv (continuous
    symbols) and nothing elsewhere, with b from the law: A(k) with the term minus A(k) without it."""
    case = load_case(RUN01, {"physics.capillary_law": law})
    off = case.with_overrides({"terms.grain_stress": False})
    k = np.array([0.3, 1.0, 3.0]) / case.D
    diff = linear.matrix(linear.LinearisedCase(case), k) - linear.matrix(linear.LinearisedCase(off), k)
    ph = case.physics
    expected = -1j * k * case.b / (ph.redirection * ph.compactness) * case.v0
    assert np.allclose(diff[:, 1, 1], expected, rtol=1e-9, atol=0)
    mask = np.ones((3, 3), bool)
    mask[1, 1] = False
    assert np.abs(diff[:, mask]).max() < 1e-9 * np.abs(expected).max()


def test_viscosity_symbol_with_inertial_law():
    """The viscosity term eta v_zz/(rho_s c) adds -k^2 eta/(rho_s c_0) to A_vv, eta from the law."""
    over = {"physics.viscosity_law": "inertial", "physics.grain_viscosity_number": 30.0}
    case = load_case(RUN01, over)
    off = load_case(RUN01, {"physics.grain_viscosity": 0.0})
    k = np.array([0.3, 1.0, 3.0]) / case.D
    diff = linear.matrix(linear.LinearisedCase(case), k) - linear.matrix(linear.LinearisedCase(off), k)
    expected = -k * k * case.eta / (case.physics.grain_density * case.physics.compactness)
    assert np.allclose(diff[:, 1, 1], expected, rtol=1e-9, atol=0)


def test_laws_equal_their_constants():
    """A case with a law has the same linear theory as the constant-law case at the law's values."""
    lawful = load_case(RUN01, {"physics.capillary_law": "weber_bond", "physics.viscosity_law": "inertial",
                               "physics.grain_viscosity_number": 12.0})
    plain = load_case(RUN01, {"physics.capillary_b": lawful.b, "physics.grain_viscosity": lawful.eta})
    k = np.geomspace(0.01, 10, 7) / lawful.D
    assert np.array_equal(linear.matrix(linear.LinearisedCase(lawful), k), linear.matrix(linear.LinearisedCase(plain), k))


@pytest.mark.parametrize(
    "over,key",
    [
        ({"physics.capillary_law": "weber", "physics.capillary_b": 2.0}, "physics.capillary_b"),
        ({"physics.viscosity_law": "inertial"}, "physics.grain_viscosity_number"),
        ({"physics.grain_viscosity_number": 3.0}, "physics.grain_viscosity_number"),
        ({"physics.capillary_law": "weber_number"}, "physics.capillary_law"),
        ({"physics.viscosity_law": "bagnold"}, "physics.viscosity_law"),
        ({"physics.viscosity_law": "inertial", "physics.grain_viscosity_number": -1.0}, "physics.grain_viscosity_number"),
        ({"physics.viscosity_law": "inertial", "physics.grain_viscosity_number": 3.0, "physics.grain_viscosity": 50.0},
         "physics.grain_viscosity"),
    ],
)
def test_law_validation_names_the_key(over, key):
    with pytest.raises(CaseError, match=key.replace(".", r"\.")):
        load_case(RUN01, over)
