"""benchmarks/open_tube_table1.py: the station measurements on a synthetic train of known spacing, plug length and
speed, the plug-count definitions, and the shipped case and sweep (the conditions and constants docs/plugs.md names)."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from granpde import load_case

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import open_tube_table1 as ot  # noqa: E402

LAM, PLUG, CEL = 0.03, 0.02, 0.04  # m, m, m/s: 10 D spacing, 6.67 D plugs, period 0.75 s


def synthetic(points=1000, t_end=20.0, dt=0.02, over=None):
    """A train c = c_0 + 0.02 tanh(8 (cos(2 pi (z - CEL t)/LAM) - cos(pi PLUG/LAM))) moving down at CEL, v = v_0, P = P_atm."""
    case = load_case(ot.CASE, {"domain.points": points, **(over or {})})
    z = (np.arange(points) + 0.5) * case.length / points
    t = np.arange(0.0, t_end + dt / 2, dt)
    ph = 2 * np.pi * (z[None, :] - CEL * t[:, None]) / LAM
    c = 0.6 + 0.02 * np.tanh(8 * (np.cos(ph) - math.cos(math.pi * PLUG / LAM)))
    v = np.full_like(c, case.v0)
    ds = xr.Dataset({"c": (("time", "z"), c), "v": (("time", "z"), v), "p": (("time", "z"), 0 * c),
                     "pressure": (("time", "z"), np.full_like(c, case.physics.p_atm))},
                    coords={"time": t, "z": z},
                    attrs={"D": case.D, "v0": case.v0, "case_json": json.dumps(case.as_dict()), "case_text": case.text})
    return case, ds


def test_stations_measure_the_synthetic_trains_spacing_lengths_speed_and_counts():
    case, ds = synthetic()
    r = ot.measure(ds, [0.25, 0.5], t_from=2.0, window_D=40.0, observe=6.0)
    D = case.D
    assert r["condition"] == "run01" and r["points"] == 1000 and r["complete"] is False and ot.key_of(r) == "run01_1000"
    for s in r["stations"]:
        assert s["spacing_over_D"] == pytest.approx(LAM / D, abs=0.02)
        assert s["spacing_std_over_D"] < 0.4  # one cell, D/3
        assert s["plug_length_over_D"] == pytest.approx(PLUG / D, abs=0.35)
        assert s["bubble_length_over_D"] == pytest.approx((LAM - PLUG) / D, abs=0.35)
        assert s["period"] == pytest.approx(LAM / CEL, rel=1e-3)
        assert s["celerity_over_v0"] == pytest.approx(CEL / case.v0, rel=1e-2)
        assert s["lambda_t_over_D"] == pytest.approx(LAM / D, rel=1e-2)
        assert s["counts"] == [8, 8, 8]  # 6 s / 0.75 s per window, three windows in 2-20 s
        assert s["shares"]["all"]["air"] == 0.0
        # wall stress over weight with v = v_0 and n = 2 is c/c_0, pooled over the window's cells
        assert s["shares"]["plugs"]["wall"] > 1.0 > s["shares"]["bubbles"]["wall"]


def test_station_shares_are_the_closures_wall_stress():
    """The station's weight shares come from the closure's wall stress (granpde.analysis.plugs.weight_shares):
    the constant plug-length factor E = exp(-a 2 pi/lambda) scales every part's wall share (the former hand copy
    of tau_w, without it, did not change)."""
    a = 5e-3
    case, ds = synthetic(points=400, t_end=8.0, over={"physics.plug_length_a": a})
    E = math.exp(-a * 2 * math.pi / case.plug_wavelength)
    assert E < 0.99
    with_E = ot.station(ds, case, 0.5, 2.0)["shares"]
    case0 = case.with_overrides({"physics.plug_length_a": 0.0})
    without = ot.station(ds, case0, 0.5, 2.0)["shares"]
    for part in ("all", "plugs", "bubbles"):
        assert with_E[part]["wall"] == pytest.approx(E * without[part]["wall"], rel=1e-12)
        assert with_E[part]["air"] == without[part]["air"] == 0.0


def test_saturation_station_only_past_a_growth_along_the_tube():
    """A train whose amplitude grows linearly to z = 0.3 m saturates where it reaches 0.9 of its plateau; a train of
    one amplitude everywhere (the synthetic one, or a standing pattern) has no growth, and measure says so."""
    case, ds = synthetic()
    flat = ot.measure(ds, [0.5], t_from=2.0, at_saturation=True)
    assert flat["saturation_found"] is False
    env = np.minimum(1.0, ds["z"].values / 0.3)
    grown = ds.assign(c=0.6 + (ds["c"] - 0.6) * env[None, :])
    r = ot.measure(grown, [0.5], t_from=2.0, at_saturation=True)
    assert r["saturation_found"] is True and r["rms_inlet"] < 0.2 * r["rms_plateau"]
    assert r["z_saturation"] == pytest.approx(0.27, abs=0.005)
    assert r["stations"][-1]["label"] == "saturation + 20 D" and r["stations"][-1]["z"] == pytest.approx(0.27 + 20 * case.D, abs=0.005)
    # grown well above the inlet's rms, but with an amplitude that comes and goes along the lower half (a pattern
    # with no plateau: only the spread says so)
    z = ds["z"].values
    L = float(case.length)
    patch = np.where((z >= 0.5 * L) & (np.sin(2 * np.pi * z / 0.2) < -0.5), 0.4, 1.0)  # a third of the lower half
    p = ot.measure(ds.assign(c=0.6 + (ds["c"] - 0.6) * (env * patch)[None, :]), [0.5], t_from=2.0, at_saturation=True)
    assert p["rms_plateau"] > 2.0 * p["rms_inlet"] and p["rms_plateau_spread"] > 0.5
    assert p["saturation_found"] is False


def test_saturation_plateau_over_a_given_z_range():
    """A train growing linearly to z = 0.6 m in the 1 m tube: the default plateau (the median rms over 0.5-1 m) is
    the full amplitude, so it saturates at 0.9 x 0.6 = 0.54 m; over 0.3-0.6 m (a 0.6 m tube's lower half) the
    median is 0.75 of it and the train "saturates" at 0.9 x 0.75 x 0.6 = 0.405 m."""
    case, ds = synthetic()
    env = np.minimum(1.0, ds["z"].values / 0.6)
    grown = ds.assign(c=0.6 + (ds["c"] - 0.6) * env[None, :])
    full = ot.measure(grown, [0.5], t_from=2.0, at_saturation=True)
    part = ot.measure(grown, [0.5], t_from=2.0, at_saturation=True, plateau=(0.3, 0.6))
    assert full["plateau_z"] == [0.5, 1.0] and part["plateau_z"] == [0.3, 0.6]
    assert full["z_saturation"] == pytest.approx(0.54, abs=0.005) and part["z_saturation"] == pytest.approx(0.405, abs=0.005)
    assert part["rms_plateau"] == pytest.approx(0.75 * full["rms_plateau"], rel=0.02)
    assert part["stations"][-1]["z"] == pytest.approx(0.405 + 20 * case.D, abs=0.005)
    assert part["rms_plateau_spread"] == pytest.approx(0.4 / 0.75, abs=0.02)  # 10-90 %: 0.55..0.95 over 0.75


def test_measure_cli_passes_the_plateau_range(tmp_path, capsys):
    case, ds = synthetic(points=400, t_end=6.0, dt=0.05)
    env = np.minimum(1.0, ds["z"].values / 0.6)
    f, out = tmp_path / "grown.nc", tmp_path / "m.json"
    ds.assign(c=0.6 + (ds["c"] - 0.6) * env[None, :]).to_netcdf(f)
    ot.main(["measure", str(f), "--stations", "0.5", "--t-from", "2", "--at-saturation", "--plateau", "0.3", "0.6", "-o", str(out)])
    r = next(iter(json.loads(out.read_text()).values()))
    assert r["plateau_z"] == [0.3, 0.6] and r["z_saturation"] == pytest.approx(0.405, abs=0.01)  # 0.54 without it


def test_window_plugs_drops_plugs_cut_by_the_window_edges():
    x = np.array([1, 1, 0, 0, 1, 1, 1, 0, 0, 1, 0, 0, 1], float)
    wp = ot.window_plugs(x, 1.0)
    assert wp["lengths"].tolist() == [3.0, 1.0]
    assert wp["centres"].tolist() == [5.5, 9.5]
    assert wp["bubbles"].tolist() == [2.0]


def test_shift_has_the_sign_of_a_downward_train():
    z = np.linspace(0, 10, 1001)
    a = np.sin(2 * np.pi * z) * np.exp(-((z - 5) / 2) ** 2)
    b = np.sin(2 * np.pi * (z - 0.1)) * np.exp(-((z - 5.1) / 2) ** 2)  # a moved 10 samples down
    assert ot.shift(a, b, 40) == pytest.approx(10.0, abs=0.3)
    assert ot.shift(b, a, 40) == pytest.approx(-10.0, abs=0.3)


def test_within_one_plug_count_over_a_length():
    # 333 D of tube: 5.9 D gives 56.4 plugs, 6.0 D 55.5 (within one), 6.1 D 54.6 (not)
    assert ot.within(6.0, 5.9, 333.3) and not ot.within(6.1, 5.9, 333.3)
    # over 50 D the same 6.1 D is within one (8.20 against 8.47), 10 D is not (5 against 8.47)
    assert ot.within(6.1, 5.9, 50.0) and not ot.within(10.0, 5.9, 50.0)


def test_comparison_counts_windows_against_the_predicted_frequency():
    case, ds = synthetic(t_end=14.0)
    res = {"run01_1000": ot.measure(ds, [0.5], t_from=2.0)}
    omega = 2 * math.pi * CEL / LAM  # 8 plugs per 6 s
    lin = {"run01": {"open_lambda_over_D": 10.0, "open_omega": omega, "temporal_lambda_over_D": 5.9, "temporal_omega": 2.5 * omega}}
    (row,) = ot.comparison(res, lin, {})
    assert row["within_tube_open"] and row["within_box_open"] and row["within_count_open"]
    assert not row["within_tube_temporal"] and not row["within_box_temporal"] and not row["within_count_temporal"]
    assert row["measured"] == [(7.1, 1.7), (8.9, 1.3)] and row["within_sigma"] == [False, True]  # 10 D: run 2 (8.9 +- 1.3), not run 1 (7.1 +- 1.7)


def test_shipped_case_and_sweep_are_the_seven_conditions_with_the_1368_fit():
    from granpde.sweep import load_sweep

    fit = json.loads(ot.FIT.read_text())
    sweep = load_sweep(ROOT / "cases" / "sweeps" / "open_tube_table1.toml")
    got = sorted((p.case.physics.grain_diameter, p.case.physics.mass_flow_rate) for p in sweep.points())
    assert np.allclose(got, sorted(v[:2] for v in ot.CONDITIONS.values()), rtol=1e-12, atol=0)
    for p in sweep.points():
        c = p.case
        assert all(c.get(k) == v for k, v in fit["params"].items())
        assert c.domain.boundary == "open" and c.length == 1.0 and c.outlet.condition == "atmospheric"
        assert c.physics.dense_viscosity_exponent == 2.0 and c.inlet.perturbation == "noise"
    assert sweep.keep_runs
    # the table's measured values are data/table1.csv's
    assert ot.table1()[4] == (3.1, 0.8) and len(ot.table1()) == 10


def test_table_of_the_shipped_results_prints_the_counts_docs_quote(capsys):
    """docs/plugs.md (session 6) quotes `open_tube_table1.py table` on the shipped results: it must still print them."""
    res, lin = ot.ROOT / "benchmarks" / "results" / "open_tube_table1.json", ot.ROOT / "benchmarks" / "results" / "open_tube_table1_linear.json"
    ot.main(["table", str(res), "--linear", str(lin)])
    out = capsys.readouterr().out
    assert "run01 | 0.250 |" in out and "saturation + 20 D" in out
    rows = ot.comparison(json.loads(res.read_text()), json.loads(lin.read_text()), ot.periodic_rows())
    # no station of any condition is within one plug count over the tube, of either predictor
    assert rows and not any(r["within_tube_open"] or r["within_tube_temporal"] for r in rows)
    ot.main(["resolution", str(ot.ROOT / "benchmarks" / "results" / "open_tube_table1_resolution.json")])
    assert "1667 points" in capsys.readouterr().out


def test_resolution_pairs_stations_by_label_and_flags_different_windows(tmp_path, capsys):
    """Two grids of one condition whose station lists differ in order and length, one with another window."""
    def st(label, z, lam, t_from=25.0):
        return {"label": label, "z": z, "t_from": t_from, "t_to": 40.0, "spacing_over_D": lam, "spacing_std_over_D": 1.0,
                "plug_length_over_D": 5.0, "bubble_length_over_D": 1.0, "celerity_over_v0": 0.9, "frequency_omega": 10.0,
                "c_min": 0.5, "c_max": 0.63}
    coarse = {"condition": "run01", "length": 1.0, "points": 3333,
              "stations": [st("z = 0.25 L", 0.25, 7.5), st("z = 0.5 L", 0.5, 9.7), st("saturation + 20 D", 0.26, 7.7, 19.7)]}
    fine = {"condition": "run01", "length": 1.0, "points": 6667,
            "stations": [st("saturation + 20 D", 0.30, 8.1), st("z = 0.25 L", 0.25, 7.6)]}
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"run01_3333": coarse}))
    b.write_text(json.dumps({"run01_6667": fine}))
    ot.main(["resolution", str(a), str(b)])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2  # z = 0.5 L has no partner on the fine grid
    assert "spacing 7.50" in lines[0] and "spacing 7.60" in lines[0] and "windows differ" not in lines[0]
    assert "spacing 7.70" in lines[1] and "spacing 8.10" in lines[1] and lines[1].endswith("[windows differ: not a grid comparison]")


# ------------------------------------------------------------------ the held-out score (session 7)
#: synthetic Table 1 (run -> lambda/D, sigma) and model spacings (condition -> lambda/D) with known scores
MEAS = {1: (7.0, 1.0), 2: (9.0, 1.0), 3: (5.0, 0.5), 4: (3.0, 1.0), 5: (8.0, 5.0), 6: (5.0, 2.0), 7: (4.0, 1.0),
        8: (11.0, 1.5), 9: (8.5, 0.5), 10: (6.5, 2.0)}
MODEL = {"run01": 8.5, "run03": 6.0, "run04": 4.5, "run05": 12.0, "run06": 5.5, "run08": 9.0, "run10": 6.5}


def _results(model, points=6667, label="saturation + 20 D", skip=()):
    return {f"{name}_{points}": {"condition": name, "points": points, "length": 1.0, "dz_over_D": 3333 / points / 10,
                                 "stations": [{"label": label, "z": 0.3, "t_from": 25.0, "t_to": 40.0, "spacing_over_D": lam}]}
            for name, lam in model.items() if name not in skip}


def test_heldout_scores_within_sigma_per_run_and_the_mean_absolute_error():
    """Held out 2,4,5,7,9,10: run 2 -0.5 D (within 1.0), run 4 +1.5 (not, 1.0), run 5 +4.0 (within 5.0), run 7 +1.5
    (not within its own 1.0, although within run 6's 2.0 at the same condition), run 9 +0.5 (on its sigma 0.5: within),
    run 10 0.0: 4 of 6, mean |error| 8/6 D (the signed mean would be 7/6)."""
    out = ot.heldout(_results(MODEL), MEAS)
    assert out["train"] == [1, 3, 6, 8] and out["heldout"] == [2, 4, 5, 7, 9, 10]
    st = out["stations"]["saturation + 20 D"]
    m = st["model"]
    assert [r["run"] for r in m["rows"]] == [2, 4, 5, 7, 9, 10] and m["missing"] == []
    assert [r["within_sigma"] for r in m["rows"]] == [True, False, True, False, True, True]
    assert [r["error"] for r in m["rows"]] == pytest.approx([-0.5, 1.5, 4.0, 1.5, 0.5, 0.0])
    assert m["within_sigma"] == 4 and m["n"] == 6 and m["mean_abs_error"] == pytest.approx(8 / 6)
    pred, meas = [8.5, 4.5, 12.0, 5.5, 9.0, 6.5], [9.0, 3.0, 8.0, 4.0, 8.5, 6.5]
    assert m["correlation"] == pytest.approx(np.corrcoef(pred, meas)[0, 1]) and 0.8 < m["correlation"] < 1
    # the constant predictor: the mean of the training runs' measurements (7.0 D, not 6.7 over all ten)
    assert out["constant"] == pytest.approx(7.0)
    for cs in (out["constant_score"], st["constant_score"]):
        assert cs["within_sigma"] == 2 and cs["mean_abs_error"] == pytest.approx(2.0)  # runs 5 and 10; 12/6 D
        assert math.isnan(cs["correlation"])  # a constant has no trend
    # the constants at the model's level: its mean over the held-out runs (46/6 D) and over the training runs (7.25 D)
    assert st["level_heldout"] == pytest.approx(46 / 6) and st["level_train"] == pytest.approx(7.25)
    lt = st["level_train_score"]  # 7.25 against 9, 3, 8, 4, 8.5, 6.5: within for runs 5 and 10 only
    assert lt["within_sigma"] == 2 and lt["mean_abs_error"] == pytest.approx((1.75 + 4.25 + 0.75 + 3.25 + 1.25 + 0.75) / 6)
    # the training runs' own score: 1 +1.5 (no), 3 +1.0 (no), 6 +0.5 (yes), 8 -2.0 (no)
    assert st["train_score"]["within_sigma"] == 1 and st["train_score"]["mean_abs_error"] == pytest.approx(5.0 / 4)
    # the best any constant does on the six: 4 within (c in 8-8.5 D: runs 2, 5, 9, 10), 12/6 D (c in 6.5-8 D)
    bc = st["best_constant"]
    assert bc["within_sigma"] == 4 and bc["within_sigma_at"] == [[8.0, 8.5]]
    assert bc["mean_abs_error_D"] == pytest.approx(2.0) and bc["mean_abs_error_at"] == [6.5, 8.0]
    assert bc["mean_abs_error_at_max_within_D"] == pytest.approx(2.0)


def test_heldout_leaves_out_missing_conditions_and_picks_the_grid():
    res = {**_results({"run01": 7.5}, points=3333), **_results(MODEL, skip=("run04",))}  # the coarse one first
    out = ot.heldout(res, MEAS)
    m = out["stations"]["saturation + 20 D"]["model"]
    assert m["missing"] == [4] and m["n"] == 5 and m["within_sigma"] == 4
    assert m["mean_abs_error"] == pytest.approx(6.5 / 5)
    assert out["stations"]["saturation + 20 D"]["constant_score"]["n"] == 5  # the constants on the model's runs
    assert out["grids"]["run01"]["points"] == 6667  # the finest grid by default
    m = ot.heldout(res, MEAS, points=3333)["stations"]["saturation + 20 D"]["model"]
    assert [r["run"] for r in m["rows"]] == [2] and m["rows"][0]["error"] == pytest.approx(-1.5)
    # another training split: the constant and the held-out runs follow it
    out = ot.heldout(_results(MODEL), MEAS, train=(1, 4, 6, 8))
    assert out["heldout"] == [2, 3, 5, 7, 9, 10] and out["constant"] == pytest.approx(6.5)


def test_heldout_reads_the_tube_of_the_given_length():
    """Session 8's D/40 runs are in a 0.6 m tube: ``length`` picks them, the 1 m results are left out (and the
    other way round by default); within one length the finest grid is still the one used."""
    short = {k + "_L0.6": {**r, "length": 0.6} for k, r in _results({"run01": 9.5, "run10": 6.0}, points=8000).items()}
    coarse = {k + "_L0.6": {**r, "length": 0.6} for k, r in _results({"run01": 1.0}, points=4000).items()}
    res = {**coarse, **_results(MODEL), **short}
    m = ot.heldout(res, MEAS, length=0.6)["stations"]["saturation + 20 D"]["model"]
    # run 2: 9.5 against 9.0 (+0.5, within 1.0); run 10: 6.0 against 6.5 (-0.5, within 2.0); the rest missing
    assert [r["run"] for r in m["rows"]] == [2, 10] and m["missing"] == [4, 5, 7, 9]
    assert [r["error"] for r in m["rows"]] == pytest.approx([0.5, -0.5]) and m["within_sigma"] == 2
    out = ot.heldout(res, MEAS, length=0.6)
    assert out["length"] == 0.6 and out["grids"]["run01"]["points"] == 8000
    m = ot.heldout(res, MEAS)["stations"]["saturation + 20 D"]["model"]  # the 1 m tube: as without the short runs
    assert m["n"] == 6 and m["within_sigma"] == 4 and m["mean_abs_error"] == pytest.approx(8 / 6)


def test_heldout_gives_no_prediction_without_a_plateau_or_a_whole_window():
    """Session 8's splits: run04 without a plateau (no prediction at "saturation + 20 D", one at 0.25 L), run10 stopped
    at 30 s (no prediction anywhere when the window ends at 36 s; one without ``t_to``, as before).  Held out 2,4,5,7,
    9,10 (train 1,3,6,8): at sat + 20 D rows 2 (-0.5, within 1.0), 5 (+4.0, within 5.0), 7 (+1.5, not), 9 (+0.5,
    within 0.5): 3 within of 4 with a prediction, 3 of 6 counting runs 4 and 10 as misses, mean |error| 6.5/4 D."""
    res = _results(MODEL)
    for r in res.values():
        r["stations"].append({**r["stations"][0], "label": "z = 0.25 L", "spacing_over_D": r["stations"][0]["spacing_over_D"] + 1.0})
        r["t_end"] = 30.0 if r["condition"] == "run10" else 36.0
        r["saturation_found"] = r["condition"] != "run04"
    out = ot.heldout(res, MEAS, t_to=36.0)
    st = out["stations"]["saturation + 20 D"]
    m = st["model"]
    assert [r["run"] for r in m["rows"]] == [2, 5, 7, 9] and m["missing"] == [4, 10]
    assert m["within_sigma"] == 3 and m["n"] == 4 and m["of"] == 6 and m["mean_abs_error"] == pytest.approx(6.5 / 4)
    assert set(st["excluded"]) == {"run04", "run10"} and "saturation_found" in st["excluded"]["run04"]
    assert st["excluded"]["run10"].startswith("stops at t = 30 s")
    assert st["constant_score"]["n"] == 4  # the training mean (7.0 D) on the same four runs: -2.0, +1.0 (within), +3.0, -1.5
    assert st["constant_score"]["within_sigma"] == 1 and st["constant_score"]["mean_abs_error"] == pytest.approx(7.5 / 4)
    q = out["stations"]["z = 0.25 L"]  # the plateau rule is the sat + 20 D station's only: run 4 is predicted here
    assert [r["run"] for r in q["model"]["rows"]] == [2, 4, 5, 7, 9] and set(q["excluded"]) == {"run10"}
    assert q["model"]["rows"][1]["error"] == pytest.approx(2.5)  # 5.5 against 3.0
    m = ot.heldout(res, MEAS)["stations"]["saturation + 20 D"]["model"]  # no t_to: run 10 is predicted (0.0 D)
    assert m["missing"] == [4] and m["within_sigma"] == 4 and m["of"] == 6 and m["mean_abs_error"] == pytest.approx(6.5 / 5)


def test_measure_of_a_run_that_stops_before_the_window_has_no_station():
    case, ds = synthetic(t_end=4.0)
    r = ot.measure(ds, [0.5], t_from=5.0, at_saturation=True)
    assert r["window_empty"] is True and r["saturation_found"] is False and r["stations"] == [] and r["t_end"] == 4.0
    assert ot.no_prediction(r, "saturation + 20 D", 36.0).startswith("stops at t = 4 s")
    # no station, no prediction, whatever t_to; the score's station is still scored: 0 of the six held-out runs
    st = ot.heldout({ot.key_of(r): r}, MEAS)["stations"]["saturation + 20 D"]
    assert st["model"]["n"] == 0 and st["model"]["of"] == 6 and st["model"]["missing"] == [2, 4, 5, 7, 9, 10]
    assert st["excluded"] == {"run01": "stops at t = 4 s, before the measuring window"}
    assert ot.heldout({}, MEAS)["stations"] == {}  # no results at all: nothing to score


def test_grids_puts_one_station_of_every_grid_and_tube_side_by_side(tmp_path, capsys):
    def entry(points, length, lam, z, t_from, extra=()):
        sts = [{"label": "saturation + 20 D", "z": z, "t_from": t_from, "t_to": t_from + 15, "spacing_over_D": lam},
               *({"label": lab, "z": 0.25, "t_from": t_from, "t_to": t_from + 15, "spacing_over_D": 1.0} for lab in extra)]
        return {"condition": "run01", "points": points, "length": length, "dz_over_D": length / points / 3e-3,
                "z_saturation": z - 0.06, "stations": sts}
    a = {"run01_6667": entry(6667, 1.0, 8.07, 0.296, 25.0, ["z = 0.25 L"]), "run01_3333": entry(3333, 1.0, 7.67, 0.262, 25.0)}
    b = {"run06_8000_L0.6": {**entry(8000, 0.6, 7.0, 0.4, 21.0), "condition": "run06"},
         "run01_8000_L0.6": entry(8000, 0.6, 8.5, 0.31, 21.0),
         "run01_4000_L0.6": {**entry(4000, 0.6, 9.9, 0.3, 21.0), "stations": []}}  # no such station: left out
    out = ot.grids({**b, **a})
    assert list(out) == ["run01", "run06"]  # Table 1's order of the conditions
    assert [(q["per_D"], q["length"]) for q in out["run01"]] == [(10, 1.0), (20, 1.0), (40, 0.6)]  # coarse first
    assert [q["spacing_over_D"] for q in out["run01"]] == [7.67, 8.07, 8.5]
    assert out["run01"][2]["z"] == 0.31 and out["run01"][2]["t_from"] == 21.0 and out["run01"][2]["z_saturation"] == pytest.approx(0.25)
    assert [q["spacing_over_D"] for q in ot.grids(a, "z = 0.25 L")["run01"]] == [1.0]
    def printed():
        """What `grids a.json b.json` prints, from the two dicts as they are now."""
        fa, fb = tmp_path / "a.json", tmp_path / "b.json"
        fa.write_text(json.dumps(a))
        fb.write_text(json.dumps(b))
        ot.main(["grids", str(fa), str(fb)])
        return capsys.readouterr().out.splitlines()

    lines = printed()
    assert lines[0] == ("run01 (saturation + 20 D): D/10 1 m, t 25-40 s: z 0.262 m, 7.67 D | D/20 1 m, t 25-40 s: z 0.296 m, "
                        "8.07 D | D/40 0.6 m, t 21-36 s: z 0.310 m, 8.50 D")
    # the two 1 m grids (one window, D/10 and D/20) are a refinement: their differences, no order from two grids
    assert lines[1:3] == ["  1 m, t 25-40 s, spacing_over_D D/10..D/20: per halving of dz +0.400 D",
                          "  1 m, t 25-40 s, z D/10..D/20: per halving of dz +0.034 m"]
    assert lines[3].startswith("run06 (saturation + 20 D): D/40 0.6 m") and len(lines) == 4
    # a plateau moved by `measure --plateau` is shown (the default, the tube's lower half, is not)
    b["run01_8000_L0.6"]["plateau_z"] = [0.45, 0.55]
    a["run01_3333"]["plateau_z"] = [0.5, 1.0]
    lines = printed()
    assert lines[0] == ("run01 (saturation + 20 D): D/10 1 m, t 25-40 s: z 0.262 m, 7.67 D | D/20 1 m, t 25-40 s: z 0.296 m, "
                        "8.07 D | D/40 0.6 m, t 21-36 s, plateau 0.45-0.55 m: z 0.310 m, 8.50 D")
    # a third grid of the same tube and window: an order and a limit (differences +0.40 and +0.20 D: order 1)
    a["run01_13333"] = entry(13333, 1.0, 8.27, 0.31, 25.0)
    lines = printed()
    assert lines[1] == ("  1 m, t 25-40 s, spacing_over_D D/10..D/40: per halving of dz +0.400, +0.200 D; observed order 1.00, "
                        "extrapolated 8.470 D")


def test_heldout_says_why_a_station_without_a_spacing_gives_no_prediction():
    """A station whose window never holds two plugs (session 9's split 3,5,8,9 at runs 1/2: one 22 D plug per
    40 D window) has spacing nan: its runs are missing, and ``excluded`` says why."""
    res = _results(MODEL)
    for r in res.values():
        r["stations"][0]["profiles"] = 301
        if r["condition"] == "run01":
            r["stations"][0]["spacing_over_D"] = math.nan
    st = ot.heldout(res, MEAS)["stations"]["saturation + 20 D"]
    assert st["model"]["missing"] == [2] and st["excluded"] == {
        "run01": "no plug spacing at the station (no two plugs in any profile of its 301 within its window)"}


def test_heldout_prints_no_nan_when_no_training_run_was_measured(tmp_path, capsys):
    """Session 9's split runs cover only the held-out conditions: no training-level constant, said in words."""
    res = _results(MODEL, skip=("run01", "run03", "run06", "run08"))
    f = tmp_path / "r.json"
    f.write_text(json.dumps(res))
    ot.main(["heldout", str(f)])
    out = capsys.readouterr().out
    assert "no training run measured; windows (s)" in out and "nan" not in out.lower()
    ot.main(["heldout", str(f), "--train", "1,2,3,6,7,8,9,10"])  # two held-out runs (4, 5): no r
    out = capsys.readouterr().out
    assert "correlation with the measured n/a" in out and "nan" not in out.lower()


def test_heldout_without_any_prediction_prints_the_misses_not_nan(tmp_path, capsys):
    """A split whose every run stops before the window (session 8's 1,5,7,8): the station's line says so and counts
    the six held-out runs as misses; no "nan" anywhere in what is printed."""
    case, ds = synthetic(t_end=4.0)
    r = ot.measure(ds, [0.5], t_from=5.0, at_saturation=True)
    f = tmp_path / "r.json"
    f.write_text(json.dumps({ot.key_of(r): r}))
    ot.main(["heldout", str(f)])
    out = capsys.readouterr().out
    assert "nan" not in out.lower()
    assert "saturation + 20 D: no prediction at any held-out run; 0 of 6 within +-sigma" in out
    assert "no prediction from run01: stops at t = 4 s, before the measuring window" in out


def test_heldout_of_the_shipped_d40_results_gives_the_score_docs_quote():
    """docs/plugs.md (session 8) and the README quote `heldout --length 0.6` on the shipped D/40 results (0.6 m
    tube, t = 21-36 s, run 4's conditions missing) and `grids` on them with the D/10 and D/20 ones."""
    res = json.loads((ot.ROOT / "benchmarks" / "results" / "open_tube_table1_d40.json").read_text())
    assert ot.heldout(res, ot.table1())["grids"] == {}  # nothing in the 1 m tube
    out = ot.heldout(res, ot.table1(), length=0.6)
    assert set(out["grids"]) == set(ot.CONDITIONS) - {"run04"} and {g["points"] for g in out["grids"].values()} == {8000}
    st = out["stations"]["saturation + 20 D"]
    m = st["model"]
    assert m["missing"] == [4] and m["within_sigma"] == 3 and m["n"] == 5
    assert round(m["mean_abs_error"], 2) == 1.44 and round(m["correlation"], 2) == 0.19
    assert [round(r["error"], 2) for r in m["rows"]] == [-0.46, 0.83, 3.98, -1.53, 0.41]
    assert st["level_heldout_score"]["within_sigma"] == 4 and round(st["level_heldout"], 2) == 7.89
    assert round(st["level_heldout_score"]["mean_abs_error"], 2) == 1.46 and round(st["constant_score"]["mean_abs_error"], 2) == 1.67
    assert {(w["t_from"], w["t_to"]) for w in st["where"].values()} == {(21.0, 36.0)}
    # the sensitivity docs quote: the plateau over 0.45-0.55 m (D/40), a 0.6 m tube's range on the D/20 1 m files
    chk = json.loads((ot.ROOT / "benchmarks" / "results" / "open_tube_table1_plateau_checks.json").read_text())
    m = ot.heldout(chk, ot.table1(), length=0.6)["stations"]["saturation + 20 D"]["model"]
    assert m["within_sigma"] == 4 and m["n"] == 5 and round(m["mean_abs_error"], 2) == 1.50 and round(m["rows"][3]["error"], 2) == -1.48
    assert {r["plateau_z"][0] for r in chk.values()} == {0.45, 0.3}
    m = ot.heldout(chk, ot.table1())["stations"]["saturation + 20 D"]["model"]
    assert m["within_sigma"] == 3 and m["n"] == 6 and round(m["mean_abs_error"], 2) == 2.01
    same = json.loads((ot.ROOT / "benchmarks" / "results" / "open_tube_table1_t21_36.json").read_text())
    g = ot.grids({**same, **res})
    assert [(q["per_D"], round(q["spacing_over_D"], 2)) for q in g["run06"]] == [(10, 6.8), (20, 7.35), (40, 7.98)]
    assert [q["length"] for q in g["run08"]] == [1.0, 0.6] and all(q["t_from"] == 21.0 for v in g.values() for q in v)


def test_heldout_of_the_d40_results_with_run_4_gives_the_score_docs_quote():
    """Session 9: session 8's D/40 0.6 m results with run 4's conditions added (its stopped run resumed to 36 s):
    all six held-out runs scored, 3 of 6 within +-sigma, 2.23 D, r = -0.26 (docs/plugs.md, README)."""
    res = json.loads((ot.ROOT / "benchmarks" / "results" / "open_tube_table1_d40_with_run04.json").read_text())
    old = json.loads((ot.ROOT / "benchmarks" / "results" / "open_tube_table1_d40.json").read_text())
    assert {k: v for k, v in res.items() if k in old} == old  # session 8's records unchanged
    out = ot.heldout(res, ot.table1(), length=0.6, t_to=36.0)
    assert set(out["grids"]) == set(ot.CONDITIONS)
    st = out["stations"]["saturation + 20 D"]
    m = st["model"]
    assert m["missing"] == [] and m["n"] == 6 and m["within_sigma"] == 3
    assert round(m["mean_abs_error"], 2) == 2.23 and round(m["correlation"], 2) == -0.26
    assert [round(r["error"], 2) for r in m["rows"]] == [-0.46, 6.16, 0.83, 3.98, -1.53, 0.41]
    assert st["level_heldout_score"]["within_sigma"] == 4 and round(st["level_heldout_score"]["mean_abs_error"], 2) == 2.02


def test_heldout_of_the_d10_results_with_run_4_gives_the_score_docs_quote():
    """Session 9: session 6/7's D/10 1 m results with run 4's conditions run to 40 s under the stall guard (session
    6 had stopped it by hand at 12.25 s): 3 of 5 scorable within +-sigma (run 9's condition reaches c_max on
    D/10), 1.65 D, r = +0.95."""
    res = json.loads((ot.ROOT / "benchmarks" / "results" / "open_tube_table1_d10_with_run04.json").read_text())
    old = json.loads((ot.ROOT / "benchmarks" / "results" / "open_tube_table1.json").read_text())
    assert {k: v for k, v in res.items() if k in old} == old
    r4 = res["run04_3333"]
    assert r4["t_end"] == 40.0 and r4["points"] == 3333 and round(r4["stations"][-1]["spacing_over_D"], 2) == 6.5
    m = ot.heldout(res, ot.table1())["stations"]["saturation + 20 D"]["model"]
    assert m["missing"] == [9] and m["n"] == 5 and m["within_sigma"] == 3
    assert round(m["mean_abs_error"], 2) == 1.65 and round(m["correlation"], 2) == 0.95
    assert round(m["rows"][1]["error"], 2) == 3.4


def test_heldout_of_the_d40_1m_results_gives_the_score_docs_quote():
    """Session 9's declared score in the experiments' 1 m tube on D/40 (t = 21-36 s, sat + 20 D, train 1,3,6,8): 4 of 6
    within +-sigma, 2.32 D, r = -0.09; a constant at the model's held-out level gets 4 of 6 at 2.06 D."""
    res = json.loads((ot.ROOT / "benchmarks" / "results" / "open_tube_table1_d40_1m.json").read_text())
    out = ot.heldout(res, ot.table1(), t_to=36.0)
    assert {g["points"] for g in out["grids"].values()} == {13333} and {"run01", "run04", "run05", "run06", "run08", "run10"} <= set(out["grids"])
    st = out["stations"]["saturation + 20 D"]
    m = st["model"]
    assert m["missing"] == [] and m["n"] == 6 and m["within_sigma"] == 4
    assert round(m["mean_abs_error"], 2) == 2.32 and round(m["correlation"], 2) == -0.09
    assert [round(r["error"], 2) for r in m["rows"]] == [0.1, 6.1, 1.22, 4.12, -1.34, 1.04]
    assert st["level_heldout_score"]["within_sigma"] == 4 and round(st["level_heldout_score"]["mean_abs_error"], 2) == 2.06
    assert st["constant_score"]["within_sigma"] == 2 and round(st["constant_score"]["mean_abs_error"], 2) == 2.02
    assert {(w["t_from"], w["t_to"]) for w in st["where"].values()} == {(21.0, 36.0)}


def test_heldout_of_the_shipped_d20_results_gives_the_score_docs_quote():
    """docs/plugs.md (session 7) and the README quote `heldout` on the shipped D/20 results."""
    res = json.loads((ot.ROOT / "benchmarks" / "results" / "open_tube_table1_d20.json").read_text())
    out = ot.heldout(res, ot.table1())
    assert set(out["grids"]) == set(ot.CONDITIONS) and {g["points"] for g in out["grids"].values()} == {6667}
    st = out["stations"]["saturation + 20 D"]
    m = st["model"]
    assert m["within_sigma"] == 3 and m["n"] == 6 and round(m["mean_abs_error"], 2) == 1.91 and round(m["correlation"], 2) == -0.10
    assert out["constant_score"]["within_sigma"] == 2 and round(out["constant_score"]["mean_abs_error"], 2) == 2.02
    assert st["level_heldout_score"]["within_sigma"] == 4 and round(st["level_heldout"], 2) == 7.61
    assert {(w["t_from"], w["t_to"]) for w in st["where"].values()} == {(25.0, 40.0)}


def test_refinement_recovers_an_exact_order_and_limit():
    """v_h = 3 + 2 h^2 on h = 0.4, 0.2, 0.1: order 2, limit 3; on h^1 with four grids the last three decide."""
    r = ot.refinement([3 + 2 * h**2 for h in (0.4, 0.2, 0.1)])
    assert r["differences"] == pytest.approx([-0.24, -0.06])
    assert r["order"] == pytest.approx(2.0) and r["converging"] and r["extrapolated"] == pytest.approx(3.0)
    r = ot.refinement([5 - h for h in (0.8, 0.4, 0.2, 0.1)])
    assert r["order"] == pytest.approx(1.0) and r["extrapolated"] == pytest.approx(5.0)
    r = ot.refinement([1.0, 2.0, 4.0])  # the differences grow: order -1, no limit
    assert r["order"] == pytest.approx(-1.0) and not r["converging"] and math.isnan(r["extrapolated"])
    r = ot.refinement([6.49, 8.70, 9.20, 9.70])  # differences that hardly shrink: an order near 0, no limit quoted
    assert r["order"] == pytest.approx(0.0, abs=1e-9) and not r["converging"] and math.isnan(r["extrapolated"])
    r = ot.refinement([1.0, 2.0, 1.5])  # a change of sign: no order
    assert math.isnan(r["order"]) and not r["converging"]
    r = ot.refinement([1.0, 2.0])
    assert r["differences"] == [1.0] and math.isnan(r["order"])


def test_grids_does_not_refine_the_z_of_a_fixed_station(tmp_path, capsys):
    """A fixed station's z is the nearest cell centre of each grid (differences under a coarse cell): only its
    spacing is refined; a station that moves (sat + 20 D) gets a z line too."""
    def entry(points, z_fixed, z_sat, lam):
        sts = [{"label": "z = 0.25 L", "z": z_fixed, "t_from": 21.0, "t_to": 36.0, "spacing_over_D": lam},
               {"label": "saturation + 20 D", "z": z_sat, "t_from": 21.0, "t_to": 36.0, "spacing_over_D": lam}]
        return {"condition": "run04", "points": points, "length": 1.0, "dz_over_D": 1.0 / points / 3e-3, "stations": sts}
    f = tmp_path / "g.json"
    f.write_text(json.dumps({"a": entry(3333, 0.24995, 0.285, 6.0), "b": entry(6667, 0.25002, 0.304, 7.0)}))
    ot.main(["grids", str(f), "--label", "z = 0.25 L"])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and "spacing_over_D D/10..D/20: per halving of dz +1.000 D" in lines[1]
    ot.main(["grids", str(f)])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and lines[2] == "  1 m, t 21-36 s, z D/10..D/20: per halving of dz +0.019 m"


def test_stations_measure_the_front_widths_and_the_bubbles_and_plugs_c(tmp_path, capsys):
    """The synthetic train's fronts, c = 0.6 + 0.02 tanh(8 (cos phi - cos phi_0)): the 10-90 % levels of the local
    jump (0.6 + 0.02 tanh(-4) .. 0.62) lie where cos phi = atanh(level)/8 + cos phi_0, so the exact width is
    |phi_10 - phi_90| LAM/(2 pi) = 1.53 mm, rises and falls alike; on 0.1 mm cells (15 cells a front) the
    straight-line crossings are within 1 % of it.  ``grids`` prints them next to the spacing."""
    case, ds = synthetic(points=10000, t_end=3.0, dt=0.05)
    lo, hi, c0 = math.tanh(-4.0), math.tanh(12.0), math.cos(math.pi * PLUG / LAM)
    phi = [math.acos(math.atanh(lo + f * (hi - lo)) / 8 + c0) for f in (0.1, 0.9)]
    exact = abs(phi[0] - phi[1]) * LAM / (2 * math.pi)
    s = ot.measure(ds, [0.5], t_from=1.0)["stations"][0]
    dz = case.length / 10000
    for kind in ("rise", "fall"):
        assert s[f"front_width_{kind}"] == pytest.approx(exact, rel=0.01)
        assert s[f"front_width_{kind}_cells"] == pytest.approx(exact / dz, rel=0.01)
        # 41 profiles of the 40 D (4 plug) window: the fronts of the plugs and bubbles its edges cut are left out
        assert 41 * 2 <= s[f"n_fronts_{kind}"] <= 41 * 3
    assert s["front_width_cells"] == min(s["front_width_rise_cells"], s["front_width_fall_cells"])
    assert s["bubble_min_c"] == pytest.approx(0.6 + 0.02 * lo, abs=1e-5) and s["plug_max_c"] == pytest.approx(0.62, abs=1e-6)
    r = {"run01_10000": {"condition": "run01", "points": 10000, "length": 1.0, "dz_over_D": dz / case.D,
                         "stations": [{**s, "label": "saturation + 20 D"}]}}
    q = ot.grids(r)["run01"][0]
    assert q["front_width_cells"] == s["front_width_cells"] and q["bubble_min_c"] == s["bubble_min_c"]
    f = tmp_path / "g.json"
    f.write_text(json.dumps(r))
    ot.main(["grids", str(f)])
    assert capsys.readouterr().out.splitlines()[0] == (
        f"run01 (saturation + 20 D): D/30 1 m, t 1-3 s: z {s['z']:.3f} m, {s['spacing_over_D']:.2f} D, "
        f"falls 15.31 cells = 1531 um, c 0.580-0.620")
