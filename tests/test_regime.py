"""The regime map of the plug-train closure: kinematic speeds, fastest mode, W_c."""

import math

import numpy as np
import pytest

from granpde import linear, load_case
from granpde.analysis import regime

from .conftest import CASES

PLUG = CASES / "plug_train.toml"
RUN01 = CASES / "table1" / "run01.toml"


def _reduced_roots(case, k):
    """Roots W = omega - v_0 k of the quasi-steady kinematic relation with a compressible Darcy air.

    Grain continuity, the air-mass balance with Darcy flux (relaxation time
    tau = 1/(B_1 k^2)) and a momentum balance without inertia or stresses
    (gravity, wall stress ~ v^2 c^n, pressure gradient) give

        W (Lambda/(1 - i W tau) + m g/v_0) = -(n - 1) g k,   m = 2,

    a quadratic in W.  Both limits of :func:`regime.kinematic_speed` are its
    kinematic root: tau -> 0 (air slaved) and tau -> infinity (k -> 0).
    """
    ks = regime.kinematic_speed(case)
    g, v0, n, lam = case.physics.gravity, case.v0, case.physics.wall_exponent, ks["Lambda"]
    tau = 1.0 / (case.B1 * k * k)
    return np.roots([-1j * tau * 2 * g / v0, lam + 2 * g / v0 - 1j * tau * g * (n - 1) * k, g * (n - 1) * k])


@pytest.mark.parametrize("path,over", [(PLUG, {}), (RUN01, {}), (RUN01, {"physics.wall_exponent": 4.0})])
def test_long_wave_limit_matches_reduced_relation(path, over):
    """The linear module's two slow branches tend to the reduced relation's roots as k -> 0.

    The neglected inertia and stresses enter at relative order k: the
    mismatch must fall roughly in proportion to kD.
    """
    case = load_case(path, over)
    errors = []
    for kD in (1e-5, 1e-4, 1e-3):
        k = kD / case.D
        omega = linear.dispersion(case, [k])[0][:, 0] - case.v0 * k
        err = max(min(abs(omega - W)) / abs(W) for W in _reduced_roots(case, k))
        errors.append(err)
    assert errors[-1] < 5e-3
    assert errors[0] < errors[1] < errors[2]


def test_kinematic_speed_air_slaved_and_free():
    """Where Darcy diffusion slaves the air the slow branch moves at
    v_0 - (n-1) g/(2g/v_0 + Lambda); as k -> 0 (air moving with the grains)
    at v_0 (1 - (n-1)/2), the speed the docs used to quote."""
    case = load_case(PLUG)
    ks = regime.kinematic_speed(case)
    assert ks["c_kin_free"] == pytest.approx(case.v0 * (3 - 20) / 2, rel=1e-14)
    # air slaved: a stiff air (large P_0: B_1 k^2 >> the wave) at a long wave
    stiff = load_case(PLUG, {"physics.p_atm": 1e9})
    k = 1e-3 / case.D
    cel = (linear.dispersion(stiff, [k])[0][:, 0] / k).real
    assert min(abs(cel - ks["c_kin"])) < 1e-3 * abs(ks["c_kin"])
    # free air: k -> 0 at the real P_0
    k = 1e-6 / case.D
    cel = (linear.dispersion(case, [k])[0][:, 0] / k).real
    assert min(abs(cel - ks["c_kin_free"])) < 1e-4 * abs(ks["c_kin_free"])


def test_kinematic_direction_flips_at_n_down():
    """c_kin changes sign at the wall exponent n_down = 1 + m + Lambda v_0/g."""
    case = load_case(PLUG)
    n_down = regime.kinematic_speed(case)["n_down"]
    below = regime.kinematic_speed(case.with_overrides({"physics.wall_exponent": n_down - 0.01}))["c_kin"]
    above = regime.kinematic_speed(case.with_overrides({"physics.wall_exponent": n_down + 0.01}))["c_kin"]
    assert below > 0 > above


def test_fastest_matches_linear_fastest_mode():
    """The log-grid search with parabolic refinement agrees with linear.fastest_mode."""
    for path in (PLUG, RUN01):
        case = load_case(path)
        ref = linear.fastest_mode(case, np.linspace(0, 8, 8001)[1:] / case.D)
        got = regime.fastest(case)
        assert got["lambda_over_D"] == pytest.approx(ref["wavelength"] / case.D, rel=2e-3)
        assert got["growth"] == pytest.approx(ref["growth"], rel=1e-5)
        assert got["celerity"] == pytest.approx(ref["celerity"], rel=2e-3)
        band = linear.unstable_band(case, np.linspace(0, 8, 4001) / case.D)
        assert got["band_kD_low"] == pytest.approx(band[0][0] * case.D, rel=2e-2)
        assert got["band_kD_high"] == pytest.approx(band[0][1] * case.D, rel=2e-2)


def test_fastest_stable_case_is_nan():
    """Without the grain-stress term the Table 1 closure has no growing mode here."""
    got = regime.fastest(load_case(RUN01, {"terms.grain_stress": False}))
    assert got["growth"] <= 0 and math.isnan(got["lambda_over_D"]) and math.isnan(got["celerity"])


def test_zero_celerity_flow_rate_is_a_root():
    case = load_case(RUN01)
    wc = regime.zero_celerity_flow_rate(case, 0.3e-3, 6e-3)
    assert 0.3e-3 < wc < 6e-3
    for W, sign in ((0.97 * wc, -1), (1.03 * wc, 1)):
        assert sign * regime.fastest(case.with_overrides({"physics.mass_flow_rate": W}))["celerity"] > 0


def test_regime_map_dataset(tmp_path):
    case = load_case(RUN01)
    W = [0.4e-3, 0.8e-3, 1.6e-3, 3.2e-3]
    ds = regime.regime_map(case, {"physics.grain_diameter": [159e-6, 256e-6], "physics.mass_flow_rate": W})
    assert ds["lambda_over_D"].dims == ("grain_diameter", "mass_flow_rate")
    one = regime.fastest(case.with_overrides({"physics.grain_diameter": 256e-6, "physics.mass_flow_rate": 1.6e-3}))
    assert float(ds["celerity_over_v0"].sel(grain_diameter=256e-6, mass_flow_rate=1.6e-3)) == one["celerity_over_v0"]
    cel = ds["celerity"].sel(grain_diameter=256e-6).values
    wc = float(ds["W_c"].sel(grain_diameter=256e-6))
    i = int(np.argmax(cel >= 0))
    assert W[i - 1] < wc < W[i] and cel[i - 1] < 0
    ds.to_netcdf(tmp_path / "map.nc")
    for name, var in ds.data_vars.items():
        assert "units" in var.attrs and "long_name" in var.attrs, name


# ------------------------------------------------ mean air-pressure gradient (air_weight_share)
@pytest.mark.parametrize("phi", [0.3, 0.9])
def test_kinematic_speed_with_air_weight_share(phi):
    """With a share phi of the weight on a mean air-pressure gradient the slaved kinematic speed is
    v_0 - g [(1-phi)(n-1) + phi (1+2c_0)/(1-c_0)]/((1-phi) 2g/v_0 + Lambda) (stiff air, long wave)."""
    case = load_case(RUN01, {"physics.air_weight_share": phi, "physics.p_atm": 1e9})
    ks = regime.kinematic_speed(case)
    k = 1e-3 / case.D
    cel = (linear.dispersion(case, [k])[0][:, 0] / k).real
    assert min(abs(cel - ks["c_kin"])) < 1e-3 * abs(ks["c_kin"])
    # and it differs from the phi = 0 speed by far more than that tolerance
    assert abs(ks["c_kin"] - regime.kinematic_speed(case.with_overrides({"physics.air_weight_share": 0.0}))["c_kin"]) > 1e-2 * case.v0


def test_air_weight_share_zero_keeps_the_kernels():
    """phi = 0 (the default) builds the family from the kernels without the mean gradient."""
    from granpde import closures

    fam = closures.family(load_case(PLUG))
    kernels = {t.kernel for t in fam.terms} | {t.flux for t in fam.flux_terms}
    assert closures.pressure_gradient_variable in kernels and closures.flux_air_darcy in kernels
    assert not kernels & {closures.pressure_gradient_mean, closures.flux_air_darcy_mean, closures.wall_stress_share}
    shared = closures.family(load_case(PLUG, {"physics.air_weight_share": 0.5}))
    kernels = {t.kernel for t in shared.terms} | {t.flux for t in shared.flux_terms}
    assert {closures.pressure_gradient_mean, closures.flux_air_darcy_mean, closures.wall_stress_share} <= kernels


def test_air_weight_share_is_refused_by_the_paper_model():
    """The paper model's kernels have no mean air-pressure gradient: a share given there would be ignored by
    the run, yet written to its files (io.DERIVED), so it is refused with the key's name, as air_lag is."""
    from granpde import CaseError

    with pytest.raises(CaseError, match=r'physics\.air_weight_share: applies to closure\.model = "plug_train" only'):
        load_case(CASES / "default.toml", {"physics.air_weight_share": 0.3})
    assert load_case(CASES / "default.toml", {"physics.air_weight_share": 0.0}).air_weight_share == 0.0


@pytest.mark.slow
def test_air_weight_share_basic_state_and_jacobian():
    """With phi = 0.6 and real gravity the uniform state is an equilibrium of the compiled rhs, and
    A(k) equals the finite-difference Jacobian of that rhs."""
    from granpde.model import GranularFlowPDE

    model = GranularFlowPDE(load_case(PLUG, {"physics.air_weight_share": 0.6, "forcing.mode": "gravity", "domain.points": 16}))
    u0 = model.uniform_state()
    f = model.rhs(u0)
    assert np.abs(f[1]).max() < 1e-12 * model.case.physics.gravity
    assert np.abs(f[0]).max() < 1e-12 and np.abs(f[2]).max() < 1e-14
    J_lin = linear.grid_jacobian(model)
    J_num = linear.numerical_jacobian(model)
    assert np.abs(J_lin - J_num).max() < 1e-6 * np.abs(J_num).max()


# ------------------------------------------------ the air's counterflow (air_lag: phi from the conditions)
@pytest.mark.parametrize("xi", [0.0, 0.25, 1.0])
def test_air_lag_gives_the_named_air_velocity(xi):
    """physics.air_lag = xi puts the basic state's mean air at (1 - xi) v_0: the kernels' Darcy flux at
    the uniform state, added to the air carried with the grains, gives the lab-frame superficial air
    velocity (1 - c_0)(1 - xi) v_0."""
    from granpde import closures

    case = load_case(RUN01, {"physics.air_lag": xi})
    c0, v0 = case.physics.compactness, case.v0
    prm = closures.constants(case)
    uf = np.array([0.0, v0, c0])
    gf = np.zeros(3)
    darcy = closures.flux_air_darcy_mean(uf, gf, prm)  # (1 - c)(u_a - v), m/s
    assert (1 - c0) * v0 + darcy == pytest.approx((1 - c0) * (1 - xi) * v0, rel=1e-12, abs=1e-15 * v0)
    # the derived share: the same constants as giving phi directly
    phi = case.air_weight_share
    assert phi == pytest.approx(xi * (1 - c0) * case.darcy_drag * v0 / case.physics.gravity, rel=1e-14)
    direct = closures.constants(load_case(RUN01, {"physics.air_weight_share": phi}))
    assert np.array_equal(prm, direct)


def test_air_lag_share_grows_with_flow_rate_and_falls_with_grain_size():
    """phi = xi (1 - c_0) Lambda v_0/g: proportional to W (through v_0) and to 1/d^2 (through K)."""
    base = load_case(RUN01, {"physics.air_lag": 0.2})
    W, d = base.physics.mass_flow_rate, base.physics.grain_diameter
    twice_W = base.with_overrides({"physics.mass_flow_rate": 2 * W})
    half_d = base.with_overrides({"physics.grain_diameter": d / 2})
    assert twice_W.air_weight_share == pytest.approx(2 * base.air_weight_share, rel=1e-14)
    assert half_d.air_weight_share == pytest.approx(4 * base.air_weight_share, rel=1e-14)


def test_air_lag_is_refused_where_it_cannot_hold():
    """Giving both keys, the paper model, and a lag whose counterflow would lift the grains (phi >= 1)
    are refused with the key's name."""
    from granpde import CaseError

    with pytest.raises(CaseError, match="physics.air_weight_share: physics.air_lag"):
        load_case(RUN01, {"physics.air_lag": 0.1, "physics.air_weight_share": 0.2})
    with pytest.raises(CaseError, match="physics.air_lag: applies to"):
        load_case(CASES / "default.toml", {"physics.air_lag": 0.1})
    case = load_case(RUN01, {"physics.air_lag": 0.5})
    lift = 0.5 / case.air_weight_share  # xi at which phi = 1
    from granpde.case import NoBasicState

    with pytest.raises(NoBasicState, match=r"physics.air_lag: xi = .* would carry phi = .*the air alone lifts"):
        load_case(RUN01, {"physics.air_lag": 1.01 * lift})
    with pytest.raises(CaseError, match="physics.air_lag"):
        load_case(RUN01, {"physics.air_lag": -0.1})


def test_zero_celerity_flow_rate_skips_flow_rates_without_a_basic_state():
    """With an air lag the counterflow's share grows with W; past phi = 1 there is no basic state, and
    W_c is searched among the flow rates that have one (no error)."""
    case = load_case(RUN01, {"physics.air_lag": 0.5})
    W_lift = case.physics.mass_flow_rate / case.air_weight_share  # phi = 1 here (phi is linear in W)
    wc = regime.zero_celerity_flow_rate(case, 0.3e-3, 6e-3)
    assert math.isnan(wc) or 0.3e-3 <= wc < W_lift
    # and the search itself stops at the lift: just above it the case is refused, as no basic state
    from granpde.case import NoBasicState

    with pytest.raises(NoBasicState):
        case.with_overrides({"physics.mass_flow_rate": 1.001 * W_lift})


def test_regime_map_with_air_lag_blanks_only_the_lifted_points():
    """On a regime map with an air lag the flow rates past the lift are NaN (no basic state), the others
    are computed; a point refused for another reason (d above D/10) still stops the map."""
    from granpde import CaseError

    case = load_case(RUN01, {"physics.air_lag": 0.5})
    W_lift = case.physics.mass_flow_rate / case.air_weight_share
    ds = regime.regime_map(case, {"physics.mass_flow_rate": [0.5 * W_lift, 2.0 * W_lift]})
    lam = ds["lambda_over_D"].values
    assert math.isfinite(lam[0]) and math.isnan(lam[1])
    with pytest.raises(CaseError, match="physics.grain_diameter"):
        regime.regime_map(case, {"physics.grain_diameter": [256e-6, 400e-6]})


def test_air_lag_reaches_the_kinematic_speed_the_kernels_and_the_cli():
    """Everything downstream of the air's share takes it from the case (given or from the lag): the kinematic
    speed equals the one with the same phi given, and the stiff-air long-wave celerity; the family has the
    mean-gradient kernels; ``granpde regime --json`` reports phi and the same speed."""
    from granpde import closures
    from granpde.cli.regime import point_dict

    case = load_case(RUN01, {"physics.air_lag": 0.5, "physics.p_atm": 1e9})
    phi = case.air_weight_share
    assert 0.1 < phi < 0.5
    direct = load_case(RUN01, {"physics.air_weight_share": phi, "physics.p_atm": 1e9})
    ks, ks_direct = regime.kinematic_speed(case), regime.kinematic_speed(direct)
    assert ks["c_kin"] == pytest.approx(ks_direct["c_kin"], rel=1e-12) and ks["n_down"] == pytest.approx(ks_direct["n_down"], rel=1e-12)
    k = 1e-3 / case.D
    cel = (linear.dispersion(case, [k])[0][:, 0] / k).real
    assert min(abs(cel - ks["c_kin"])) < 1e-3 * abs(ks["c_kin"])
    fam = closures.family(case)
    kernels = {t.kernel for t in fam.terms} | {t.flux for t in fam.flux_terms}
    assert {closures.pressure_gradient_mean, closures.flux_air_darcy_mean, closures.wall_stress_share} <= kernels
    d = point_dict(case)
    assert d["air_weight_share"] == phi and d["air_lag"] == 0.5 and d["c_kin"] == pytest.approx(ks["c_kin"], rel=1e-12)


def test_files_carry_the_derived_air_share_and_drag():
    """Every granpde file's attributes hold the basic state's air share phi (given or from the lag) and
    the Darcy drag rate Lambda with their units: a file of an air-lag run says what phi it ran with."""
    from granpde import io

    case = load_case(RUN01, {"physics.air_lag": 0.4})
    attrs = io.file_attributes(case, "regime")
    assert attrs["air_weight_share"] == case.air_weight_share > 0 and attrs["air_weight_share_units"] == "1"
    assert attrs["darcy_drag"] == case.darcy_drag and attrs["darcy_drag_units"] == "s-1"
    assert io.file_attributes(load_case(RUN01), "regime")["air_weight_share"] == 0.0
