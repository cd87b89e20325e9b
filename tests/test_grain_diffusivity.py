"""The compactness diffusivity: physics.grain_diffusivity / grain_diffusivity_number (D_c).

The grain volume flux becomes c v - D_c c_z (``closures.flux_grain_diffusion``), in grain
continuity and in the air's compression F_c.  Checked: the linear symbol is exactly the two
diffusive entries, D_c = 0 keeps the old family, the law and the validation name their keys, the
discretised rhs's Jacobian is the semi-discrete theory, and the open tube conserves its grains with
the diffusive flux through the ends.
"""

import numpy as np
import pytest

from granpde import CaseError, closures, linear, load_case
from granpde.model import GranularFlowPDE

from .conftest import CASES
from .test_rosenbrock import analytic_against_central, plug_case

RUN01 = CASES / "table1" / "run01.toml"


def test_linear_symbol_is_the_two_diffusive_entries():
    """A(k) - A_0(k): -D_c k^2 on (c, c) and -gamma/(1 - c_0) D_c k^2 on (p, c), nothing else."""
    case = load_case(RUN01, {"physics.grain_diffusivity": 3e-5})
    k = np.array([0.3, 1.0, 3.0]) / case.D
    diff = linear.matrix(linear.LinearisedCase(case), k) - linear.matrix(linear.LinearisedCase(load_case(RUN01)), k)
    c0, gamma = case.physics.compactness, case.physics.gamma
    expected = np.zeros_like(diff)
    expected[:, closures.I_C, closures.I_C] = -3e-5 * k * k
    expected[:, closures.I_P, closures.I_C] = -gamma / (1.0 - c0) * 3e-5 * k * k
    assert np.abs(diff - expected).max() <= 1e-12 * np.abs(expected).max()


def test_zero_diffusivity_keeps_the_family():
    """Default D_c = 0: no diffusive flux term (the default runs are the old ones); D_c > 0 adds it twice."""
    fluxes = [t.flux for t in closures.family(load_case(RUN01)).flux_terms]
    assert closures.flux_grain_diffusion not in fluxes
    assert closures.constants(load_case(RUN01))[closures.K_DC] == 0.0
    on = closures.family(load_case(RUN01, {"physics.grain_diffusivity": 1e-5})).flux_terms
    rows = sorted(t.field for t in on if t.flux is closures.flux_grain_diffusion)
    assert rows == [closures.I_P, closures.I_C]
    grain = [t for t in on if t.flux is closures.flux_grain_diffusion and t.field == closures.I_C][0]
    assert grain.weight is None  # conservative: the grain budget counts it


def test_number_law_is_alpha_d_v0():
    case = load_case(RUN01, {"physics.grain_diffusivity_number": 2.5})
    assert case.grain_diffusivity == pytest.approx(2.5 * case.physics.grain_diameter * case.v0, rel=1e-15)
    assert closures.constants(case)[closures.K_DC] == case.grain_diffusivity


def test_flux_is_minus_dc_times_the_face_gradient():
    prm = closures.constants(load_case(RUN01, {"physics.grain_diffusivity": 2e-5}))
    gf = np.zeros((3, 5))
    gf[closures.I_C] = np.linspace(-3.0, 4.0, 5)
    gf[closures.I_P] = 7.0  # other rows' gradients do not enter
    got = closures.flux_grain_diffusion.py_func(np.ones((3, 5)), gf, prm)
    assert np.array_equal(got, -2e-5 * gf[closures.I_C])


@pytest.mark.parametrize(
    "over, key",
    [
        ({"physics.grain_diffusivity": -1e-5}, "physics.grain_diffusivity"),
        ({"physics.grain_diffusivity_number": -1.0}, "physics.grain_diffusivity_number"),
        ({"physics.grain_diffusivity": 1e-5, "physics.grain_diffusivity_number": 1.0}, "physics.grain_diffusivity"),
        ({"physics.grain_diffusivity_number": 1.0, "closure.model": "paper"}, "physics.grain_diffusivity_number"),
        ({"physics.grain_diffusivity": 1e-5, "closure.model": "paper"}, "physics.grain_diffusivity"),
    ],
)
def test_validation_names_the_key(over, key):
    with pytest.raises(CaseError, match=key.replace(".", r"\.")):
        load_case(RUN01, over)


@pytest.mark.slow
def test_semidiscrete_theory_is_the_jacobian_of_the_compiled_rhs():
    """On the grid, A(k) with D_c equals the finite-difference Jacobian of the compiled rhs, and the analytic
    J_loc the limit of central differences (a kernel variant of its own: slow)."""
    case = plug_case(points=24, **{"physics.grain_diffusivity": 2e-4})
    model = GranularFlowPDE(case)
    J_fd = linear.numerical_jacobian(model)
    J = linear.grid_jacobian(model)
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-8 * np.abs(J_fd).max())
    plain = linear.grid_jacobian(GranularFlowPDE(plug_case(points=24)))
    assert np.abs(plain - J).max() > 1e-4 * np.abs(J).max()  # the term is there
    u = model.initial_data()
    rng = np.random.default_rng(5)
    u = u * (1.0 + 1e-3 * rng.standard_normal(u.shape)) + 1e-4 * rng.standard_normal(u.shape) * model.basic_state_scale()[:, None]
    err, outside = analytic_against_central(model, u)
    assert err < 1e-8 and outside == 0.0


@pytest.mark.slow
def test_open_tube_conserves_grains_with_the_diffusive_flux():
    """A short open tube with a large D_c and inlet noise: grain and air budgets close with the boundary fluxes,
    and the diffusion is felt (the same run without it differs)."""
    from granpde.run import simulate

    from .test_open_tube import OPEN, _budget

    over = {"domain.points": 64, "domain.length": 0.064, "inlet.perturbation": "noise", "inlet.amplitude": 1e-2,
            "inlet.frequency": 20.0, "inlet.noise_modes": 16, "output.t_end": 0.2, "output.interval": 0.05,
            "outlet.condition": "porous_plug", "outlet.resistance": 2e3}
    case = load_case(OPEN, {**over, "physics.grain_diffusivity": 1e-4})
    ds = simulate(case)
    grain, air = _budget(ds, case)
    assert grain < 1e-13 and air < 1e-8
    plain = simulate(load_case(OPEN, over))
    assert float(np.abs(ds.c[-1] - plain.c[-1]).max()) > 1e-6


@pytest.mark.slow  # the open tube with D_c: a kernel variant no default test compiles
def test_fed_inlet_takes_in_w_minus_the_diffusive_flux():
    """``inlet.speed = feed`` imposes the advective flux c v = W/(rho_s A), not the grain flux: the Dirichlet
    ghost c = c_in adds the diffusive flux -D_c c_z(0), c_z(0) = (c_first - c_in)/(dz/2), so the grain inflow
    is W - rho_s A D_c c_z(0).  Measured on ``grain_flux_in`` (the rhs of the grain-in integral, from the
    state) of a short fed tube whose inlet compactness 0.58 differs from the column's 0.6, so that c_z(0) != 0.

    Exactly, the advective part is v_in c_f with c_f the upwind3 face value through the odd ghosts,
    (8 c_in - 3 c_first + c_second)/6: that is checked to rounding.  It equals c_in for a profile linear over
    the first two cells, and differs by c_zz dz^2/8 for a quadratic one, so once the inlet layer is resolved
    (t >= 0.06 s) W - rho_s A D_c c_z(0) holds to W max|c_zz| dz^2/(8 c_in), twice over for the third
    derivative (c_zz from the first three cells); that tolerance is under a tenth of the diffusive term, so
    the check tells the two apart.  At t = 0 (a jump 0.6 -> 0.58 at the face) c_f is 1.1 % below c_in."""
    import math

    from granpde.run import simulate

    from .test_open_tube import DOWN, OPEN

    over = {**DOWN, "inlet.compactness": 0.58, "physics.grain_diffusivity_number": 1.0, "domain.points": 40,
            "output.t_end": 0.08, "output.interval": 0.02}
    case = load_case(OPEN, over)
    ds = simulate(case)
    ph, dz, c_in = case.physics, case.dz, case.inlet.compactness
    area = math.pi * case.D**2 / 4.0
    W, Dc = ph.mass_flow_rate, case.grain_diffusivity
    c = ds.c.values
    first, second = c[:, 0], c[:, 1]
    ghost = 2.0 * c_in - first
    assert np.all((ghost > 0.5 * first) & (ghost < 0.5 * (first + ph.max_compactness)))  # the ghost limiter is off
    inflow = ds.grain_flux_in.values
    diffusive = -ph.grain_density * area * Dc * (first - c_in) / (0.5 * dz)
    c_face = (8.0 * c_in - 3.0 * first + second) / 6.0
    np.testing.assert_allclose(inflow, W * c_face / c_in + diffusive, rtol=0, atol=1e-14 * W)
    assert (inflow[0] - diffusive[0]) / W - 1.0 == pytest.approx(-0.01149, abs=1e-5)  # the jump at t = 0: the face value's
    late = ds.time.values >= 0.06 - 1e-12
    c_zz = (c[:, 2] - 2.0 * second + first) / dz**2
    tol = 2.0 * W * np.abs(c_zz) * dz**2 / (8.0 * c_in)
    assert np.all(np.abs(inflow - (W + diffusive))[late] <= tol[late])
    assert np.all(tol[late] < 0.1 * np.abs(diffusive[late]))  # the check resolves the diffusive flux
    assert np.all(np.abs(inflow - W)[late] > 10.0 * tol[late])  # the inflow is not W


def test_open_tube_table1_linear_takes_overrides(capsys):
    """`open_tube_table1.py linear --set`: the diffusivity damps the short waves, so the selected wave is longer
    and grows more slowly in space (docs/plugs.md quotes run 4's 6.16 -> 15.22 D, 21.36 -> 11.81 1/m)."""
    import sys

    from .conftest import ROOT

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import open_tube_table1 as ot

    plain = ot.linear_rows(["run04"])["run04"]
    diffusive = ot.linear_rows(["run04"], {"physics.grain_diffusivity_number": 1.0})["run04"]
    assert plain["open_lambda_over_D"] == pytest.approx(6.156, abs=1e-3)
    assert diffusive["open_lambda_over_D"] == pytest.approx(15.219, abs=1e-3)
    assert diffusive["open_spatial_growth"] == pytest.approx(11.81, abs=1e-2)
    assert plain["open_spatial_growth"] == pytest.approx(21.36, abs=1e-2)
    ot.main(["linear", "--conditions", "run04", "--set", "physics.grain_diffusivity_number=1"])
    assert "run04 | 0.0632 | convective | 15.219" in capsys.readouterr().out


def test_explicit_step_limit_sees_the_grain_diffusion_and_the_refusal_names_it():
    """With D_c far above the air's B_1 (10 against 0.3 m^2/s) the RK4 limit is the grain diffusion's,
    2.785 dz^2/(4 D_c) (the largest eigenvalue -4 D_c/dz^2, RK4 stable to -2.785 on the real axis), and a step
    beyond it is refused with the textbook limit dz^2/(2 D_c) in the message."""
    from granpde.solvers import SOLVERS, SolverError, explicit_dt_limit, resolve_dt

    case = load_case(CASES / "plug_train.toml", {"domain.points": 64, "physics.grain_diffusivity": 10.0})
    model = GranularFlowPDE(case)
    limit = explicit_dt_limit(model, SOLVERS["rk4"].stability)
    assert limit == pytest.approx(2.785 * case.dz**2 / 40.0, rel=0.02)
    bad = case.with_overrides({"solver.name": "rk4", "solver.dt": 1.5 * limit})
    with pytest.raises(SolverError, match=r"grain diffusion dz\^2/\(2 D_c\) = 3\.05e-06 s"):
        resolve_dt(model, bad, SOLVERS["rk4"])


def test_info_reports_the_grain_diffusion_limit(granpde_inproc):
    """``granpde info`` names the textbook limit dz^2/(2 D_c) beside the air's dz^2/(2 B_1), as the dt refusal
    does: with D_c = 10 m^2/s on 64 cells of 0.5 m, (0.5/64)^2/20 = 3.0517578125e-06 s; without D_c null in
    ``--json`` (the key there, as every infinite limit) and no line in the text."""
    import json

    args = ("info", CASES / "plug_train.toml", "--set", "domain.points=64", "--set", "physics.grain_diffusivity=10")
    r = granpde_inproc(*args, "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["dt_limit_grain_diffusion"] == pytest.approx((0.5 / 64) ** 2 / 20.0, rel=1e-12)
    assert d["dt_limit_grain_diffusion"] == pytest.approx(d["dz"] ** 2 / (2 * 10.0), rel=1e-12)
    r = granpde_inproc(*args)
    assert r.returncode == 0, r.stderr
    line = [ln for ln in r.stdout.splitlines() if "dz^2/(2 D_c)" in ln]
    assert line and line[0].split()[-2:] == ["3.05176e-06", "s"]
    for name in ("default.toml", "plug_train.toml"):  # no D_c: null, as the other infinite limits, and not in the text
        r = granpde_inproc("info", CASES / name, "--json")
        d = json.loads(r.stdout, parse_constant=lambda token: pytest.fail(f"not strict JSON: {token}"))
        assert "dt_limit_grain_diffusion" in d and d["dt_limit_grain_diffusion"] is None
        assert "dz^2/(2 D_c)" not in granpde_inproc("info", CASES / name).stdout


@pytest.mark.slow
@pytest.mark.parametrize("grains", ["free_exit", "relaxed", "extrapolated"])
def test_open_tube_diffusion_at_the_ends(grains):
    """The diffusive part of c_t is D_c times the discrete Laplacian with the ends' conditions: Dirichlet
    c = c_in at the inlet face (odd ghost), no diffusive flux through a free or relaxed exit (Danckwerts;
    the even ghosts would give the last interior face's gradient mirrored, of the wrong sign), the
    one-sided gradient of the extrapolated exit's linear ghosts.  Both kernel forms (fused and array)."""
    from .test_kernels import reference_rhs_local

    base = {"domain.points": 32, "outlet.grains": grains}
    plain = GranularFlowPDE(load_case(CASES / "open_tube.toml", base))
    Dc = 3e-5
    model = GranularFlowPDE(load_case(CASES / "open_tube.toml", {**base, "physics.grain_diffusivity": Dc}))
    u = model.initial_data()
    n, dz = model.n_cells, model.dz
    c = 0.6 + 0.02 * np.sin(np.linspace(0.0, 5.0, n)) + np.linspace(0.0, 0.01, n) ** 2 * 50
    u[closures.I_C, :n] = c
    c_in = model.case.physics.compactness
    ghost_out = {"free_exit": c[-2], "relaxed": c[-2], "extrapolated": 2 * c[-1] - c[-2]}[grains]
    flux = -Dc * np.diff(np.concatenate([[2 * c_in - c[0]], c, [ghost_out]])) / dz
    if grains != "extrapolated":
        flux[-1] = 0.0
    want = -np.diff(flux) / dz
    forms = {"fused": (model.kernels.rhs_local, plain.kernels.rhs_local),
             "array": (reference_rhs_local(model), reference_rhs_local(plain))}
    for form, (with_dc, without) in forms.items():
        diff = (with_dc(u, model.prm, model.mult, dz) - without(u, plain.prm, plain.mult, dz))[closures.I_C, :n]
        assert np.allclose(diff, want, rtol=1e-9, atol=1e-9 * np.abs(want).max()), form
