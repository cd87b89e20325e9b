"""Plug diagnostics on synthetic Datasets with known wavelength, celerity and plugs."""

import json
import math
import re

import numpy as np
import pytest
import xarray as xr

from granpde.analysis import plugs as dg

from .conftest import RUNNERS

D = 0.01


def synthetic(n_plugs=5, celerity=-0.03, length_D=40.0, points=400, t_end=10.0, nt=201, growth=None, width=0.3):
    """Compactness c = 0.6 + A(t) f(z - celerity t), f a periodic train of smooth plugs.

    f is 1 inside the plugs (a fraction ``width`` of each wavelength) and 0
    outside, with tanh edges; A is constant (saturated) or grows.
    """
    L = length_D * D
    z = (np.arange(points) + 0.5) * L / points
    t = np.linspace(0.0, t_end, nt)
    lam = L / n_plugs
    amp = np.full(nt, 0.02) if growth is None else 1e-4 * np.exp(growth * t)
    c = np.empty((nt, points))
    for i, ti in enumerate(t):
        phase = ((z - celerity * ti) / lam) % 1.0  # in [0, 1)
        f = 0.5 * (np.tanh((phase - 0.2) / 0.02) - np.tanh((phase - 0.2 - width) / 0.02))
        c[i] = 0.55 + amp[i] * f
    v = 0.6 * 0.0424 / c  # holds c v
    p = np.zeros_like(c)
    ds = xr.Dataset(
        {"c": (("time", "z"), c), "v": (("time", "z"), v), "p": (("time", "z"), p)},
        coords={"time": t, "z": z},
        attrs={"D": D, "v0": 0.0424, "case_text": "[physics]\ngamma = 1.4\n"},
    )
    return ds


@pytest.fixture(scope="module")
def train():
    return synthetic()


def test_wavelength_from_spectrum_and_spacing(train):
    s = dg.summary(train)
    assert s["wavelength_over_D"] == pytest.approx(8.0)
    assert s["wavelength_spacing_over_D"] == pytest.approx(8.0, rel=1e-6)
    assert s["n_plugs"] == 5
    assert s["spacing_std_over_D"] < 1e-6


def test_plug_and_bubble_lengths(train):
    s = dg.plug_statistics(train)
    # plugs occupy 30 % of each 8 D wavelength (threshold half-way: tanh edges cross at 0.5)
    assert s["plug_length_over_D"] == pytest.approx(0.3 * 8.0, abs=2 * 0.1)  # two cells of 0.1 D
    assert s["bubble_length_over_D"] == pytest.approx(0.7 * 8.0, abs=2 * 0.1)


def test_celerity_both_methods(train):
    assert dg.celerity_xcorr(train) == pytest.approx(-0.03, rel=1e-3)
    assert dg.celerity_phase(train) == pytest.approx(-0.03, rel=1e-6)
    down = synthetic(celerity=0.02)
    assert dg.celerity_xcorr(down) == pytest.approx(0.02, rel=1e-3)


def test_saturation_detected(train):
    assert dg.saturation(train)["saturated"]
    growing = synthetic(growth=0.5)
    sat = dg.saturation(growing)
    assert not sat["saturated"] and sat["trend"] > 0.5
    assert dg.growth_rate(growing) == pytest.approx(0.5, rel=1e-3)


def test_amplitude_over_time():
    ds = synthetic(growth=0.3)
    amp = dg.amplitude(ds)
    t = ds["time"].values
    assert np.allclose(amp["half_range"], 0.5 * 1e-4 * np.exp(0.3 * t), rtol=1e-3)


def test_conservation_checks(train):
    cons = dg.conservation(train)
    assert cons["flux_drift"] < 1e-14
    assert cons["grain_mass_drift"] < 1e-12  # a translated profile keeps its mean
    bad = train.copy(deep=True)
    bad["c"][-1] = bad["c"][-1] * 1.01
    assert dg.conservation(bad)["grain_mass_drift"] == pytest.approx(0.01, rel=1e-6)


def test_detect_plugs_wrapping():
    """A plug across the periodic boundary is one plug with its centre near 0."""
    n, dz = 100, 1.0
    x = np.zeros(n)
    x[:5] = 1
    x[-5:] = 1
    plugs = dg.detect_plugs(x, dz)
    assert len(plugs) == 1
    assert plugs[0]["length"] == 10
    assert min(plugs[0]["centre"], n - plugs[0]["centre"]) < 1e-9
    assert dg.detect_plugs(np.ones(n), dz) == []


def test_frozen_c_uses_slowness():
    ds = synthetic().drop_vars("c")
    x, name = dg.indicator(ds)
    assert name == "v" and np.allclose(x, -ds["v"].values)
    assert dg.summary(ds)["wavelength_over_D"] == pytest.approx(8.0)


@pytest.mark.parametrize("runner", RUNNERS)
def test_cli_json(tmp_path, request, runner, train):
    granpde_cli = request.getfixturevalue(runner)
    path = tmp_path / "train.nc"
    train.to_netcdf(path)
    res = granpde_cli("plugs", path, "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for key in ("wavelength_over_D", "celerity", "saturated", "amplitude", "n_plugs"):
        assert key in out
    assert out["saturated"] is True and out["n_plugs"] == 5
    assert math.isclose(out["wavelength_over_D"], 8.0)
    bad = granpde_cli("plugs", path, "--last", "2")
    assert bad.returncode == 2 and "--last" in bad.stderr


# ------------------------------------------------------------------ front widths
W90 = 2 * math.atanh(0.8)  # the 10-90 % width of tanh((z - z0)/delta), in units of delta
#: the largest relative error of the straight-line crossings over a cell of offsets, by front width in cells
#: (granpde.analysis.plugs.front_widths' Notes): O(dz^2), the width over-estimated
FRONT_TOL = {2: 0.21, 3: 0.095, 4: 0.055, 10: 0.0095, 20: 0.0025}


def tanh_train(n, rise_cells, fall_cells, offset, heights=(0.10, 0.07, 0.10, 0.085)):
    """A periodic train of len(heights) plugs of those heights on c = 0.5 with tanh rises and falls whose
    10-90 % widths are ``rise_cells`` and ``fall_cells``; the last plug wraps the end; the train shifted by
    ``offset`` cells.  Returns (profile, dz, the rises' and falls' z)."""
    dz = 1.0 / n
    z = (np.arange(n) + 0.5) * dz
    d_r, d_f = rise_cells * dz / W90, fall_cells * dz / W90
    k = len(heights)
    starts = (np.arange(k) + 0.3) / k + offset * dz  # 0.075, 0.325, 0.575, 0.825
    stops = starts + 0.5 / k
    stops[-1] = stops[-1] + 0.3 / k  # the last plug runs over z = 1, to 0.025
    x = np.full(n, 0.5)
    for h, s, e in zip(heights, starts, stops):
        for image in (-1.0, 0.0, 1.0):  # periodic: the neighbours' tails, e^-30 at most anyway
            x += h * 0.5 * (np.tanh((z - s - image) / d_r) - np.tanh((z - e - image) / d_f))
    return x, dz, starts % 1.0, stops % 1.0


@pytest.mark.parametrize("cells", sorted(FRONT_TOL))
def test_front_widths_of_tanh_fronts_at_every_resolution(cells):
    """Rises w cells wide and falls 2w wide (10-90 %), plugs of three heights, one wrapping the end: every front
    found, rises and falls told apart, each width 2 atanh(0.8) delta within the straight-line crossings' error
    (a broken interpolation, or levels taken from the profile's range instead of the local jump, fail it)."""
    n = 400 * cells  # each plug and bubble > 35 delta of the wider fronts
    worst = []
    for offset in np.linspace(0.0, 1.0, 8, endpoint=False):
        x, dz, rises, falls = tanh_train(n, cells, 2 * cells, offset)
        f = dg.front_widths(x, dz)
        assert (f["n_fronts"], f["n_rises"], f["n_falls"]) == (8, 4, 4)
        r = f["rise"]
        assert r.tolist() == [True, False] * 4 or r.tolist() == [False, True] * 4  # alternate along z
        np.testing.assert_allclose(f["width"], f["width_cells"] * dz, rtol=1e-12)
        worst.append(max(np.abs(f["width_cells"][r] / cells - 1).max(), np.abs(f["width_cells"][~r] / (2 * cells) - 1).max()))
        np.testing.assert_allclose(f["low"], 0.5, atol=1e-9)
        assert sorted(np.round(f["high"], 9)) == [0.57, 0.57, 0.585, 0.585, 0.6, 0.6, 0.6, 0.6]
        # the threshold crossing (0.55) is each front's centre at the 0.1-high plugs, nearer the plug elsewhere
        lift = lambda h, d: d * math.atanh(2 * 0.05 / h - 1)  # noqa: E731
        exp_r = np.sort((rises + [lift(h, cells * dz / W90) for h in (0.10, 0.07, 0.10, 0.085)]) % 1.0)
        exp_f = np.sort((falls - [lift(h, 2 * cells * dz / W90) for h in (0.10, 0.07, 0.10, 0.085)]) % 1.0)
        np.testing.assert_allclose(f["position"][r], exp_r, atol=0.1 * cells * dz)
        np.testing.assert_allclose(f["position"][~r], exp_f, atol=0.2 * cells * dz)
    assert max(worst) < FRONT_TOL[cells]
    if cells >= 10:
        assert max(worst) > 0.3 * FRONT_TOL[cells]  # the bound is the error's, not a loose one


def test_front_widths_of_a_window_keep_only_the_fronts_wholly_inside():
    """Not periodic: a window from inside a plug to inside a bubble keeps the three fronts whose plug and bubble
    both lie inside it, at their places in the window."""
    x, dz, rises, falls = tanh_train(4000, 10, 20, 0.3)
    whole = dg.front_widths(x, dz)
    j0, j1 = int(0.14 * 4000), int(0.76 * 4000)  # plug 1's middle .. bubble 3's middle
    f = dg.front_widths(x[j0:j1], dz, threshold=0.55, periodic=False)
    assert f["n_fronts"] == 3 and f["rise"].tolist() == [True, False, True]
    inside = (whole["position"] > 0.25) & (whole["position"] < 0.65)  # plug 2's rise and fall, plug 3's rise
    np.testing.assert_allclose(f["position"] + j0 * dz, whole["position"][inside], atol=1e-12)
    np.testing.assert_allclose(f["width"], whole["width"][inside], rtol=1e-12)
    flat = dg.front_widths(np.full(50, 0.6), 1.0)
    assert flat["n_fronts"] == 0 and flat["width"].size == 0


@pytest.mark.parametrize("periodic", [True, False])
@pytest.mark.parametrize("threshold", [None, 0.55])
def test_front_widths_of_a_profile_with_a_nan_are_none(periodic, threshold):
    """A non-finite value (in a bubble here) leaves the extremes undefined: no fronts, whether the threshold is
    the profile's (then NaN) or given (the crossings' search had failed there with an IndexError)."""
    x, dz, _, _ = tanh_train(400, 10, 20, 0.3)
    x[int(0.2 * 400)] = np.nan  # in the bubble between the wrapping plug and plug 1
    f = dg.front_widths(x, dz, threshold=threshold, periodic=periodic)
    assert f["n_fronts"] == 0 and f["width"].size == 0 and f["rise"].dtype == bool


def test_front_statistics_and_the_grid_scale_verdict(train):
    """The synthetic train's tanh edges (delta = 1.6 mm on 1 mm cells: 3.5 cells, 10-90 %) are grid-scale; on
    a grid 4x finer the same fronts are 14 cells wide and are not.  summary carries the keys."""
    s = dg.summary(train)
    delta = 0.02 * 0.08  # 0.02 of the 8 D wavelength
    for kind in ("rise", "fall"):
        assert s[f"front_width_{kind}"] == pytest.approx(W90 * delta, rel=0.06)
        assert s[f"n_fronts_{kind}"] == 5 * len(dg._last(train, 1 / 3))
    assert s["front_width_cells"] == pytest.approx(W90 * 1.6, rel=0.06) and s["fronts_grid_scale"] is True
    assert s["front_low"] == pytest.approx(0.55, abs=1e-6) and s["front_high"] == pytest.approx(0.57, abs=1e-6)
    fine = dg.front_statistics(synthetic(points=1600, nt=31, t_end=1.5))
    assert fine["front_width_cells"] == pytest.approx(4 * W90 * 1.6, rel=0.01) and fine["fronts_grid_scale"] is False
    assert s["front_grid_scale_cells"] == dg.GRID_SCALE_CELLS


def test_plugs_cli_reports_the_front_width_and_says_when_it_is_grid_scale(tmp_path, granpde_inproc):
    path = tmp_path / "train.nc"
    synthetic(nt=31, t_end=1.5).to_netcdf(path)
    res = granpde_inproc("plugs", path)
    assert res.returncode == 0, res.stderr
    line = next(ln for ln in res.stdout.splitlines() if ln.startswith("front width"))
    cells, mm = (float(v) for v in re.search(r"rises \(up along z: a plug's upper face\) ([\d.]+) cells = ([\d.]+) mm", line).groups())
    assert cells == pytest.approx(W90 * 1.6, rel=0.07) and mm == pytest.approx(W90 * 1.6, rel=0.07)  # 1 mm cells
    assert "grid-scale" in res.stdout and "set by the grid" in res.stdout
    out = json.loads(granpde_inproc("plugs", path, "--json").stdout)
    for key in ("front_width", "front_width_cells", "fronts_grid_scale", "front_width_rise_cells", "n_fronts_fall"):
        assert key in out
    fine = tmp_path / "fine.nc"
    synthetic(points=1600, nt=31, t_end=1.5).to_netcdf(fine)
    res = granpde_inproc("plugs", fine)
    assert "falls 14.1 cells = 3.53 mm" in res.stdout and "set by the grid" not in res.stdout


def test_front_widths_of_a_plug_barely_above_the_threshold():
    """A plug 0.051 high beside one 0.1 high: the threshold 0.55 lies above its 90 % level (0.5459), and its
    fronts are still 2 atanh(0.8) delta wide, read from its bubble's minimum towards its maximum."""
    x, dz, _, _ = tanh_train(4000, 10, 10, 0.3, heights=(0.1, 0.051, 0.1, 0.051))
    f = dg.front_widths(x, dz)
    low = np.isclose(f["high"], 0.551)
    assert f["n_fronts"] == 8 and low.sum() == 4
    np.testing.assert_allclose(f["width_cells"], 10, rtol=FRONT_TOL[10])


def test_plugs_cli_window_measures_only_the_fronts_inside_it(tmp_path, granpde_inproc):
    """--window is a piece of the tube, not a period: the fronts its edges cut are left out.  A standing train of 5
    plugs on the periodic 0.4 m (plug k over 0.016-0.04 m + 0.08 k m): the window 0.05-0.35 m holds plugs 1-3 whole
    but cuts plug 4 (0.336-0.36 m) and the bubble before plug 1 (0.04-0.096 m), so 2 rises (plugs 2, 3) and 3
    falls (plugs 1-3) a profile; read as a period it would have 4 of each."""
    path = tmp_path / "train.nc"
    synthetic(celerity=0.0, nt=31, t_end=1.5).to_netcdf(path)
    whole = json.loads(granpde_inproc("plugs", path, "--json").stdout)
    part = json.loads(granpde_inproc("plugs", path, "--window", "0.05:0.35", "--json").stdout)
    profiles = whole["n_fronts_rise"] // 5
    assert whole["n_fronts_rise"] == whole["n_fronts_fall"] == 5 * profiles == 5 * 11
    assert (part["n_fronts_rise"], part["n_fronts_fall"]) == (2 * profiles, 3 * profiles)
    assert part["front_width"] == pytest.approx(whole["front_width"], rel=1e-9)  # the same fronts


# ------------------------------------------------------------ weight shares (the closure's own kernels)
def _uniform_run(case, nt=3):
    """The uniform state (c_0, v_0, p = 0) of ``case`` as a stored run."""
    n, c0 = case.domain.points, case.physics.compactness
    full = lambda x: (("time", "z"), np.full((nt, n), x))  # noqa: E731
    return xr.Dataset({"c": full(c0), "v": full(case.v0), "p": full(0.0), "pressure": full(case.physics.p_atm)},
                      coords={"time": np.arange(nt, dtype=float), "z": (np.arange(n) + 0.5) * case.dz},
                      attrs={"D": case.D, "case_json": json.dumps(case.as_dict()), "case_text": case.text})


def _table1(over=None):
    from granpde import load_case

    from .conftest import ROOT

    return load_case(ROOT / "cases" / "table1" / "run01.toml", {"domain.points": 16, **(over or {})})


def test_weight_shares_of_a_uniform_state_are_phi_and_one_minus_phi():
    """The periodic scene's mean gradient (not in the stored pressure) carries phi, the wall the rest;
    a uniform state has no plug and no bubble cell."""
    case = _table1({"physics.air_lag": 0.5})
    phi = case.air_weight_share
    sh = dg.weight_shares(_uniform_run(case))  # the case from the file's own attributes
    assert 0.1 < phi < 0.9
    assert sh["all"]["air"] == pytest.approx(phi, rel=1e-12) and sh["all"]["wall"] == pytest.approx(1 - phi, rel=1e-12)
    assert sh["all"]["cells"] == 3 * 16 and sh["plugs"]["cells"] == sh["bubbles"]["cells"] == 0
    assert math.isnan(sh["plugs"]["air"]) and math.isnan(sh["bubbles"]["wall"])
    plain = dg.weight_shares(_uniform_run(_table1()))["all"]
    assert plain["air"] == 0.0 and plain["wall"] == pytest.approx(1.0, rel=1e-12)


def test_weight_shares_follow_the_closures_options():
    """What the closure's wall stress does, the shares do: the constant plug-length factor E = exp(-a 2 pi/lambda)
    scales it (a hand copy of tau_w without E gives 1 - phi), a wall stress switched off holds nothing, the
    spectral factor exp(-a|k|) filters v|v| (c/c_0)^n profile by profile."""
    a = 2e-2
    case = _table1({"physics.air_weight_share": 0.25, "physics.plug_length_a": a})
    E = math.exp(-a * 2 * math.pi / case.plug_wavelength)
    assert E < 0.9
    sh = dg.weight_shares(_uniform_run(case), case)["all"]
    assert sh["air"] == pytest.approx(0.25, rel=1e-12) and sh["wall"] == pytest.approx(0.75 * E, rel=1e-12)
    off = dg.weight_shares(_uniform_run(case.with_overrides({"terms.wall_stress": False})))["all"]
    assert off["wall"] == 0.0 and off["air"] == pytest.approx(0.25, rel=1e-12)
    # a train, the spectral factor
    spec = case.with_overrides({"closure.plug_length": "spectral", "physics.air_weight_share": 0.0})
    ds = _uniform_run(spec, nt=2)
    z = ds["z"].values
    c = 0.6 + 0.05 * np.sin(2 * np.pi * z / spec.length)[None, :] * np.ones((2, 1))
    v = spec.v0 * (1 + 0.3 * np.cos(4 * np.pi * z / spec.length))[None, :] * np.ones((2, 1))
    ds = ds.assign(c=(("time", "z"), c), v=(("time", "z"), v))
    ph, k = spec.physics, 2 * np.pi * np.fft.rfftfreq(z.size, spec.dz)
    tau = ph.grain_density * ph.compactness * ph.gravity * np.fft.irfft(
        np.fft.rfft(v * np.abs(v) / spec.v0**2 * (c / ph.compactness) ** ph.wall_exponent, axis=1) * np.exp(-a * k), z.size, axis=1)
    weight = ph.grain_density * c * ph.gravity
    got = dg.weight_shares(ds, spec)
    for part, m in (("all", np.ones(c.shape, bool)), ("plugs", c > ph.compactness), ("bubbles", c < ph.compactness)):
        assert got[part]["cells"] == m.sum() > 0
        assert got[part]["wall"] == pytest.approx(tau[m].sum() / weight[m].sum(), rel=1e-12)
    unfiltered = dg.weight_shares(ds, spec.with_overrides({"physics.plug_length_a": 0.0}))["plugs"]["wall"]
    assert abs(unfiltered - got["plugs"]["wall"]) > 1e-3  # the filter matters for this train
    # the air: -P_z of the stored pressure (centred on the periodic domain)
    p = 1e-3 * np.sin(2 * np.pi * z / spec.length)[None, :] * np.ones((2, 1))
    ds = ds.assign(p=(("time", "z"), p))
    Pz = ph.p_atm * (np.roll(p, -1, 1) - np.roll(p, 1, 1)) / (2 * spec.dz)
    got = dg.weight_shares(ds, spec, cells=z < spec.length / 4)
    m = (slice(None), z < spec.length / 4)
    assert got["all"]["air"] == pytest.approx(Pz[m].sum() / weight[m].sum(), rel=1e-12) and got["all"]["air"] > 0.01
