"""The Rosenbrock solver: its Jacobian, its order, its step control, its stops."""

import os
from pathlib import Path

import numpy as np
import pde
import pytest
import scipy.sparse as sp

from granpde import Case, load_case
from granpde.model import GranularFlowPDE
from granpde.run import simulate
from granpde.solvers.rodas4 import RODAS4, RODAS5P, TABLEAUS, RosenbrockSolver, StepController
from granpde.solvers.sparsity import SparseJacobian, colour_columns

from .conftest import slow_except

CASES = Path(__file__).resolve().parents[1] / "cases"


def plug_case(points=32, **over):
    base = {"domain.points": points, "output.t_end": 0.02, "output.interval": 0.02, "initial.noise_amplitude": 0.0,
            "initial.modes": [{"field": "c", "n": 3, "amplitude": 1e-2}, {"field": "v", "n": 2, "amplitude": 5e-2}]}
    return load_case(CASES / "plug_train.toml", {**base, **over})


def paper_case(forcing="flow_rate"):
    return Case({
        "domain": {"points": 24, "length_over_D": 24.0},
        "forcing": {"mode": forcing},
        "initial": {"modes": [{"field": "v", "n": 2, "amplitude": 0.1}, {"field": "p", "n": 1, "amplitude": 1e-3}]},
    }, name="jacobian-test")


def numerical_jacobian(model, u):
    x = u.ravel()
    typical = np.repeat(np.abs(model.basic_state_scale()), u.shape[1])
    J = np.empty((x.size, x.size))
    for j in range(x.size):
        h = 1e-6 * max(abs(x[j]), typical[j])
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        J[:, j] = (model.rhs(xp.reshape(u.shape)) - model.rhs(xm.reshape(u.shape))).ravel() / (2 * h)
    return J


def test_colouring_separates_columns_sharing_a_row():
    rng = np.random.default_rng(3)
    pattern = sp.random(60, 60, density=0.08, random_state=rng, format="csc") + sp.identity(60)
    colour = colour_columns(pattern)
    dense = pattern.toarray() != 0
    for c in np.unique(colour):
        cols = dense[:, colour == c]
        assert np.all(cols.sum(axis=1) <= 1), c
    # a periodic band of half-width 2 in three coupled fields needs few colours, whatever N
    band = sp.diags([1.0] * 5, [-2, -1, 0, 1, 2], shape=(90, 90)).tolil()
    assert colour_columns(sp.kron(np.ones((3, 3)), band)).max() + 1 <= 15


@pytest.mark.parametrize("which", slow_except(["paper-flow_rate", "paper-balanced", "plug_train-flow_rate", "plug_train-gravity"],
                                            {"paper-flow_rate", "paper-balanced", "plug_train-flow_rate"}))
def test_jacobian_matches_the_numerical_jacobian(which):
    """Coloured differences of rhs_local plus the forcing's rank one equal the full Jacobian."""
    family, forcing = which.split("-")
    case = paper_case(forcing) if family == "paper" else plug_case(points=24, **{"forcing.mode": forcing})
    model = GranularFlowPDE(case)
    u = model.initial_data()
    got = SparseJacobian(model).dense(u)
    want = numerical_jacobian(model, u)
    miss = np.abs(got - want).max()
    assert miss < 1e-6 * np.abs(want).max()
    # forward differences (the solver's default): half the cost, ~sqrt(eps) accurate
    forward = SparseJacobian(model, central=False).dense(u)
    assert np.abs(forward - want).max() < 1e-5 * np.abs(want).max()
    if forcing == "flow_rate":
        # the held flow rate couples the domain: the local part alone is not the Jacobian
        local = SparseJacobian(model).local(u).toarray()
        assert np.abs(local - want).max() > 1e3 * miss
    # the analytic Jacobian (the kernels' symbolic derivatives through the stencils)
    analytic = SparseJacobian(model, method="analytic")
    assert np.abs(analytic.dense(u) - want).max() < 1e-6 * np.abs(want).max()
    assert analytic.outside == 0.0


def analytic_against_central(model, u):
    """max |J_analytic - J_central| / max |J| of J_loc, and what fell outside the pattern."""
    analytic = SparseJacobian(model, method="analytic")
    got = analytic.local(u).toarray()
    want = SparseJacobian(model, method="central").local(u).toarray()
    return np.abs(got - want).max() / np.abs(want).max(), analytic.outside


@pytest.mark.parametrize("which", ["paper", "plug_train"])
def test_analytic_jacobian_is_the_differences_limit(which):
    """Analytic J_loc against central differences of rhs_local at a generic state (error ~h^2 ~ 1e-10)."""
    case = paper_case() if which == "paper" else plug_case(points=24)
    model = GranularFlowPDE(case)
    u = model.initial_data()
    rng = np.random.default_rng(7)
    u = u * (1.0 + 1e-3 * rng.standard_normal(u.shape)) + 1e-4 * rng.standard_normal(u.shape) * model.basic_state_scale()[:, None]
    miss, outside = analytic_against_central(model, u)
    assert miss < 1e-8
    assert outside == 0.0
    # forward differences, the former default, are ~sqrt(eps) off: the comparison can tell
    forward = SparseJacobian(model, method="forward").local(u).toarray()
    exact = SparseJacobian(model, method="analytic").local(u).toarray()
    assert np.abs(forward - exact).max() / np.abs(exact).max() > 10 * miss


def test_analytic_jacobian_reports_what_falls_outside_the_pattern():
    """An entry taken out of the pattern comes back as the magnitude outside it (granpde.jacobian.reachable keeps it)."""
    from granpde.jacobian import reachable

    model = GranularFlowPDE(plug_case(points=24))
    u = model.initial_data()
    jac = SparseJacobian(model, method="analytic")
    jac.evaluate(u)
    p = int(np.argmax(np.abs(jac.data)))
    assert jac.rest.size == 0  # the pattern covers every slot a term can write
    rest = reachable(np.sort(np.r_[jac.rest, jac.src[p]]).astype(np.int64), jac.module, jac.shape)
    assert rest.tolist() == [jac.src[p]]
    keep = np.flatnonzero(np.arange(jac.src.size) != p)
    data = np.zeros(keep.size)
    got = jac.module.jacobian_local(u, model.prm, model.mult, model.dz, jac.src[keep], rest, jac.block, data)
    assert got == abs(jac.data[p]) > 0
    assert np.array_equal(data, jac.data[keep])


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["upwind1", "centred"])
@pytest.mark.parametrize("which", ["paper", "plug_train"])
def test_analytic_jacobian_other_schemes_and_reversed_flow(which, scheme):
    """Every non-spectral scheme, at a state where the grains rise in part of the tube (both upwind branches)."""
    case = paper_case() if which == "paper" else plug_case(points=24)
    model = GranularFlowPDE(case.with_overrides({"numerics.scheme": scheme}))
    u = model.initial_data()
    u[1] = model.case.v0 * (0.3 + np.cos(2 * np.pi * np.arange(u.shape[1]) / u.shape[1] + 0.1))
    assert (u[1] < 0).any() and (u[1] > 0).any()
    miss, outside = analytic_against_central(model, u)
    assert miss < 1e-8
    assert outside == 0.0


def test_auto_jacobian_falls_back_where_there_is_no_analytic_one():
    """auto: analytic on a periodic finite-difference scene, forward differences on the spectral scheme; analytic refuses."""
    from granpde.jacobian import supported

    model = GranularFlowPDE(paper_case())
    assert supported(model.family, "spectral") is not None
    assert supported(model.family, model.scheme) is None
    with pytest.raises(ValueError, match="analytic"):
        from granpde.jacobian import compile_jacobian_kernels

        compile_jacobian_kernels(model.family, "spectral")


def run_fixed(case, dt, model=None, method="rodas4"):
    model = model or GranularFlowPDE(case)
    solver = RosenbrockSolver(model, adaptive=False, method=method)
    out = pde.Controller(solver, t_range=(0.0, case.output.t_end), tracker=None).run(model.initial_state(), dt=dt)
    return np.array(out.data), solver.info


def rel(u, ref, model):
    w = (u - ref) / model.basic_state_scale()[:, None]
    w0 = (ref - model.uniform_state()) / model.basic_state_scale()[:, None]
    return np.linalg.norm(w) / np.linalg.norm(w0)


def test_order_four_with_fixed_steps():
    """RODAS4 at fixed steps: errors against a 1/16-step run fall by ~2^4 per halving."""
    case = plug_case()
    model = GranularFlowPDE(case)
    ref, _ = run_fixed(case, 0.02 / 256, model)
    errs = [rel(run_fixed(case, 0.02 / n, model)[0], ref, model) for n in (8, 16, 32)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] > 1e-13, errs
    assert np.all(orders > 3.5) and np.all(orders < 5.5), (errs, orders)


def test_rodas5p_order_five_with_fixed_steps():
    """Rodas5P at fixed steps on the same scene: errors fall by ~2^5 per halving."""
    case = plug_case()
    model = GranularFlowPDE(case)
    ref, _ = run_fixed(case, 0.02 / 256, model, "rodas5p")
    errs = [rel(run_fixed(case, 0.02 / n, model, "rodas5p")[0], ref, model) for n in (4, 8, 16)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert errs[-1] > 1e-13, errs
    assert np.all(orders > 4.5) and np.all(orders < 6.5), (errs, orders)


def test_agrees_with_rk4_on_the_stiff_white_noise_onset():
    """From white noise (the scene where ETDRK4 drops to first order) the error follows rtol."""
    case = load_case(CASES / "plug_train.toml", {"domain.points": 64, "output.t_end": 0.02, "output.interval": 0.02})
    # RK4 itself needs 1/8 of its stable step here: at 1/4 it is off by 1e-7
    ref = simulate(case.with_overrides({"solver.name": "rk4", "solver.dt_safety": 0.125}))
    model = GranularFlowPDE(case)
    errs = []
    for rtol in (1e-5, 1e-7, 1e-9):
        ds = simulate(case.with_overrides({"solver.name": "rodas4", "solver.rtol": rtol, "solver.atol": rtol * 1e-3}))
        u = np.array([ds[f].values[-1] for f in model.fields])
        r = np.array([ref[f].values[-1] for f in model.fields])
        errs.append(rel(u, r, model))
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[2] < 5e-8, errs


@pytest.mark.parametrize("method", ["rodas4", "rodas5p"])
def test_held_grain_flux_and_grain_mass(method):
    """<c v> stays at c_0 v_0 and the grain mass is conserved, both to round-off (the step is moved back onto
    the held flux: a Rosenbrock step keeps the linear invariant <c> but not the quadratic <c v>)."""
    case = plug_case(points=64, **{"solver.name": method, "solver.rtol": 1e-5, "solver.atol": 1e-8,
                                   "output.t_end": 0.2, "output.interval": 0.1})
    ds = simulate(case)
    c, v = ds.c.values, ds.v.values
    flux = (c * v).mean(axis=1)
    assert np.abs(flux / flux[0] - 1).max() < 1e-13
    assert np.abs(c.mean(axis=1) / c[0].mean() - 1).max() < 1e-13


def test_without_the_hold_the_flux_drifts():
    """The same steps without :meth:`SparseJacobian.hold`: <c v> drifts by the local errors (so the hold does work)."""
    case = plug_case(points=64, **{"output.t_end": 0.2, "output.interval": 0.2})
    model = GranularFlowPDE(case)
    # the Python loop, whose hold is SparseJacobian.hold (the compiled loop's is checked by the test above)
    solver = RosenbrockSolver(model, rtol=1e-5, atol=1e-8, compiled_loop=False)
    state = model.initial_state()
    flux0 = np.mean(state.data[2] * state.data[1])
    stepper = solver.make_stepper(state)
    import granpde.solvers.sparsity as sparsity

    hold = sparsity.SparseJacobian.hold
    try:
        sparsity.SparseJacobian.hold = lambda self, u, u_new: u_new
        stepper(state, 0.0, 0.2)
    finally:
        sparsity.SparseJacobian.hold = hold
    assert abs(np.mean(state.data[2] * state.data[1]) / flux0 - 1) > 1e-11


def test_perturbation_norm():
    """The perturbation norm: S_f (atol + rtol A) with A the rms of the scaled deviations from the field means."""
    S = np.array([1.0, 0.5, 0.6])
    rng = np.random.default_rng(1)
    u = (np.array([0.0, 0.5, 0.6])[:, None] + 1e-3 * S[:, None] * rng.standard_normal((3, 16))).ravel()
    err = 1e-9 * rng.standard_normal(u.size)
    ctl = StepController(1e-6, 1e-12, 4, norm="perturbation", shape=(3, 16), field_scale=S)
    w = (u.reshape(3, 16) - u.reshape(3, 16).mean(axis=1, keepdims=True)) / S[:, None]
    amp = np.sqrt(np.mean(w**2))
    abs_f, rel_ = ctl.tolerances(u)
    np.testing.assert_allclose(abs_f, S * (1e-12 + 1e-6 * amp), rtol=1e-14)
    assert rel_ == 0.0
    want = np.sqrt(np.mean((err.reshape(3, 16) / (S * (1e-12 + 1e-6 * amp))[:, None]) ** 2))
    assert ctl.error_norm(u, u, err) == pytest.approx(want, rel=1e-13)
    # a perturbation of 1e-3 of the state: the state norm is ~1e3 times looser on v and c
    err[:16] = 0.0
    state = StepController(1e-6, 1e-12, 4, shape=(3, 16))
    assert state.error_norm(u, u, err) < 1e-2 * ctl.error_norm(u, u, err)
    with pytest.raises(ValueError, match="shape"):
        StepController(1e-6, 1e-12, 4, norm="perturbation")


@pytest.mark.parametrize("method", ["rodas4", "rodas5p"])
def test_perturbation_norm_follows_rtol_from_white_noise(method):
    """From white noise of 1e-3 of the state the error relative to the perturbation follows rtol."""
    case = load_case(CASES / "plug_train.toml", {"domain.points": 64, "output.t_end": 0.02, "output.interval": 0.02})
    ref = simulate(case.with_overrides({"solver.name": "rk4", "solver.dt_safety": 0.125}))
    model = GranularFlowPDE(case)
    r = np.array([ref[f].values[-1] for f in model.fields])
    errs = []
    for rtol in (1e-4, 1e-6):
        ds = simulate(case.with_overrides({"solver.name": method, "solver.rtol": rtol, "solver.atol": rtol * 1e-3,
                                           "solver.error_norm": "perturbation"}))
        errs.append(rel(np.array([ds[f].values[-1] for f in model.fields]), r, model))
    assert errs[1] < 0.1 * errs[0], errs
    assert errs[1] < 3e-6, errs


def test_agrees_with_rodas4_at_tight_tolerance():
    """Rodas5P and RODAS4 converge to the same solution (rtol 1e-10) on a plug-train scene."""
    case = plug_case(points=48, **{"output.t_end": 0.05, "output.interval": 0.05})
    model = GranularFlowPDE(case)
    got = {}
    for method in ("rodas4", "rodas5p"):
        ds = simulate(case.with_overrides({"solver.name": method, "solver.rtol": 1e-10, "solver.atol": 1e-13}))
        got[method] = np.array([ds[f].values[-1] for f in model.fields])
        assert ds.attrs["solver_name"] == method
    assert rel(got["rodas5p"], got["rodas4"], model) < 1e-8
    assert not np.array_equal(got["rodas5p"], got["rodas4"])  # two methods ran, not one twice


def test_step_control_rejects_and_counts():
    case = plug_case(**{"output.t_end": 0.05})
    model = GranularFlowPDE(case)
    solver = RosenbrockSolver(model, rtol=1e-8, atol=1e-11)
    pde.Controller(solver, t_range=(0.0, 0.05), tracker=None).run(model.initial_state(), dt=1.0)
    info = solver.info
    # a first step of 1 s is far too long: it is rejected and cut until the error is met
    assert info["rejected"] >= 1 and info["steps"] >= 2
    assert info["factorisations"] == info["steps"] + info["rejected"]
    assert info["jacobians"] == info["steps"]


def test_tableau_is_stiffly_accurate():
    """The last stage is the solution (its A row is M without the last weight), error = K_6."""
    np.testing.assert_array_equal(RODAS4["A"][5, :5], RODAS4["M"][:5])
    np.testing.assert_array_equal(RODAS4["A"][4, :4], RODAS4["M"][:4])
    assert RODAS4["E"].tolist() == [0, 0, 0, 0, 0, 1]
    np.testing.assert_array_equal(RODAS5P["A"][7, :7], RODAS5P["M"][:7])
    np.testing.assert_array_equal(RODAS5P["A"][6, :6], RODAS5P["M"][:6])
    assert RODAS5P["E"].tolist() == [0] * 7 + [1]


def stability_function(z, tab=RODAS4):
    """R(z) of the tableau from the stage equations for y' = lambda y (h = 1, z = lambda)."""
    A, C, M, gam = tab["A"], tab["C"], tab["M"], tab["gamma"]
    K = np.zeros(len(M), dtype=complex)
    for i in range(len(M)):
        K[i] = (z * (1.0 + A[i, :i] @ K[:i]) + C[i, :i] @ K[:i]) / (1.0 / gam - z)
    return 1.0 + M @ K


def test_tableau_is_fourth_order_and_L_stable():
    """R(z) - e^z = O(z^5) (the order conditions of the linear problem) and R(-inf) = 0."""
    d = [abs(stability_function(z) - np.exp(z)) for z in (-0.02, -0.01)]
    assert 28 < d[0] / d[1] < 36, d  # 2^5 = 32
    assert abs(stability_function(-1e8)) < 1e-6
    assert abs(stability_function(40j)) < 1  # A-stable on the imaginary axis


def test_rodas5p_tableau_is_fifth_order_and_L_stable():
    """Rodas5P: R(z) - e^z = O(z^6) at least (it is ~z^7: ratio ~100 per halving here), R(-inf) = 0; and the
    order conditions of a nonlinear ODE (a pendulum, dense Jacobian): errors of 2^-k steps fall by ~2^5."""
    d = [abs(stability_function(z, RODAS5P) - np.exp(z)) for z in (-0.2, -0.1)]
    assert 56 < d[0] / d[1] < 140, d  # 2^6 = 64, 2^7 = 128
    assert abs(stability_function(-1e8, RODAS5P)) < 1e-6
    assert abs(stability_function(40j, RODAS5P)) < 1
    from granpde.solvers.rodas4 import rodas4_step

    def f(y):
        return np.array([y[1], -np.sin(y[0]) + 0.1 * y[0] * y[1]])

    def jac(y):
        return np.array([[0.0, 1.0], [-np.cos(y[0]) + 0.1 * y[1], 0.1 * y[0]]])

    finals = {}
    for name, tab in TABLEAUS.items():
        finals[name] = []
        for n in (10, 20, 40, 80):
            h, y = 2.0 / n, np.array([1.0, 0.0])
            for _ in range(n):
                inv = np.linalg.inv(np.eye(2) / (h * tab["gamma"]) - jac(y))
                y, _, _ = rodas4_step(f, lambda r, inv=inv: inv @ r, y, f(y), h, tab, np.empty((len(tab["M"]), 2)),
                                      lambda x: False)
            finals[name].append(y)
        d = [np.linalg.norm(finals[name][i] - finals[name][i + 1]) for i in range(3)]
        order = np.log2(d[1] / d[2])
        assert abs(order - tab["order"]) < 0.4, (name, d)
    assert np.linalg.norm(finals["rodas5p"][-1] - finals["rodas4"][-1]) < 1e-8


def test_linear_problem_step_is_the_stability_function():
    """Every nonlinear term off: one step of 10 ms (60 times the explicit limit) is R(h J) w."""
    terms = {"pressure_advection": False, "compression": False, "nonlinear_diffusion": False,
             "grain_advection": False, "grain_stress": False, "wall_stress": False}
    case = Case({"domain": {"points": 32, "length_over_D": 32.0}, "terms": terms,
                 "initial": {"modes": [{"field": "v", "n": 1, "amplitude": 0.3}, {"field": "p", "n": 2, "amplitude": 1e-3}]}},
                name="linear")
    model = GranularFlowPDE(case)
    u_init = model.initial_data()
    w = (u_init - model.uniform_state()).ravel()
    h = 1e-2
    # R(Z) w for Z = h J by the stage recursion on dense matrices (J is
    # defective here, so no eigendecomposition): the solver's sparse LU, its
    # cell-major ordering and its step loop against plain dense algebra
    Z = h * SparseJacobian(model).dense(u_init)
    A, C, M, gam = RODAS4["A"], RODAS4["C"], RODAS4["M"], RODAS4["gamma"]
    G = np.eye(w.size) / gam - Z
    K = np.zeros((len(M), w.size))
    for i in range(len(M)):
        K[i] = np.linalg.solve(G, Z @ (w + A[i, :i] @ K[:i]) + C[i, :i] @ K[:i])
    expected = w + M @ K
    state = model.state_from_data(u_init)
    RosenbrockSolver(model, adaptive=False).make_stepper(state, h)(state, 0.0, h)
    got = (state.data - model.uniform_state()).ravel()
    scale = np.abs(expected).max()
    assert np.abs(got - expected).max() < 1e-9 * scale
    assert np.abs(expected - w).max() > 1e-2 * scale  # the step really evolved the state


@pytest.mark.parametrize("which", ["plug_train", "plug_train-rodas5p-perturbation",
                                   pytest.param("paper-balanced", marks=pytest.mark.slow)])
def test_compiled_step_is_the_python_step(which):
    """The compiled try (banded LU, stages, error norm in one call) gives the Python reference's steps to round-off."""
    method, norm = ("rodas5p", "perturbation") if which.endswith("perturbation") else ("rodas4", "state")
    if which.startswith("plug_train"):
        case = plug_case(points=48, **{"output.t_end": 0.05, "output.interval": 0.05})
    else:
        case = paper_case("balanced").with_overrides({"output.t_end": 0.05, "output.interval": 0.05})
    model = GranularFlowPDE(case)
    out = {}
    for compiled in (True, False):
        solver = RosenbrockSolver(model, rtol=1e-7, atol=1e-10, compiled=compiled, method=method, error_norm=norm)
        res = pde.Controller(solver, t_range=(0.0, case.output.t_end), tracker=None).run(model.initial_state(), dt=1.0)
        out[compiled] = (np.array(res.data), dict(solver.info))
    (u1, i1), (u0, i0) = out[True], out[False]
    assert i1["compiled_step"] and not i0["compiled_step"]
    assert (i1["steps"], i1["rejected"]) == (i0["steps"], i0["rejected"]) and i1["rejected"] >= 1
    assert np.abs(u1 - u0).max() <= 1e-12 * np.abs(u0).max()


def test_compiled_step_with_a_tableau_that_is_not_stiffly_accurate_is_the_python_step():
    """The compiled try's shortcut u_new = Y + K[s-1], err = K[s-1] holds only for a stiffly accurate tableau
    (M = A[s-1] + e_{s-1}, E = e_{s-1}: RODAS4, Rodas5P); other weights take the general sums, as the Python
    step (fixed steps of a RODAS4 with changed weights M and error weights E)."""
    case = plug_case(points=48, **{"output.t_end": 0.01, "output.interval": 0.01})
    model = GranularFlowPDE(case)
    other_m = {**RODAS4, "M": RODAS4["M"] * (1.0 + 1e-2 * np.arange(6))}
    other_e = {**RODAS4, "E": np.array([0.0, 0.0, 0.0, 0.0, 0.1, 1.0])}  # M as RODAS4's: only E is not e_{s-1}
    # each of the shortcut's conditions alone (review s7): an inner weight, the last weight, the last error weight
    inner_m = {**RODAS4, "M": np.array(RODAS4["M"], dtype=float)}
    inner_m["M"][2] *= 1.01
    last_m = {**RODAS4, "M": np.r_[np.array(RODAS4["M"], dtype=float)[:-1], 0.5]}
    half_e = {**RODAS4, "E": 0.5 * np.eye(6)[5]}
    for tab in (other_m, other_e, inner_m, last_m, half_e):
        out = {}
        for compiled in (True, False):
            solver = RosenbrockSolver(model, rtol=1e-6, atol=1e-9, compiled=compiled, compiled_loop=False)
            solver.tableau = tab
            res = pde.Controller(solver, t_range=(0.0, case.output.t_end), tracker=None).run(model.initial_state(),
                                                                                             dt=2e-3)
            out[compiled] = (np.array(res.data), dict(solver.info))
        (u1, i1), (u0, i0) = out[True], out[False]
        assert i1["compiled_step"] and not i0["compiled_step"]
        # the error estimate sets the steps (adaptive): the same steps and rejections, the same states
        assert (i1["steps"], i1["rejected"]) == (i0["steps"], i0["rejected"])
        assert np.abs(u1 - u0).max() <= 1e-12 * np.abs(u0).max()

def test_the_compiled_trys_finiteness_check():
    """templates/rodas4.py's _all_finite (a stage whose rhs is not finite fails the try): np.all(np.isfinite)."""
    from granpde.solvers import rodas4

    model = GranularFlowPDE(plug_case(points=16))
    jac = SparseJacobian(model, method="analytic")
    check = rodas4.compiled_step_module(model, 1, band=(jac.banded.kl, jac.banded.ku))._all_finite
    a = np.linspace(-1.0, 1.0, 48)
    assert check(a) and check(np.zeros(0))
    for bad in (np.nan, np.inf, -np.inf):
        for where in (0, 17, 47):
            b = a.copy()
            b[where] = bad
            assert not check(b)

def test_keep_heap_is_idempotent():
    """The malloc thresholds are set once per process (a no-op off glibc); the answer does not change."""
    from granpde.solvers.heap import keep_heap

    first = keep_heap()
    assert isinstance(first, bool)
    assert keep_heap() is first


@pytest.mark.slow  # compiles the parallel try, rhs and banded parts
def test_threads_split_the_band_and_agree_with_one_thread():
    """solver.threads = 2: the banded system in two parts, the parallel try; the steps of the compiled try are
    the Python step's with the same parts, and the result is one thread's to rounding (another separator)."""
    case = plug_case(points=96, **{"output.t_end": 0.05, "output.interval": 0.05})
    model = GranularFlowPDE(case)
    out = {}
    spin_before = os.environ.get("GOMP_SPINCOUNT")
    for threads, compiled in ((1, True), (2, True), (2, False)):
        solver = RosenbrockSolver(model, rtol=1e-7, atol=1e-10, compiled=compiled, method="rodas5p",
                                  error_norm="perturbation", threads=threads)
        res = pde.Controller(solver, t_range=(0.0, case.output.t_end), tracker=None).run(model.initial_state(), dt=1.0)
        out[threads, compiled] = (np.array(res.data), dict(solver.info))
    # the OpenMP spin policy is set only while numba's pool starts, not left in this process's environment
    assert os.environ.get("GOMP_SPINCOUNT") == spin_before
    (u1, i1), (u2, i2), (u2p, i2p) = out[1, True], out[2, True], out[2, False]
    assert (i1["banded_parts"], i2["banded_parts"], i2p["banded_parts"]) == (1, 2, 2)
    assert i2["compiled_step"] and i2["compiled_loop"] and not i2p["compiled_step"]
    assert (i2["steps"], i2["rejected"]) == (i2p["steps"], i2p["rejected"])
    assert np.abs(u2 - u2p).max() <= 1e-12 * np.abs(u2).max()
    assert 0 < np.abs(u2 - u1).max() <= 1e-10 * np.abs(u1).max()


def test_threads_that_do_not_split_the_band_warn_and_run_serial():
    """48 points cannot be cut into 8 parts wider than the band: one part, the serial kernels, a warning
    naming solver.threads (before: silently one part with the parallel module and the thread count set)."""
    model = GranularFlowPDE(plug_case(points=48))
    with pytest.warns(RuntimeWarning, match="solver.threads = 8"):
        jac, kern = RosenbrockSolver(model, threads=8)._jacobian()
    assert jac.banded.parts == 1 and kern is model.kernels


def test_threads_is_a_solver_parameter():
    from granpde.case import CaseError

    assert load_case(CASES / "plug_train.toml").solver.threads == 1
    assert load_case(CASES / "plug_train.toml", {"solver.threads": 2}).solver.threads == 2
    with pytest.raises(CaseError, match="solver.threads"):
        load_case(CASES / "plug_train.toml", {"solver.threads": 0})
    with pytest.raises(ValueError, match="threads"):
        RosenbrockSolver(GranularFlowPDE(plug_case()), threads=0)


@pytest.mark.parametrize("method,norm", [("rodas5p", "perturbation"), ("rodas4", "state")])
def test_compiled_loop_is_the_python_loop(method, norm):
    """The compiled adaptive loop (templates/rodas_loop.py: Jacobian, forcing row, tries, controller, hold)
    takes the Python loop's steps and gives its states to the bit, rejections included (a first try of 1 s)."""
    case = plug_case(points=48, **{"output.t_end": 0.05, "output.interval": 0.05})
    model = GranularFlowPDE(case)
    out = {}
    for loop in (True, False):
        solver = RosenbrockSolver(model, rtol=1e-7, atol=1e-10, method=method, error_norm=norm, compiled_loop=loop)
        res = pde.Controller(solver, t_range=(0.0, case.output.t_end), tracker=None).run(model.initial_state(), dt=1.0)
        out[loop] = (np.array(res.data), dict(solver.info))
    (u1, i1), (u0, i0) = out[True], out[False]
    assert i1["compiled_loop"] and not i0["compiled_loop"]
    keys = ("steps", "rejected", "jacobians", "factorisations")
    assert [i1[k] for k in keys] == [i0[k] for k in keys] and i1["rejected"] >= 1
    assert np.array_equal(u1, u0)


def test_compiled_loop_rejects_a_non_physical_try_as_the_python_loop(monkeypatch):
    """A strong v mode (1 m/s) from a first try of 1 s: two tries leave the physical states (the
    controller's ``failed``: h times FAC_BAD, no error estimate) before the err > 1 rejections.  The
    compiled loop restates that branch (templates/rodas_loop.py): the same steps, rejections and bits."""
    case = plug_case(points=48, **{"output.t_end": 0.05, "output.interval": 0.05, "initial.modes": [
        {"field": "c", "n": 3, "amplitude": 0.03}, {"field": "v", "n": 2, "amplitude": 1.0}]})
    model = GranularFlowPDE(case)
    bad = []
    failed = StepController.failed
    monkeypatch.setattr(StepController, "failed", lambda self, h: (bad.append(h), failed(self, h))[1])
    out = {}
    for loop in (True, False):
        solver = RosenbrockSolver(model, rtol=1e-7, atol=1e-10, method="rodas5p", error_norm="perturbation",
                                  compiled_loop=loop)
        res = pde.Controller(solver, t_range=(0.0, case.output.t_end), tracker=None).run(model.initial_state(), dt=1.0)
        out[loop] = (np.array(res.data), dict(solver.info))
    (u1, i1), (u0, i0) = out[True], out[False]
    assert i1["compiled_loop"] and not i0["compiled_loop"]
    assert len(bad) == 2  # the Python loop's (the compiled one does not call the Python controller)
    keys = ("steps", "rejected", "jacobians", "factorisations")
    assert [i1[k] for k in keys] == [i0[k] for k in keys]
    assert np.array_equal(u1, u0)


def test_compiled_loop_in_chunks_of_one_step_is_the_same():
    """Chunked under a run control (one step per compiled call, polled in between) = one call per interval."""
    from granpde.solvers import control

    case = plug_case(points=48, **{"output.t_end": 0.05, "output.interval": 0.05})
    model = GranularFlowPDE(case)
    got = []
    for ctl in (None, control.RunControl(chunk_seconds=1e-12)):
        solver = RosenbrockSolver(model, rtol=1e-7, atol=1e-10, method="rodas5p", error_norm="perturbation")
        state = model.initial_state()
        stepper = solver.make_stepper(state)
        if ctl is None:
            stepper(state, 0.0, 0.05)
        else:
            polls = []
            ctl.poll = lambda t=None, polls=polls: polls.append(t)
            with control.active(ctl):
                stepper(state, 0.0, 0.05)
            # one step per call, polled between calls; not after the one that reaches t_end (a stop
            # request there would discard the finished interval)
            assert len(polls) == solver.info["steps"] - 1
        got.append((state.data.copy(), solver.info["steps"]))
    assert got[0][1] == got[1][1] >= 3
    assert np.array_equal(got[0][0], got[1][0])


def test_compiled_loop_guesses_the_first_step_as_the_python_loop_without_rhs_split(monkeypatch):
    """No dt: the first step is the controller's initial guess from f(u).  The compiled loop takes f(u) from
    its own rhs_split_jacobian (CompiledLoop.rhs; the kernel module's rhs_split is not called, nor in the
    warm-up): the same first step, steps and bits as the Python loop (which, with the compiled try and the
    analytic Jacobian, takes f(u) from rhs_split_jacobian too); and that f(u) is the kernel module's
    rhs_split to the bit."""
    case = plug_case(points=48, **{"output.t_end": 0.05, "output.interval": 0.05})
    model = GranularFlowPDE(case)
    u = model.initial_data()
    first = []
    initial = StepController.initial
    f0s = []
    monkeypatch.setattr(StepController, "initial",
                        lambda self, *a: (f0s.append(a[1].copy()), first.append(initial(self, *a)), first[-1])[2])
    f_split = model.kernels.rhs_split(u.copy(), model.prm, model.mult, model.dz)[0].ravel()
    out = {}
    for loop in (False, True):
        solver = RosenbrockSolver(model, rtol=1e-7, atol=1e-10, method="rodas5p", error_norm="perturbation",
                                  compiled_loop=loop)
        if loop:
            monkeypatch.setattr(model.kernels, "rhs_split", None)  # (the Python loop's, above)
            solver.warm_up(u, None)
        state = model.state_from_data(u.copy())
        solver.make_stepper(state)(state, 0.0, 0.05)
        out[loop] = (state.data.copy(), solver.info["steps"], solver.info["compiled_loop"])
    assert len(first) == 2 and first[0] == first[1] and first[0] < 0.05
    assert np.array_equal(f0s[0], f_split) and np.array_equal(f0s[1], f_split)
    assert out[True][2] and not out[False][2] and out[True][1] == out[False][1] >= 3
    assert np.array_equal(out[True][0], out[False][0])

def test_generated_solver_modules_are_kept_per_process_while_their_files_are_unchanged(tmp_path):
    """rodas4._kept: make() once for a key while the files it reads keep their stamps; a rewritten file
    builds again.  The kept step and loop modules are the ones built from scratch (the same names)."""
    from granpde.solvers import rodas4

    src = tmp_path / "src.py"
    src.write_text("A = 1\n")
    made = []

    def make():
        made.append(1)
        return object()

    first = rodas4._kept(("test", 1), (src,), make)
    assert rodas4._kept(("test", 1), (src,), make) is first and len(made) == 1
    assert rodas4._kept(("test", 2), (src,), make) is not first and len(made) == 2  # another key
    os.utime(src, ns=(os.stat(src).st_atime_ns, os.stat(src).st_mtime_ns + 1))  # touched: another stamp
    assert rodas4._kept(("test", 1), (src,), make) is not first and len(made) == 3
    names = set()
    for over in ({}, {"terms.wall_stress": False}):  # two kernel modules: each its own step and loop modules
        model = GranularFlowPDE(plug_case(points=16, **over))
        RosenbrockSolver(model, method="rodas5p", error_norm="perturbation").make_stepper(model.initial_state())
        jac = SparseJacobian(model, method="analytic")
        band = (jac.banded.kl, jac.banded.ku)
        step, loop = rodas4.compiled_step_module(model, 1, band), rodas4.compiled_loop_module(model, jac)
        assert step.__name__ == rodas4._compiled_step_module(model.kernels.__name__, 1, band).__name__
        assert loop.__name__ == rodas4._compiled_loop_module(model, jac, model.kernels.__name__).__name__
        assert rodas4.banded_module(*band).__name__ == rodas4._banded_module(*band).__name__
        names |= {step.__name__, loop.__name__}
    assert len(names) == 4
@pytest.mark.slow  # compiles the parallel Jacobian module
def test_parallel_jacobian_is_the_serial_one_bit_for_bit():
    """solver.threads > 1: the analytic Jacobian's loops and its scatter (jacobian.scatter_parallel, each cell's
    block written by one iteration) on the threads: the same CSC values to the bit, both flow directions."""
    model = GranularFlowPDE(plug_case(points=64))
    serial, par = SparseJacobian(model, method="analytic"), SparseJacobian(model, method="analytic", parts=2)
    assert par.banded.parts == 2 and par.module.__name__.startswith("granpde_ajacp_")
    u = model.initial_data()
    rng = np.random.default_rng(3)
    u *= 1.0 + 1e-2 * rng.standard_normal(u.shape)
    for flip in (False, True):
        if flip:
            u[1, 10:30] *= -1.0  # grains rising: the other upwind branches
        a, b = serial.evaluate(u).copy(), par.evaluate(u).copy()
        assert np.array_equal(a, b), np.abs(a - b).max()
        want = SparseJacobian(model, method="central").evaluate(u)
        np.testing.assert_allclose(b, want, rtol=0, atol=1e-6 * np.abs(want).max())
    from granpde.solvers.sparsity import _csc_rmatvec, _csc_rmatvec_parallel

    a = rng.standard_normal(u.size)  # J^T a, the forcing row's (the compiled loop's with threads > 1)
    p = par.pattern
    assert np.array_equal(_csc_rmatvec(p.indptr, p.indices, b, a), _csc_rmatvec_parallel(p.indptr, p.indices, b, a))


# the paper family's rhs_split_jacobian is compiled only for these checks (no default test runs its compiled loop:
# ~17 s of a cold suite): the paper's in the slow set
@pytest.mark.parametrize("which", ["plug_train", pytest.param("paper", marks=pytest.mark.slow)])
def test_rhs_and_jacobian_in_one_pass_are_the_two_calls(which):
    """rhs_split_jacobian (the compiled loop's: the rhs's loops also evaluate the Jacobian's partials) gives
    rhs_split's two arrays and jacobian_local's CSC values and outside magnitude to the bit at this state (not
    at every state: the Jacobian's values can differ in the last bit, docs/benchmarks.md, session 7)."""
    model = GranularFlowPDE(plug_case(points=64) if which == "plug_train" else paper_case())
    jac = SparseJacobian(model, method="analytic")
    u = model.initial_data()
    rng = np.random.default_rng(4)
    u *= 1.0 + 1e-2 * rng.standard_normal(u.shape)
    u[1, 5:20] *= -1.0  # both upwind branches
    f, f_loc = model.kernels.rhs_split(u, model.prm, model.mult, model.dz)
    out = jac.module.jacobian_local(u, model.prm, model.mult, model.dz, jac.src, jac.rest, jac.block, jac.data)
    data = np.zeros_like(jac.data)
    g, g_loc, out2 = jac.module.rhs_split_jacobian(u, model.prm, model.mult, model.dz, jac.src, jac.rest,
                                                   np.zeros_like(jac.block), data)
    assert np.array_equal(f, g) and np.array_equal(f_loc, g_loc) and np.array_equal(jac.data, data) and out == out2
    assert np.abs(data).max() > 0 and not np.array_equal(f, f_loc)


@pytest.mark.parametrize("which,variant", slow_except([("paper", None), ("plug_train", None), ("paper", "upwind1"),
                                                       ("paper", "centred"), ("plug_train", "upwind1"),
                                                       ("plug_train", "centred"), ("plug_train", "cells"),
                                                       ("plug_train", "faces")],
                                                      [("plug_train", None)]))
def test_unrolled_scatter_is_the_scatter_to_the_bit(which, variant):
    """rhs_split_jacobian's scatter_unrolled (jacobian._scatter_source: the operator tables' branches taken when the
    module is generated) gives jacobian.scatter's CSC values, cell blocks and outside magnitude to the bit, on random
    partials and a velocity of both signs (both upwind branches, the face weights' clips): every advective scheme
    (du_scheme 0, 1, 2) and face kind (the contact pressure on averaged faces or on the cells)."""
    from granpde import jacobian

    case = paper_case() if which == "paper" else plug_case(points=24)
    if variant in ("upwind1", "centred"):
        case = case.with_overrides({"numerics.scheme": variant})
    elif variant is not None:
        case = case.with_overrides({"numerics.contact_pressure": variant})
    model = GranularFlowPDE(case)
    jac = SparseJacobian(model, method="analytic")
    mod = jac.module
    cell, face, flux_names, weight_names = jacobian._items(model.family, jacobian._Symbols(len(model.family.fields)))
    assert cell and bool(face) == (which == "plug_train")  # (the paper's family has no flux terms)
    assert (jacobian.FACE_CELLS in {it[3] for it in face}) == (variant == "cells")
    rng = np.random.default_rng(3)
    nf, n = model.initial_data().shape
    u = model.initial_data() * (1.0 + 0.3 * rng.standard_normal((nf, n)))
    u[1] = model.case.v0 * (0.3 + np.cos(2 * np.pi * np.arange(n) / n + 0.1))
    face_vel = 0.5 * (u[1] + np.roll(u[1], -1))
    assert (face_vel < 0).any() and (face_vel > 0).any()
    cv = rng.standard_normal((len(cell), n))
    fv = rng.standard_normal((2 * len(face), n)) * (rng.random((2 * len(face), n)) < 0.8)  # some exact zeros
    divs = rng.standard_normal((max(len(flux_names), 1), n))
    weights = 1.0 + rng.standard_normal((max(len(weight_names), 1), n))
    du = jacobian._DU_SCHEME[model.scheme]
    rest = np.arange(0, jac.block.size, 7)  # any slots: the largest magnitude among them
    got = []
    for fn in ("reference", "unrolled"):
        blk, data = np.full_like(jac.block, np.nan), np.zeros_like(jac.data)
        if fn == "reference":
            out = jacobian.scatter(u, face_vel, model.dz, jac.src, rest, blk, data, mod.CELL[:len(cell)], cv, divs,
                                   mod.FACE[:len(face)], fv, weights, mod.UPWIND, du)
        else:
            out = mod.scatter_unrolled(u, face_vel, model.dz, jac.src, rest, blk, data, cv, divs, fv, weights)
        got.append((blk, data, out))
    assert np.array_equal(got[0][0], got[1][0]) and np.array_equal(got[0][1], got[1][1]) and got[0][2] == got[1][2]
    assert np.abs(got[0][1]).max() > 0
