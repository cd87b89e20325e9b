"""granpde verify: growth rates measured from small-amplitude nonlinear runs.

The small versions run the shipped growth-check cases on a coarse grid
(70 points, dz = 4 D) for 0.05 s; the semi-discrete theory is that of the
same grid, so the agreement they check is the same as on the full case.
"""

import json
import math

import numpy as np
import pytest

from granpde import load_case
from granpde.analysis.verify import (
    JSON_MODE_KEYS,
    fit_exponential,
    matrix_pencil,
    measure,
    report_dataset,
    time_discretisation_error,
    triad_free_groups,
)
from granpde.cli import main
from granpde.solvers import SOLVERS

from .conftest import CASES

SMALL = {"domain.points": 70, "output.t_end": 0.05}
MODES = [1, 2, 3, 8]  # kD = 0.022, 0.045, 0.067 (growing), 0.180 (decaying); two triad-free runs


@pytest.fixture(scope="module")
def growth_case():
    return load_case(CASES / "growth_check.toml", SMALL)


@pytest.fixture(scope="module")
def stable_case():
    return load_case(CASES / "growth_check_stable.toml", SMALL)


@pytest.fixture(scope="module")
def growth(growth_case):
    return measure(growth_case, modes=MODES, amplitude=1e-6)


# ----------------------------------------------------------------- fitting
def test_fit_exponential_exact_and_flags_mixtures():
    t = np.linspace(0.0, 0.05, 101)
    w = 140.0 + 21.3j
    om, err = fit_exponential(t, (0.3 - 0.2j) * np.exp(-1j * w * t))
    assert abs(om - w) < 1e-9 * abs(w)
    assert abs(err) < 1e-9 * abs(w)
    # 1 % of another branch makes the signal beat: the error estimate must see it
    mixed = np.exp(-1j * w * t) + 0.01 * np.exp(-1j * (-130.0 + 19.0j) * t)
    om2, err2 = fit_exponential(t, mixed)
    assert abs(om2.imag - w.imag) <= 3 * err2.imag
    assert err2.imag > 1e-3


def test_matrix_pencil_separates_two_branches():
    t = np.linspace(0.0, 0.05, 101)
    w = np.array([140.0 + 21.3j, -130.0 + 19.0j])
    y = np.array([[1.0, 0.4 - 0.1j], [0.2j, 1.5]]) @ np.exp(-1j * w[:, None] * t[None, :])
    got = matrix_pencil(t, y, 2)
    assert np.allclose(got, w[np.argsort(-w.imag)], rtol=1e-9)


def test_triad_free_groups():
    groups = triad_free_groups(range(1, 12))
    assert sorted(n for g in groups for n in g) == list(range(1, 12))
    assert groups[0] == [1, 3, 5, 7, 9, 11]
    for g in groups:
        s = set(g)
        assert not s & ({a + b for a in g for b in g} | {abs(a - b) for a in g for b in g})


# ------------------------------------------------------------- measurement
def test_growing_scene_matches_semidiscrete(growth):
    assert len(growth.modes) == 2 * len(MODES)
    assert growth.runs == 2
    grow = [m for m in growth.modes if m.omega_semidiscrete.imag > 0]
    decay = [m for m in growth.modes if m.omega_semidiscrete.imag < 0]
    assert len(grow) == 6 and len(decay) == 2  # the scene has both signs
    assert growth.max_rel_error_semidiscrete < 1e-3
    for m in growth.modes:
        assert m.points >= 40
        assert np.sign(m.omega.imag) == np.sign(m.omega_semidiscrete.imag)
        # the fixed-step RK4 map's own eigenvalue: the measurement error itself
        assert abs(m.omega - m.omega_fully_discrete) < 1e-6 * abs(m.omega_semidiscrete.imag)
        assert abs(m.omega.real - m.omega_semidiscrete.real) < 1e-3 * abs(m.omega_semidiscrete.real)
        assert m.error.imag < 1e-5 * abs(m.omega.imag)


def test_amplitude_independence(growth_case, growth):
    other = measure(growth_case, modes=MODES, amplitude=1e-5)
    for a, b in zip(growth.modes, other.modes):
        assert (a.n, a.branch) == (b.n, b.branch)
        assert abs(a.omega - b.omega) < 1e-6 * abs(a.omega.imag)


def test_decaying_scene(stable_case):
    meas = measure(stable_case, modes=[1, 3, 8], amplitude=1e-6)
    assert all(m.omega.imag < 0 and m.omega_semidiscrete.imag < 0 for m in meas.modes)
    assert meas.max_rel_error_semidiscrete < 1e-3
    for m in meas.modes:
        assert abs(m.omega - m.omega_fully_discrete) < 1e-6 * abs(m.omega.imag)


@pytest.mark.slow  # a kernel variant of its own
def test_spectral_scheme_matches_continuous(growth_case):
    case = growth_case.with_overrides({"numerics.scheme": "spectral", "output.t_end": 0.02})
    meas = measure(case, modes=[1, 3], amplitude=1e-6)
    assert meas.max_rel_error_semidiscrete < 1e-3
    assert meas.max_rel_error_continuous < 1e-3


def test_report_dataset(growth):
    ds = report_dataset(growth)
    assert ds.sizes["mode"] == len(growth.modes)
    assert np.allclose(ds["omega_i_measured"], [m.omega.imag for m in growth.modes])
    assert ds["kD"].attrs["units"] == "1" and ds["omega_i_measured"].attrs["units"] == "rad s-1"
    assert ds["curve_omega_i_continuous"].dims == ("branch_curve", "k_curve")


# -------------------------------------------------------------------- CLI
def test_cli_json_and_exit_status(tmp_path, capsys):
    args = ["verify", str(CASES / "growth_check.toml"), "--modes", "1,3"] + [f"--set={k}={v}" for k, v in SMALL.items()]
    out = tmp_path / "report.nc"
    assert main(args + ["--json", "-o", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"modes", "max_rel_error_semidiscrete", "max_rel_error_continuous"}
    assert len(data["modes"]) == 4
    for mode in data["modes"]:
        assert tuple(mode) == JSON_MODE_KEYS
    assert data["max_rel_error_semidiscrete"] == max(m["rel_error_semidiscrete"] for m in data["modes"])
    assert out.exists()
    # an impossible tolerance must fail the command
    assert main(args + ["--tol", "1e-15"]) == 1
    assert "differ from the semi-discrete growth rate" in capsys.readouterr().err


def test_cli_rejects_unresolved_sampling(capsys):
    code = main(["verify", str(CASES / "growth_check.toml"), "--set", "output.interval=0.01", "--modes", "8"])
    assert code == 2
    assert "output.interval" in capsys.readouterr().err


# ----------------------------------------------------------------- solvers
#: py-pde builds and numba-compiles a new stepper per run (tens of seconds for
#: two runs, docs/verification.md), etdrk4 compiles its stepper for this
#: scene alone (~13 s of CPU on a cold cache), and so do rodas4/rodas5p their
#: compiled loop (the growth scene's kernels with the paper family's
#: rhs_split_jacobian: 25-50 s on a cold cache, by load; the default set runs
#: them on the default scene and the plug train): these run in the slow set
EXPENSIVE = {name for name in SOLVERS if name.startswith("pypde-")} | {"etdrk4", "rodas4", "rodas5p"}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in EXPENSIVE else n for n in sorted(SOLVERS)]
)
def test_every_solver(name, growth_case):
    spec = SOLVERS[name]
    over = {"solver.name": name, "output.t_end": 0.03}
    if not spec.fixed_step:
        # adaptive solvers control the error of the full state, of which the
        # perturbation is 1e-6: their tolerances must be far below it
        over.update({"solver.rtol": 1e-11, "solver.atol": 1e-15})
    meas = measure(growth_case.with_overrides(over), modes=[1, 8], amplitude=1e-6)
    assert meas.status == "complete"
    assert all(math.isfinite(m.omega.imag) for m in meas.modes)
    if spec.fixed_step and spec.stability is not None:
        # the measurement reproduces the stepper's own map ln R(h lambda)/h ...
        for m in meas.modes:
            assert abs(m.omega - m.omega_fully_discrete) < 1e-6 * abs(m.omega_semidiscrete.imag)
        # ... which is within the tolerance of the theory only for an accurate enough step
        if time_discretisation_error(meas) > 1e-4:
            return
    if spec.order == 1 and (spec.stability is None or not spec.fixed_step):
        # py-pde's backward Euler (fixed-point iterations, no closed-form map) and its
        # adaptive Euler: first-order errors of 8.8e-2 (docs/verification.md) and 0.128
        assert meas.max_rel_error_semidiscrete < 0.2
        return
    assert meas.max_rel_error_semidiscrete < 1e-3
