"""The open tube (domain.boundary = "open"): keys, kernels, conservation, steady state, outlet, spatial theory."""

import numpy as np
import pytest

from granpde import closures, linear
from granpde.analysis.open_tube import steady_ode
from granpde.case import load_case
from granpde.model import GranularFlowPDE
from granpde.parameters import CaseError

from .conftest import CASES

OPEN = CASES / "open_tube.toml"
QUIET = {"inlet.perturbation": "none", "inlet.amplitude": 0.0, "inlet.frequency": None}
# a short tube at 5 g/s with wall exponent 5: every grain characteristic points down,
# linearly convectively unstable only (growth <= 0.92 1/s, far slower than the transit)
DOWN = {**QUIET, "inlet.speed": "feed", "physics.wall_exponent": 5.0, "physics.mass_flow_rate": 5e-3, "domain.length": 0.1}


def _case(**over):
    return load_case(OPEN, {k.replace("__", "."): v for k, v in over.items()})


# ------------------------------------------------------------------ keys
@pytest.mark.parametrize(
    "over, key",
    [
        ({"domain.boundary": "periodic", "inlet.perturbation": "tone"}, "inlet.perturbation"),
        ({"closure.model": "paper"}, "domain.boundary"),
        ({"forcing.mode": "flow_rate"}, "forcing.mode"),
        ({"numerics.scheme": "spectral"}, "numerics.scheme"),
        ({"inlet.frequency": None}, "inlet.frequency"),
        ({"inlet.amplitude": 0.0}, "inlet.amplitude"),
        ({"inlet.amplitude": 0.1}, "inlet.amplitude"),
        ({"outlet.condition": "porous_plug"}, "outlet.resistance"),
        ({"outlet.pressure_drop": 100.0}, "outlet.pressure_drop"),
        ({"outlet.condition": "pressure_drop", "outlet.pressure_drop": -2e5}, "outlet.pressure_drop"),
        ({"inlet.compactness": 1.2}, "inlet.compactness"),
        ({"inlet.perturbation": "chirp"}, "inlet.perturbation"),
        ({"outlet.grains": "sealed"}, "outlet.grains"),
        ({"outlet.grains": "free_exit", "outlet.relaxation_length": 0.05}, "outlet.relaxation_length"),
        ({"outlet.relaxation_length": -0.01}, "outlet.relaxation_length"),
        ({"physics.grain_viscosity": 0.0}, "physics.grain_viscosity"),  # relaxed exit: divides by eta
        ({"physics.grain_viscosity": 0.0, "outlet.grains": "basic_stress"}, "physics.grain_viscosity"),
        ({"physics.viscosity_law": "inertial", "physics.grain_viscosity_number": 0.0}, "physics.grain_viscosity_number"),
        ({"solver.error_norm": "perturbation"}, "solver.error_norm"),  # its rms would include the clock
        ({"physics.air_lag": 0.3}, "physics.air_lag: sets the periodic"),  # the ends' pressures set the gradient
    ],
)
def test_open_keys_are_validated(over, key):
    with pytest.raises(CaseError, match=key.replace(".", r"\.")):
        load_case(OPEN, over)


def test_etdrk4_refuses_the_open_tube():
    from granpde.solvers import SolverError, make_solver

    case = load_case(OPEN, {"domain.points": 32, "solver.name": "etdrk4", "solver.dt": 1e-4})
    with pytest.raises(SolverError, match="periodic"):
        make_solver(GranularFlowPDE(case), case)


def test_periodic_kernels_have_no_boundary_code():
    from granpde.kernels import _rhs_source

    case = load_case(CASES / "plug_train.toml")
    model_src = _rhs_source(GranularFlowPDE(case).family, "upwind2")
    assert "N_EXTRA = 0" in model_src and "pad_open" not in model_src and "_cells" not in model_src


# --------------------------------------------------------------- kernels
def test_uniform_state_is_steady_and_its_fluxes_are_the_feed():
    case = _case(domain__points=64, **{k.replace(".", "__"): v for k, v in QUIET.items()})
    m = GranularFlowPDE(case)
    u = m.uniform_state()
    f = m.rhs(u)
    scale = m.basic_state_scale()[:, None]
    assert np.abs(m.cells(f) / scale).max() < 1e-12
    c0, v0 = case.physics.compactness, case.v0
    n = m.n_cells
    np.testing.assert_allclose(f[2, n : n + 2], c0 * v0, rtol=1e-13)  # grain volume flux in and out
    np.testing.assert_allclose(f[0, n : n + 2], (1 - c0) * v0, rtol=1e-13)  # air carried down by the grains
    assert f[1, n] == 1.0  # the inlet clock
    rec = m.boundary_record(u)
    assert rec["grain_flux_in"] == pytest.approx(case.physics.mass_flow_rate, rel=1e-13)


def test_jacobian_pattern_holds_every_entry():
    """rodas4's coloured Jacobian on the open pattern equals a dense finite-difference Jacobian."""
    from granpde.solvers.sparsity import SparseJacobian

    case = _case(domain__points=24, outlet__condition="porous_plug", outlet__resistance=5e3, inlet__amplitude=1e-2)
    m = GranularFlowPDE(case)
    rng = np.random.default_rng(3)
    u = m.uniform_state()
    u[:, : m.n_cells] *= 1 + 1e-2 * rng.standard_normal((3, m.n_cells))
    u[1, m.n_cells] = 0.123  # inlet clock mid-tone
    J = SparseJacobian(m, central=True).dense(u)
    ref = np.empty_like(J)
    typ = np.repeat(np.abs(m.basic_state_scale()), m.n_state)
    for j in range(u.size):
        h = 1e-6 * typ[j]
        up, um = u.ravel().copy(), u.ravel().copy()
        up[j] += h
        um[j] -= h
        ref[:, j] = (m.rhs(up.reshape(u.shape)) - m.rhs(um.reshape(u.shape))).ravel() / (2 * h)
    assert np.abs(J - ref).max() <= 1e-6 * np.abs(ref).max()


def test_free_exit_puts_no_contact_force_on_the_last_cell():
    """outlet.grains = free_exit: the last cell's momentum has no granular-pressure or viscous force,
    and the grains leave with the outlet-face value 3/2 c_{N-1} - 1/2 c_{N-2} (exact for linear c)."""
    case = _case(domain__points=32, outlet__grains="free_exit", **{k.replace(".", "__"): v for k, v in QUIET.items()})
    m = GranularFlowPDE(case)
    n = m.n_cells
    u = m.uniform_state()
    u[2, :n] = 0.6 + 0.02 * (m.z / case.length) ** 2  # c rising towards the outlet (a plug arriving)
    u[1, :n] = case.v0 * (1 + 0.1 * m.z / case.length)
    f = m.rhs(u)
    c_face = 1.5 * u[2, n - 1] - 0.5 * u[2, n - 2]
    v_face = 1.5 * u[1, n - 1] - 0.5 * u[1, n - 2]
    np.testing.assert_allclose(f[2, n + 1], c_face * v_face, rtol=1e-13)  # grain volume leaving
    # the contact forces scale with Pi_0 and eta: triple both (same kernels, other constants)
    stiffer = GranularFlowPDE(case)
    stiffer.prm[closures.K_PI0] *= 3.0
    stiffer.prm[closures.K_ETA] *= 3.0
    f3 = stiffer.rhs(u)
    assert abs(f3[1, n - 1] - f[1, n - 1]) < 1e-12 * abs(f[1, n - 1])  # the last cell: no contact force
    assert abs(f3[1, n - 2] - f[1, n - 2]) > 1e-3 * abs(f[1, n - 2])  # the cell above feels them
    ext = GranularFlowPDE(case.with_overrides({"outlet.grains": "extrapolated"}))
    e1 = ext.rhs(u)
    ext.prm[closures.K_PI0] *= 3.0
    assert abs(ext.rhs(u)[1, n - 1] - e1[1, n - 1]) > 1e-3 * abs(e1[1, n - 1])  # extrapolated: it does


def _steady_then_dense_end(grains):
    """A quiet 32-cell tube with outlet.grains = GRAINS: checks its uniform state is steady, then returns
    (case, model, N, state) with a compactness rising towards the exit (a dense end)."""
    quiet = {k.replace(".", "__"): v for k, v in QUIET.items()}
    case = _case(domain__points=32, outlet__grains=grains, **quiet)
    m = GranularFlowPDE(case)
    n = m.n_cells
    u = m.uniform_state()
    assert np.abs(m.cells(m.rhs(u)) / m.basic_state_scale()[:, None]).max() < 1e-12
    u[2, :n] = 0.6 + 0.02 * (m.z / case.length) ** 2
    return case, m, n, u


def test_basic_stress_exit_pushes_a_dense_end_out():
    """outlet.grains = basic_stress: the uniform state stays steady; a compactness rising to the exit is
    pushed out (its contact stress above Pi(c_0)), where the free exit puts no force on the last cell."""
    case, m, n, u = _steady_then_dense_end("basic_stress")
    pushed = m.rhs(u)[1, n - 1]
    free = GranularFlowPDE(case.with_overrides({"outlet.grains": "free_exit"})).rhs(u)[1, n - 1]
    assert pushed > free + 1e-3 * abs(free)


def test_relaxed_exit_is_the_free_exit_loaded_towards_the_basic_stress():
    """outlet.grains = relaxed: uniform state steady; l -> infinity is the free exit; a dense end is pushed
    out with the force alpha (S_in - Pi(c_0))/dz, alpha = dz/(l + dz), on the last cell only, and leaves
    faster through the exit face."""
    case, m, n, u = _steady_then_dense_end("relaxed")
    relaxed = m.rhs(u)
    free = GranularFlowPDE(case.with_overrides({"outlet.grains": "free_exit"})).rhs(u)
    far = GranularFlowPDE(case.with_overrides({"outlet.relaxation_length": 1e12})).rhs(u)
    np.testing.assert_allclose(far, free, rtol=1e-9, atol=1e-12)
    assert np.array_equal(relaxed[:, : n - 1], free[:, : n - 1])  # only the last cell is touched...
    ph, dz, ell = case.physics, case.dz, case.outlet.relaxation_length
    c_in = 0.5 * (u[2, n - 1] + u[2, n - 2])

    def stress(c):
        return ph.granular_pressure * c / (ph.max_compactness - c)

    s_in = stress(c_in) - ph.grain_viscosity * (u[1, n - 1] - u[1, n - 2]) / dz
    force = dz / (ell + dz) * (s_in - stress(ph.compactness)) / dz  # ... by this push (N/m^3), downwards
    assert force > 0
    np.testing.assert_allclose(relaxed[1, n - 1] - free[1, n - 1], force / (ph.grain_density * u[2, n - 1]), rtol=1e-6)
    # the push enters through the v ghost, which also sets the exit face's speed: the dense end leaves faster
    # (docs/physics.md section 8), and the outlet-face grain flux integral grows faster than with the free exit
    assert free[2, n - 1] < 0 and relaxed[2, n - 1] < 10.0 * free[2, n - 1]  # measured: 24x
    assert relaxed[2, n + 1] > 1.02 * free[2, n + 1]  # measured: 1.046x


def test_kernels_cached_looks_at_the_open_module(monkeypatch):
    """run.kernels_cached asks for the open tube's kernel module, not the periodic one."""
    from granpde import model
    from granpde.run import kernels_cached

    seen = []
    real = model.kernel_module

    def spy(family, scheme, boundary="periodic"):
        seen.append(boundary)
        return real(family, scheme, boundary)

    monkeypatch.setattr(model, "kernel_module", spy)
    kernels_cached(_case(domain__points=32))
    assert seen == ["open"]


@pytest.mark.slow
def test_shipped_open_tube_runs_20_s_with_plugs_through_the_outlet():
    """cases/open_tube.toml as shipped: 20 s complete, a train to the end, plugs through the outlet, budgets to 1e-8.

    With outlet.grains = extrapolated the same run stopped at t = 10.66 s (a plug jammed at z = L); with
    free_exit it completed, but a dense front grew up from the exit from 10.5 s and filled the tube
    (c = 0.628 carrying 0.35 g/s); with relaxed (shipped) the train lasts the 20 s."""
    from granpde.analysis.open_tube import mass_budget
    from granpde.run import simulate

    case = load_case(OPEN)
    assert case.output.t_end >= 20.0 and case.outlet.grains == "relaxed"
    ds = simulate(case)
    assert ds.attrs["status"] == "complete" and float(ds.attrs["t_final"]) == case.output.t_end
    assert float(ds.c.max()) > 0.63  # plugs formed (c_0 = 0.6, c_max = 0.64)
    assert float(ds.c.isel(z=-1).max()) > 0.62  # and left through the outlet
    late = ds.sel(time=slice(15.0, None))
    assert float(late.c.max()) > 0.63 and float(late.c.min()) < 0.57  # still a train over t >= 15 s
    assert abs(float(late.c.mean()) - 0.6) < 5e-3  # no dense column (free exit: 0.628)
    W = case.physics.mass_flow_rate
    assert abs(float(late.grain_flux_out.mean()) - W) < 0.1 * W  # (free exit: 0.35 g/s of 0.52)
    budget = mass_budget(ds, case)
    assert budget["grain"] < 1e-8 and budget["air"] < 1e-8
    assert budget["grain_through"] > 0.5  # most of a tube's content passed through


# ----------------------------------------------------------- conservation
def _budget(ds, case):
    dz, g = case.dz, case.physics.gamma
    grain = ds.c.sum("z") * dz + ds.grain_out - ds.grain_in
    air = ((1 - ds.c) * (1 + ds.p) ** (1 / g)).sum("z") * dz + ds.air_out - ds.air_in
    return (float(np.abs(grain - grain[0]).max() / grain[0]), float(np.abs(air - air[0]).max() / air[0]))


# rk4 needs ~10^5 explicit steps here (~100 s of CPU): slow set
# linear invariants hold for every solver: the default set takes scipy-bdf (the open tube's rhs and Jacobian,
# compiled by the tests above); rodas4's compiled try for the open tube (~35-50 s of a cold suite) is compiled by
# no other default test, so it runs in the slow set with rk4
@pytest.mark.parametrize("solver", ["scipy-bdf", pytest.param("rodas4", marks=pytest.mark.slow),
                                    pytest.param("rk4", marks=pytest.mark.slow)])
def test_mass_is_conserved_with_the_boundary_fluxes(solver):
    from granpde.run import simulate

    over = {"domain.points": 64, "domain.length": 0.064, "inlet.perturbation": "noise", "inlet.amplitude": 1e-2,
            "inlet.frequency": 20.0, "inlet.noise_modes": 16, "output.t_end": 0.2, "output.interval": 0.05,
            "solver.name": solver, "outlet.condition": "porous_plug", "outlet.resistance": 2e3}
    case = load_case(OPEN, over)
    ds = simulate(case)
    grain, air = _budget(ds, case)
    assert ds.grain_in[-1] > 0.9 * case.physics.compactness * case.v0 * 0.2  # a real throughput
    assert grain < 1e-13
    # air: a linear invariant of the air mass, which the state holds through p (nonlinear): the time error
    assert air < {"rodas4": 1e-8, "scipy-bdf": 1e-10, "rk4": 1e-10}[solver]  # 5.7e-12, 1.5e-11 (session 13)


# ------------------------------------------------------------ steady state
# benchmarks/open_tube_steady.py: max |c - c_ODE| on 100 cells, and the error ratios 200/100 cells in c and p
STEADY = {"free_exit": (1e-7, 0.5, 0.3),  # 3.7e-8; ratios 0.32, 0.25 (second order in p)
          "relaxed": (2e-5, 0.6, 0.6)}  # 7.08e-6; ratios 0.41, 0.37 (first order: the one-sided dS/dz)


@pytest.mark.slow
@pytest.mark.parametrize("grains", sorted(STEADY))
def test_steady_state_matches_its_ode_in_z(grains):
    from granpde.run import simulate

    c_in = 0.58
    errors = []
    for n in (100, 200):
        case = load_case(OPEN, {**DOWN, "inlet.compactness": c_in, "domain.points": n, "output.t_end": 2.0,
                                "output.interval": 0.5, "outlet.grains": grains})
        sol, q = steady_ode(case, c_in)
        ds = simulate(case)
        y = sol.sol(ds.z.values)
        # steady: the last two outputs agree
        # (1.2e-10 seen in the final CI check of this session: the last 0.5 s still relaxes at that level)
        assert np.abs(ds.c[-1] - ds.c[-2]).max() < 1e-9
        errors.append((np.abs(ds.c[-1].values - q / y[0]).max(), np.abs(ds.p[-1].values - y[2]).max()))
    (ec1, ep1), (ec2, ep2) = errors
    p_scale = np.abs(sol.sol(np.linspace(0, case.length, 50))[2]).max()
    assert p_scale > 1e-5  # the inlet compactness drives a real pressure profile
    # free exit: c 3.7e-8, 1.17e-8 (c_0 - c_in = 0.02), p 5.3e-9, 1.33e-9 = 1.2e-4, 2.9e-5 p_scale on 100, 200 cells;
    # relaxed (l = 0.03 m): c 7.08e-6, 2.87e-6, p 2.48e-8, 9.08e-9 = 5.4e-4, 2.0e-4 p_scale
    bound, ratio_c, ratio_p = STEADY[grains]
    assert ec1 < bound and ep1 < 1e-3 * p_scale
    assert ec2 < ratio_c * ec1  # converges in c
    assert ep2 < ratio_p * ep1  # and in p


# ---------------------------------------------------------------- outlet
@pytest.mark.slow
@pytest.mark.parametrize("grains", ["relaxed", "free_exit"])
def test_a_pulse_leaves_through_the_outlet_without_reflection(grains):
    """A compactness pulse advected out: the open tube against the same run on a tube twice as long."""
    from granpde.run import simulate

    out = {}
    for length, n in ((0.1, 200), (0.2, 400)):
        case = load_case(OPEN, {**DOWN, "domain.length": length, "domain.points": n, "output.t_end": 0.3, "output.interval": 0.01,
                                "outlet.grains": grains})
        m = GranularFlowPDE(case)
        u = m.initial_data()
        u[2, :n] *= 1 + 1e-4 * np.exp(-(((m.z - 0.05) / 0.005) ** 2))
        out[length] = simulate(case, initial=u).c.values
    pulse = np.abs(out[0.2] - 0.6).max()
    reflected = np.abs(out[0.1] - out[0.2][:, :200]).max()
    assert pulse > 5e-5
    # measured: relaxed (l = 0.03 m) 0.797 %, free exit 0.806 %, extrapolated 0.793 %, basic_stress 2.245 %
    assert reflected < 1e-2 * pulse


# ---------------------------------------------------------- spatial theory
def test_spatial_roots_are_the_temporal_branches_at_real_k():
    """omega(k) for real k, then k(omega): the real k must be among the roots (continuous and semi-discrete)."""
    case = load_case(OPEN, {**QUIET, "domain.points": 200})
    A = linear.polynomial_matrix(case)
    k = np.array([20.0, 70.0, 300.0])
    np.testing.assert_allclose(A[0] + k[:, None, None] * A[1] + k[:, None, None] ** 2 * A[2], linear.matrix(linear.LinearisedCase(case), k), rtol=1e-12, atol=1e-9)
    for discrete in (False, True):
        om, _ = linear.dispersion(case, k, discrete=discrete)
        for j in range(k.size):
            for b in range(om.shape[0]):
                roots = linear.spatial_roots(case, om[b, j], discrete=discrete)[:, 0]
                assert np.min(np.abs(roots - k[j])) < 1e-7 * k[j]


@pytest.mark.slow
def test_instability_character():
    """Run 1's tube is absolutely unstable; at 5 g/s convective; the resistive paper-like wall stable."""
    run1 = linear.pinch_point(load_case(OPEN, QUIET))
    assert run1["character"] == "absolute" and run1["pinch"] and run1["absolute_growth"] > 2.0
    fast = linear.pinch_point(load_case(OPEN, {**QUIET, "physics.mass_flow_rate": 5e-3}))
    assert fast["character"] == "convective" and fast["pinch"] and fast["absolute_growth"] < 0 < fast["temporal_growth"]
    stable = load_case(OPEN, {**QUIET, "physics.wall_exponent": 5.0})
    assert linear.temporal_bound(stable) <= 0.0
    with pytest.raises(ValueError, match="flow_rate"):
        linear.polynomial_matrix(load_case(CASES / "plug_train.toml"))


@pytest.mark.slow
def test_inlet_tone_grows_at_the_complex_k_rate():
    """cases/open_tube_convective.toml: an inlet tone's growth along the tube against -Im k(omega).

    Lock-in over the last second (4 periods), log-linear fit over 0.1-0.3 m; measured 10.0097 1/m
    against 9.99487 (semi-discrete) and 10.0127 (continuous), Re k 56.45 against 56.36 1/m."""
    from granpde.analysis.open_tube import tone_growth
    from granpde.run import simulate

    case = load_case(CASES / "open_tube_convective.toml")
    ds = simulate(case)
    res = tone_growth(ds, case, case.inlet.frequency, 1.0, (0.1, 0.3))
    assert res["discrete"]["growth"] > 5.0  # a real spatial amplification (e^4 over the tube)
    assert res["rel_error_discrete"] < 1e-2 and res["rel_error_continuous"] < 1e-2
    assert abs(res["measured_k"] - res["discrete"]["k"].real) < 1e-2 * res["discrete"]["k"].real
    assert res["fit_residual"] < 0.05  # log|a| is a straight line (0.0096 measured)


@pytest.mark.slow
def test_inlet_tone_on_the_absolutely_unstable_tube_in_its_linear_window():
    """cases/open_tube.toml (absolute): a 4 Hz tone switched on smoothly, measured before the absolute mode.

    The most amplified downstream root at 4 Hz is the air's diffusion wave, k+ = 2.6153 + 2.6134i 1/m
    (it decays down the tube); P(L) = P_atm reflects it, so p is fitted with two waves over 0.3-0.9 m
    at t = 1-2 s (benchmarks/open_tube_tone.py --absolute: 2.61208, rel. 5.4e-4)."""
    from granpde.analysis.open_tube import tone_growth
    from granpde.run import simulate

    over = {"inlet.frequency": 4.0, "inlet.ramp": 0.5, "output.t_end": 2.0, "output.interval": 0.015625}
    case = load_case(OPEN, over)
    assert linear.pinch_point(case)["character"] == "absolute"
    ds = simulate(case)
    res = tone_growth(ds, case, 4.0, 1.0, (0.3, 0.9), field="p", waves=2)
    assert res["rel_error_discrete"] < 1e-2 and res["rel_error_continuous"] < 1e-2
    assert abs(res["measured_k"] - res["discrete"]["k"].real) < 1e-2 * res["discrete"]["k"].real
    assert res["fit_residual"] < 1e-3  # 1.7e-5 measured
    assert float(np.abs(ds.c - case.physics.compactness).max()) < 1e-4  # still linear


def test_inlet_ramp_switches_the_signal_on_smoothly():
    from granpde.boundary import K_RAMP, inlet_signal

    m = GranularFlowPDE(_case(domain__points=32, inlet__ramp=0.5))
    step = GranularFlowPDE(_case(domain__points=32))
    assert m.prm[K_RAMP] == 0.5 and step.prm[K_RAMP] == 0.0
    for tau in (0.05, 0.3, 2.0):
        ratio = inlet_signal(tau, m.prm) / inlet_signal(tau, step.prm)
        assert ratio == pytest.approx(1 - np.exp(-((tau / 0.5) ** 2)), rel=1e-12)
    with pytest.raises(CaseError, match=r"inlet\.ramp"):
        _case(domain__points=32, inlet__ramp=0.5, **{k.replace(".", "__"): v for k, v in QUIET.items()})


@pytest.mark.slow
def test_the_fed_convective_tube_has_a_growing_global_mode():
    """With the feeder imposing v at z = 0 the convective tube has a real growing global mode; free, none."""
    from granpde.analysis.open_tube import global_modes

    fed = global_modes(load_case(CASES / "open_tube_convective.toml", {"inlet.speed": "feed", "domain.points": 200}), 1)
    free = global_modes(load_case(CASES / "open_tube_convective.toml", {"domain.points": 200}), 1)
    assert fed[0].real > 1.0 and abs(fed[0].imag) < 1e-6  # 2.769 1/s
    assert free[0].real < -1.0  # -8.00 1/s


@pytest.mark.slow  # ~20 s of CPU (three rk4 runs)
def test_resume_restores_the_boundary_columns(tmp_path):
    """An open run resumed half-way (rk4) ends bit-identical to the uninterrupted one, budgets included."""
    import json

    import netCDF4

    from granpde.io import open_run
    from granpde.run import resume, simulate

    over = {"domain.points": 32, "domain.length": 0.032, "inlet.amplitude": 1e-3, "inlet.frequency": 25.0,
            "solver.name": "rk4", "output.interval": 0.01, "output.t_end": 0.04}
    full = simulate(load_case(OPEN, over))
    half = tmp_path / "half.nc"
    simulate(load_case(OPEN, {**over, "output.t_end": 0.02}), output=half)
    with netCDF4.Dataset(half, "a") as nc:  # as if interrupted at t = 0.02 of a 0.04 s run
        values = json.loads(nc.getncattr("case_json"))
        values["output"]["t_end"] = 0.04
        nc.setncattr("case_json", json.dumps(values))
        nc.setncattr("status", "interrupted")
    resume(half)
    ds = open_run(half)
    for name in ("c", "v", "p", "grain_in", "grain_out", "air_in", "air_out", "inlet_clock"):
        np.testing.assert_array_equal(ds[name].values[-1], full[name].values[-1])


def test_free_inlet_speed_is_a_neumann_condition():
    case = _case(domain__points=32, inlet__speed="free")
    m = GranularFlowPDE(case)
    u = m.uniform_state()
    u[1, : m.n_cells] *= 1.01  # a faster column: the free inlet lets the feed follow it
    f = m.rhs(u)
    assert f[2, m.n_cells] == pytest.approx(case.physics.compactness * 1.01 * case.v0, rel=1e-12)
    fed = GranularFlowPDE(_case(domain__points=32, inlet__speed="feed")).rhs(u)
    assert fed[2, m.n_cells] == pytest.approx(case.physics.compactness * case.v0, rel=1e-12)  # W imposed


def test_steady_ode_refuses_the_free_inlet():
    """steady_ode imposes the fed inlet's speed; a free-inlet case is refused, naming the key."""
    with pytest.raises(ValueError, match=r"inlet\.speed"):
        steady_ode(_case(inlet__speed="free"), 0.58)


@pytest.mark.parametrize("key, value", [("physics.grain_diffusivity_number", 1.0), ("physics.grain_diffusivity", 1e-5),
                                        ("physics.dense_viscosity_exponent", 2.0)])
def test_steady_ode_refuses_what_its_equations_leave_out(key, value):
    """The ODE's grain flux is c v, its viscosity constant: a case with a compactness diffusivity or a
    dense-limit viscosity is refused, naming the key (not solved without it).  (An air share of the
    weight is refused by the open-tube case itself: test_air_share_keys_are_refused_in_the_open_tube.)"""
    name = key.split(".")[1].removesuffix("_number")
    with pytest.raises(ValueError, match=rf"physics\.{name}"):
        # (a dense-limit viscosity needs an exit other than the relaxed one)
        steady_ode(_case(inlet__speed="feed", outlet__grains="free_exit", **{key.replace(".", "__"): value}), 0.58)


@pytest.mark.parametrize("key, value", [("physics.air_weight_share", 0.3), ("physics.air_lag", 0.2)])
def test_air_share_keys_are_refused_in_the_open_tube(key, value):
    """The mean-gradient kernels add G z to P_0 (1 + p) while the open tube holds p at its ends: the outlet
    would sit phi rho_s c_0 g L off its stated pressure, unseen.  Both keys are refused there, naming the key
    and the condition that sets the gradient in a tube."""
    from granpde import CaseError

    with pytest.raises(CaseError, match=rf"{key.replace('.', '[.]')}: .*outlet.condition = \"pressure_drop\""):
        _case(**{key.replace(".", "__"): value})
