"""Every registered solver runs the same short nonlinear case and agrees with a fine reference.

(Orders of accuracy against an exact solution: tests/test_solver_family.py.)"""

import numpy as np
import pytest

from granpde import Case
from granpde.model import GranularFlowPDE
from granpde.run import simulate
from granpde.solvers import SOLVERS, SolverError, explicit_dt_limit, jacobian_sparsity

BASE = {
    "domain": {"points": 32, "length_over_D": 32.0},
    "initial": {"modes": [{"field": "v", "n": 2, "amplitude": 1e-2}, {"field": "p", "n": 1, "amplitude": 1e-4}]},
    "output": {"t_end": 2e-3, "interval": 1e-3},
    "solver": {"rtol": 1e-9, "atol": 1e-12},
}

# first-order methods at their default step are only ~1e-2 accurate on this case
TOLERANCE = {"euler": 3e-2, "pypde-euler": 3e-2, "pypde-euler-adaptive": 3e-2,
             "pypde-implicit": 3e-2, "pypde-crank-nicolson": 1e-3}
# looser settings where the strict ones only cost time (first-order adaptive
# stepping, fixed-point iterations)
SETTINGS = {"pypde-euler-adaptive": {"rtol": 1e-7}, "pypde-implicit": {"rtol": 1e-7},
            "pypde-crank-nicolson": {"rtol": 1e-7}}


def case_for(name, **solver):
    values = {k: dict(v) for k, v in BASE.items()}
    values["solver"] = {**values["solver"], "name": name, **SETTINGS.get(name, {}), **solver}
    return Case(values, name="solver-test")


@pytest.fixture(scope="module")
def reference():
    return simulate(case_for("rk4", dt=2e-7))


def rel_err(ds, ref):
    v0 = ref.attrs["v0"]
    num = np.linalg.norm(ds.v.values[-1] - ref.v.values[-1]) / v0 + np.linalg.norm(ds.p.values[-1] - ref.p.values[-1])
    den = np.linalg.norm(ref.v.values[-1] - v0) / v0 + np.linalg.norm(ref.p.values[-1])
    return num / den


#: py-pde's steppers are compiled anew for every solve (no disk cache): 8-50 s
#: of CPU each, so they run in the slow set
EXPENSIVE = {name for name in SOLVERS if name.startswith("pypde-")}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in EXPENSIVE else n for n in sorted(SOLVERS)]
)
def test_solver_agrees_with_reference(name, reference):
    ds = simulate(case_for(name))
    np.testing.assert_allclose(ds.time.values, reference.time.values, rtol=0, atol=1e-12)
    err = rel_err(ds, reference)
    assert err < TOLERANCE.get(name, 1e-4), err
    assert ds.attrs["solver_name"] == name


def test_explicit_solver_refuses_an_unstable_step():
    case = case_for("rk4")
    limit = explicit_dt_limit(GranularFlowPDE(case), SOLVERS["rk4"].stability)
    with pytest.raises(SolverError, match="exceeds the stability limit"):
        simulate(case_for("rk4", dt=1.5 * limit))


def test_stability_limit_is_sharp():
    """Just below the computed limit the run is stable, just above it blows up."""
    case = case_for("euler")
    model = GranularFlowPDE(case)
    limit = explicit_dt_limit(model, SOLVERS["euler"].stability)
    u0 = model.uniform_state() + 1e-6 * np.random.default_rng(0).standard_normal(model.uniform_state().shape)
    for factor, grows in ((0.98, False), (1.05, True)):
        u = model.kernels.advance_euler(u0.copy(), factor * limit, 4000, model.prm, model.mult, model.dz)[0]
        growth = np.abs(u - model.uniform_state()).max() / 1e-6
        assert (growth > 1e3) == grows, (factor, growth)


def test_jacobian_sparsity_covers_the_numerical_jacobian():
    case = case_for("scipy-bdf")
    model = GranularFlowPDE(case)
    u0 = model.uniform_state() + np.array([1e-3, 1e-3])[:, None] * np.random.default_rng(2).standard_normal((2, 32))
    n = u0.size
    J = np.zeros((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1e-7 * (1 if j < 32 else case.v0)
        J[:, j] = (model.rhs(u0 + e.reshape(u0.shape)) - model.rhs(u0 - e.reshape(u0.shape))).ravel() / (2 * e[j])
    pattern = jacobian_sparsity(model).toarray() != 0
    assert not np.any((np.abs(J) > 1e-6 * np.abs(J).max()) & ~pattern)
    assert pattern.sum() < 0.5 * n * n  # and it is sparse


def _poison_bdf_empty(monkeypatch):
    """scipy's bdf.py gets its ``np.empty`` float arrays filled with a signalling NaN: what a recycled heap block
    sometimes holds (the flake's condition, made certain)."""
    import types

    import scipy.integrate._ivp.bdf as bdf

    real = bdf.np
    snan = np.uint64(0x7FF0000000000001)  # exponent all ones, quiet bit clear

    class Poisoned(types.ModuleType):
        def __getattr__(self, name):
            return getattr(real, name)

        @staticmethod
        def empty(shape, dtype=float, **kw):
            if np.dtype(dtype) != np.float64:
                return real.empty(shape, dtype, **kw)
            return np.full(shape, snan, dtype=np.uint64).view(np.float64)

    monkeypatch.setattr(bdf, "np", Poisoned("numpy"))


def test_scipy_bdf_reads_no_uninitialised_memory(monkeypatch):
    """scipy's BDF computes D[3] = d - D[2] on its first step from the row np.empty left unwritten: with a
    signalling NaN there numpy warns "invalid value encountered in subtract" (bdf.py:416 in scipy 1.17.1), the
    RuntimeWarning the slow Table 1 runs emitted now and then.  The registry's ``scipy-bdf`` (ZeroStartBDF) zeroes
    the row: no warning, and the same steps and solution to the bit (the row is inert)."""
    import warnings

    from scipy.integrate import solve_ivp

    from granpde.solvers.scipy_bdf import ZeroStartBDF

    y0 = np.array([1.0, 0.0, 2.0])

    def f(t, y):
        return np.array([-y[0], -1e3 * (y[1] - np.cos(t)), -0.5 * y[2] * y[0]])

    def solve(method):
        return solve_ivp(f, (0.0, 2.0), y0, method=method, rtol=1e-6, atol=1e-9)

    with np.errstate(invalid="ignore"):  # scipy's BDF on whatever np.empty returns: the flake itself, now and then
        clean = solve("BDF")
    _poison_bdf_empty(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ours = solve(ZeroStartBDF)
        ds = simulate(case_for("scipy-bdf"))  # the registry's entry, under the same poisoned memory
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plain = solve("BDF")
    assert np.array_equal(ours.y, clean.y) and np.array_equal(ours.t, clean.t) and ours.nfev == clean.nfev
    assert np.array_equal(plain.y, clean.y)  # the garbage never reaches the solution
    assert ds.attrs["status"] == "complete"
    # last, the check that the poisoning reproduces the flake, i.e. that the lines above tested something: on a
    # scipy whose BDF no longer reads the row it leaves unwritten they test nothing, and ZeroStartBDF can go.
    # A skip, not a failure: a scipy release that fixes its own bug must not fail the suite (ZeroStartBDF is
    # then a no-op), but the skip's reason says what to do
    import scipy

    if not any(issubclass(w.category, RuntimeWarning) and "invalid value encountered in subtract" in str(w.message)
               for w in caught):
        pytest.skip(
            f"scipy {scipy.__version__}'s own BDF no longer warns on a signalling NaN in np.empty (bdf.py's first step "
            "read its unwritten difference row D[2] in scipy 1.17.1): the read is gone or bdf.py changed; check that "
            "granpde/solvers/scipy_bdf.py is still needed (if not, register plain \"BDF\" again and drop this test)")


def test_zero_start_bdf_zeroes_only_scipys_layout():
    """ZeroStartBDF reaches into scipy's private ``D``: it zeroes rows 2 and above only of an array laid out as
    scipy 1.17.1 lays it, (MAX_ORDER + 3, n) with the initial state in row 0; a transposed or otherwise
    changed array (a future scipy) is left alone rather than have part of the state zeroed."""
    from scipy.integrate._ivp.bdf import MAX_ORDER

    from granpde.solvers.scipy_bdf import zero_unwritten_rows

    y = np.array([1.0, 2.0, 3.0])
    D = np.full((MAX_ORDER + 3, y.size), np.nan)
    D[0], D[1] = y, -y
    assert zero_unwritten_rows(D, y) and np.array_equal(D[:2], [y, -y]) and not D[2:].any()
    # transposed; the right shape without the initial state in row 0; no array at all
    for other in (np.full((y.size, MAX_ORDER + 3), 7.0), np.full((MAX_ORDER + 3, y.size), 7.0), None):
        before = None if other is None else other.copy()
        assert not zero_unwritten_rows(other, y)
        assert other is None or np.array_equal(other, before)


@pytest.mark.slow  # a kernel variant of its own
def test_euler_is_refused_when_no_step_is_stable():
    """Centred differences without diffusion: eigenvalues on the imaginary axis, forward Euler never stable."""
    case = case_for("euler").with_overrides({"terms.pressure_diffusion": False, "numerics.scheme": "centred",
                                             "terms.wall_stress": False, "terms.grain_stress": False})
    with pytest.raises(SolverError, match=r"no stable step.*choose rk4, etdrk4 or an implicit solver"):
        simulate(case)
    # RK4's stability region contains part of the imaginary axis: it runs
    simulate(case.with_overrides({"solver.name": "rk4"}))


def test_explicit_limit_accounts_for_a_far_from_uniform_initial_state():
    """A compactness wave of 8 %: its loose regions diffuse air faster, so the step limit is lower there."""
    from pathlib import Path

    from granpde import load_case
    from granpde.solvers import make_solver

    cases = Path(__file__).resolve().parents[1] / "cases"
    case = load_case(cases / "plug_train.toml", {"domain.points": 64, "solver.name": "rk4", "initial.noise_amplitude": 0.0,
                                                 "initial.modes": [{"field": "c", "n": 2, "amplitude": 0.08}]})
    model = GranularFlowPDE(case)
    rk4 = SOLVERS["rk4"].stability
    u = model.initial_data()
    basic, at_state = explicit_dt_limit(model, rk4), explicit_dt_limit(model, rk4, u)
    assert at_state < 0.97 * basic
    # close to uniform: the basic state's limit, without computing eigenvalues at the state
    small = model.uniform_state() + 0.01 * (u - model.uniform_state())
    assert explicit_dt_limit(model, rk4, small) == basic
    dt = 0.5 * (basic + at_state)
    make_solver(model, case.with_overrides({"solver.dt": dt}))  # accepted without the state
    with pytest.raises(SolverError, match="stability limit"):
        make_solver(model, case.with_overrides({"solver.dt": dt}), u)
    # and the default step is set by the state
    assert make_solver(model, case, u)[1] <= case.solver.dt_safety * at_state


def test_the_refusal_without_a_stable_step_does_not_suggest_the_solver_refused():
    """'choose rk4, ...' was printed when rk4 itself had no stable step."""
    from granpde.solvers.limits import _others

    assert _others("rk4").startswith("etdrk4 or an implicit solver") and "rk4," not in _others("rk4")
    assert _others("euler").startswith("rk4, etdrk4 or an implicit solver")
