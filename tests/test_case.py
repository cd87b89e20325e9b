"""Case files: table-driven validation, overrides, derived quantities."""

import math

import pytest

from granpde import Case, CaseError, load_case
from granpde.case import parse_overrides
from granpde.parameters import PARAMETERS

from .conftest import CASES


def test_defaults_are_the_papers_scene():
    c = Case({})
    assert c.v0 == pytest.approx(0.0424, abs=1e-4)
    assert pytest.approx(0.300, abs=1e-3) == c.B1
    assert c.c_s == pytest.approx(15.3, abs=0.05)
    assert c.t_d == pytest.approx(1.06e-4, rel=5e-3)
    assert c.mu_s == pytest.approx(math.tan(math.radians(32)))
    assert c.b == pytest.approx(0.072 / 0.01)


def test_every_table_entry_has_unit_and_description():
    for section, entries in PARAMETERS.items():
        for key, par in entries.items():
            assert par.description, f"{section}.{key}"
            assert par.unit is not None
            if par.kind == "choice":
                assert par.default in par.choices


@pytest.mark.parametrize(
    "values,key",
    [
        ({"physics": {"grain_diamter": 1e-4}}, "physics.grain_diamter"),
        ({"phsyics": {}}, "phsyics"),
        ({"physics": {"compactness": 1.2}}, "physics.compactness"),
        ({"physics": {"compactness": 0.0}}, "physics.compactness"),
        ({"physics": {"tube_diameter": -1.0}}, "physics.tube_diameter"),
        ({"physics": {"grain_diameter": 0}}, "physics.grain_diameter"),
        ({"physics": {"mass_flow_rate": "fast"}}, "physics.mass_flow_rate"),
        ({"physics": {"gravity": float("nan")}}, "physics.gravity"),
        ({"physics": {"p_atm": float("inf")}}, "physics.p_atm"),
        ({"domain": {"points": 4}}, "domain.points"),
        ({"domain": {"points": 64.5}}, "domain.points"),
        ({"terms": {"wall_stress": "yes"}}, "terms.wall_stress"),
        ({"closure": {"wall_stress_sign": "negative"}}, "closure.wall_stress_sign"),
        ({"solver": {"name": "magic"}}, "solver.name"),
        ({"initial": {"modes": [{"field": "q", "n": 1}]}}, "initial.modes[0].field"),
        ({"initial": {"modes": [{"field": "p", "n": 1, "amp": 1}]}}, "initial.modes[0].amp"),
        ({"output": {"t_end": 1.0, "interval": 2.0}}, "output.interval"),
    ],
)
def test_invalid_values_name_their_key(values, key):
    with pytest.raises(CaseError) as err:
        Case(values)
    msg = str(err.value)
    assert msg.startswith(key), msg
    assert "\n" not in msg


def test_broken_toml_is_a_case_error(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[physics\ngrain_diameter = ")
    with pytest.raises(CaseError, match="not valid TOML"):
        load_case(f)


def test_length_and_length_over_D_conflict(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[domain]\nlength = 0.5\nlength_over_D = 10\n")
    with pytest.raises(CaseError, match="domain.length"):
        load_case(f)
    # a --set of the length on a case that sets length_over_D: the message says which key to set instead
    f.write_text("[domain]\nlength_over_D = 10\n")
    with pytest.raises(CaseError, match=r"not both \(to change the length .* set domain\.length_over_D\)"):
        load_case(f, {"domain.length": 0.3})


def test_overrides_are_typed_from_the_table(tmp_path):
    ov = parse_overrides(["physics.mass_flow_rate=2e-3", "domain.points=128", "terms.wall_stress=false",
                          "closure.wall_stress_sign=published", "solver.name=\"euler\""])
    assert ov == {"physics.mass_flow_rate": 2e-3, "domain.points": 128, "terms.wall_stress": False,
                  "closure.wall_stress_sign": "published", "solver.name": "euler"}
    case = load_case(CASES / "default.toml", ov)
    assert case.v0 == pytest.approx(Case({}).v0 * 2e-3 / 5e-3)
    assert case.domain.points == 128
    assert "overrides applied" in case.text
    assert parse_overrides(["physics.gravity=10"])["physics.gravity"] == 10.0
    with pytest.raises(CaseError, match="physics.nothing"):
        parse_overrides(["physics.nothing=1"])
    with pytest.raises(CaseError, match="domain.points"):
        load_case(CASES / "default.toml", parse_overrides(["domain.points=abc"]))


def test_python_api_overrides():
    case = load_case(CASES / "default.toml", {"physics.mass_flow_rate": 2e-3})
    assert case.physics.mass_flow_rate == 2e-3
    with pytest.raises(CaseError, match="physics.mass_flow_rate"):
        load_case(CASES / "default.toml", {"physics.mass_flow_rate": -1.0})


def test_cases_are_immutable():
    case = Case({})
    with pytest.raises(AttributeError):
        case.physics.gravity = 3.0


@pytest.mark.parametrize("name", ["default.toml", "plug_train.toml", "table1/run04.toml"])
def test_one_permeability_for_the_drag_the_kernels_and_B1(name):
    """Case.permeability is the Carman-Kozeny K(c) = (1-c)^3 d^2/(180 c^2) that the Darcy drag uses (the same
    bits as the drag's former own copy), that the kernels' K_0 (1-c)^3/c^2 evaluates and B_1 restates."""
    import numpy as np

    from granpde import closures

    case = load_case(CASES / name)
    ph, c0 = case.physics, case.physics.compactness
    K = ph.grain_diameter**2 / 180 * ((1 - c0) / c0) ** 2 * (1 - c0)
    assert case.permeability() == pytest.approx(K, rel=1e-15)
    assert case.darcy_drag == ph.air_viscosity / (ph.grain_density * c0 * ((1.0 - c0) ** 3 * ph.grain_diameter**2 / (180.0 * c0**2)))
    c = np.array([0.3, c0, 0.62])
    prm = closures.constants(case)
    assert case.permeability(c) / ph.air_viscosity == pytest.approx(prm[closures.K_K0] * (1 - c) ** 3 / c**2, rel=1e-14)
    assert case.B1 == pytest.approx(ph.gamma * ph.p_atm * case.permeability() / ((1 - c0) * ph.air_viscosity), rel=1e-14)
