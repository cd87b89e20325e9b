"""Calibration of the plug-train closure: file checks, recovery of known constants, JSON schema."""

import json
import math

import numpy as np
import pytest

from granpde import CaseError
from granpde.analysis import calibrate as cal
from granpde.analysis import regime
from granpde.case import NoBasicState
from granpde.cli import main

from .conftest import CASES, ROOT

BASE = CASES / "table1" / "run01.toml"

# (run, d_min, d_max um, W g/s): three conditions of Table 1 and one more
CONDITIONS = [(1, 212, 300, 0.52), (2, 212, 300, 0.67), (3, 106, 212, 0.60), (4, 106, 212, 0.80)]


def _synthetic(tmp_path, truth: dict, free: str, extra: str = "") -> cal.Calibration:
    """A data file whose 'measured' lambda/D are the model's own at ``truth``, and its calibration file."""
    base = cal.load_calibration(_write_calib(tmp_path, free, "table1.csv", extra))
    lines = ["run,d_min_um,d_max_um,W_g_per_s,lambda_over_D,sigma_lambda_over_D"]
    for run, lo, hi, W in CONDITIONS:
        r = cal.Run(run, 0.5e-6 * (lo + hi), 1e-3 * W, 0.0, 1.0)
        lam = regime.fastest(base.case_for(r, truth), base.kD)["lambda_over_D"]
        lines.append(f"{run},{lo},{hi},{W},{lam!r},1.0")
    (tmp_path / "synthetic.csv").write_text("\n".join(lines) + "\n")
    return cal.load_calibration(_write_calib(tmp_path, free, "synthetic.csv", extra))


def _write_calib(tmp_path, free: str, data: str, extra: str = ""):
    if data == "table1.csv":
        (tmp_path / data).write_text((ROOT / "data" / "table1.csv").read_text())
    path = tmp_path / "calib.toml"
    path.write_text(
        f'base_case = "{BASE.as_posix()}"\ndata = "{data}"\ngrid_points = 3\nstarts = 1\n'
        f'max_evaluations = 60\ncelerity_min = -100.0\n{extra}\n{free}'
    )
    return path


FIXED = '[fixed]\n"physics.granular_pressure" = 0.2\n'
ETA = '[free."physics.grain_viscosity"]\nmin = 2.0\nmax = 200.0\nscale = "log"\n'
N = '[free."physics.wall_exponent"]\nmin = 3.0\nmax = 12.0\nscale = "linear"\n'


def test_recovers_one_constant(tmp_path):
    """eta that generated synthetic wavelengths is found again from three runs."""
    truth = {"physics.grain_viscosity": 17.0}
    calib = _synthetic(tmp_path, truth, ETA, FIXED + '"physics.wall_exponent" = 6.0\n')
    res = cal.fit(calib, [1, 3, 4])
    assert all(math.isfinite(r["measured"]) for r in res["train_fit"])
    assert res["params"]["physics.grain_viscosity"] == pytest.approx(17.0, rel=2e-3)
    assert all(abs(r["error_D"]) < 1e-2 for r in res["train_fit"])
    # the held-out run is predicted exactly too (same model)
    out = cal.predict(calib, res["params"], [calib.run(2)])[0]
    assert abs(out["error_D"]) < 1e-2 and out["within_sigma"]


@pytest.mark.slow
def test_recovers_two_constants(tmp_path):
    truth = {"physics.grain_viscosity": 17.0, "physics.wall_exponent": 7.5}
    calib = _synthetic(tmp_path, truth, ETA + N, FIXED)
    res = cal.fit(calib, [1, 2, 3, 4])
    assert res["loss"] < 1e-4
    assert res["params"]["physics.grain_viscosity"] == pytest.approx(17.0, rel=2e-2)
    assert res["params"]["physics.wall_exponent"] == pytest.approx(7.5, rel=2e-2)


@pytest.mark.slow
def test_celerity_bound_is_enforced(tmp_path):
    """With celerity/v_0 >= 0 required, the fit leaves the wall exponents whose waves move up."""
    path = _write_calib(tmp_path, N, "table1.csv", '[fixed]\n"physics.grain_viscosity" = 20.0\n"physics.granular_pressure" = 0.2\n')
    text = path.read_text().replace("celerity_min = -100.0", "celerity_min = 0.0")
    path.write_text(text)
    calib = cal.load_calibration(path)
    res = cal.fit(calib, [1, 8])
    assert res["constraint_satisfied"]
    assert all(r["celerity_over_v0"] >= 0 for r in res["train_fit"])


def test_constant_predictor_of_the_issue():
    """The mean of runs 1, 3, 6, 8 predicts 2 of the other 6 within sigma, mean |error| 2.02 D."""
    calib = cal.load_calibration(CASES / "calibration" / "table1.toml")
    cp = cal.constant_predictor(calib, [1, 3, 6, 8], [2, 4, 5, 7, 9, 10])
    assert cp["lambda_over_D"] == pytest.approx((7.1 + 4.5 + 4.9 + 10.9) / 4)
    assert cp["within_sigma"] == 2
    assert cp["mean_abs_error_D"] == pytest.approx(12.1 / 6)


def test_constant_bounds_exact_answers():
    """The median's mean absolute deviation and the deepest overlap of the +-sigma intervals, by hand."""
    b = cal.constant_bounds([1.0, 2.0, 3.0], [0.0, 0.0, 0.0])
    assert b["mean_abs_error_D"] == pytest.approx(2 / 3) and b["mean_abs_error_at"] == [2.0, 2.0]
    assert b["within_sigma"] == 1 and b["within_sigma_at"] == [[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]
    b = cal.constant_bounds([0.0, 10.0, 1.0, 2.0], [0.5, 0.5, 1.0, 0.5])  # even n: flat between 1 and 2
    assert b["mean_abs_error_at"] == [1.0, 2.0] and b["mean_abs_error_D"] == pytest.approx(11 / 4)
    assert b["within_sigma"] == 2 and b["within_sigma_at"] == [[0.0, 0.5], [1.5, 2.0]]
    assert b["mean_abs_error_at_max_within_D"] == pytest.approx(11 / 4)
    # the count's best region away from the median: the error there is worse than the least
    b = cal.constant_bounds([0.0, 0.2, 5.0, 7.0, 9.0], [0.3, 0.3, 0.1, 0.1, 0.1])
    assert b["within_sigma"] == 2 and b["within_sigma_at"] == [pytest.approx([-0.1, 0.3])]
    assert b["mean_abs_error_D"] == pytest.approx((5 + 4.8 + 2 + 4) / 5)
    assert b["mean_abs_error_at_max_within_D"] == pytest.approx((0.3 + 0.1 + 4.7 + 6.7 + 8.7) / 5)  # at 0.3
    with pytest.raises(ValueError):
        cal.constant_bounds([], [])


def test_constant_bounds_against_a_dense_search():
    """No constant on a fine grid does better than the bounds, and the bounds are reached."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        m, s = rng.uniform(2, 12, 7).round(1), rng.uniform(0.2, 3, 7).round(1)
        b = cal.constant_bounds(m, s)
        c = np.linspace(0, 14, 140001)  # 1e-4 apart: the data's ends (0.1 apart) lie on it
        err = np.abs(c[:, None] - m).mean(axis=1)
        count = (np.abs(c[:, None] - m) <= s + 1e-9).sum(axis=1)
        assert err.min() >= b["mean_abs_error_D"] - 1e-12 and err.min() == pytest.approx(b["mean_abs_error_D"], abs=1e-3)
        assert count.max() == b["within_sigma"]
        assert err[count == count.max()].min() == pytest.approx(b["mean_abs_error_at_max_within_D"], abs=1e-3)


def test_best_constant_of_the_issue():
    """Held out of 1, 3, 6, 8: a constant puts at most 4 of 6 within sigma (c in 7.6-8.5 D) and cannot get
    under 2.02 D, the issue's target of < 2.0 D needs the measured trend."""
    b = cal.constant_bounds([8.9, 3.1, 8.3, 4.0, 8.5, 6.5], [1.3, 0.8, 5.2, 1.2, 1.5, 2.0])
    assert b["within_sigma"] == 4 and b["within_sigma_at"] == [[pytest.approx(7.6), 8.5]]
    assert b["mean_abs_error_D"] == pytest.approx(12.1 / 6) and b["mean_abs_error_at"] == [6.5, 8.3]
    assert b["mean_abs_error_at_max_within_D"] == pytest.approx(12.1 / 6)


def test_repeat_scatter_of_table1():
    """Runs 1/2, 6/7, 8/9 repeat a condition: differences 1.8, 0.9, 2.4 D, pooled s^2 = (1.8^2 + 0.9^2 + 2.4^2)/6."""
    calib = cal.load_calibration(CASES / "calibration" / "table1.toml")
    rp = cal.repeat_scatter(calib.runs)
    assert rp["groups"] == [[1, 2], [6, 7], [8, 9]] and rp["dof"] == 3
    assert rp["scatter_D"] == pytest.approx(math.sqrt((1.8**2 + 0.9**2 + 2.4**2) / 6))
    assert rp["mean_abs_error_D"] == pytest.approx(rp["scatter_D"] * math.sqrt(2 / math.pi))
    three = [cal.Run(1, 1e-4, 1e-3, 1.0, 0.1), cal.Run(2, 1e-4, 1e-3, 2.0, 0.1), cal.Run(3, 1e-4, 1e-3, 6.0, 0.1),
             cal.Run(4, 2e-4, 1e-3, 5.0, 0.1)]
    rp = cal.repeat_scatter(three)  # (1, 2, 6): mean 3, squares 4 + 1 + 9 over 2 dof
    assert rp["groups"] == [[1, 2, 3]] and rp["dof"] == 2 and rp["scatter_D"] == pytest.approx(math.sqrt(7))
    assert math.isnan(cal.repeat_scatter(three[2:])["scatter_D"])


def _runs(values):
    """Runs at conditions (d, W) from {condition index: [lambda/D, ...]}."""
    out, n = [], 0
    for c, xs in values.items():
        for x in xs:
            n += 1
            out.append(cal.Run(n, 1e-4, 1e-3 * (c + 1), x, 0.1))
    return out


def test_condition_effect_exact_answer():
    """Groups (1, 3) and (5, 7): MS_between 16 (1 dof), MS_within 2 (2 dof), F = 8; F(1, 2) is t_2 squared, so
    p = P(|t_2| > sqrt 8) = 1 - sqrt(8/10)."""
    ce = cal.condition_effect(_runs({0: [1.0, 3.0], 1: [5.0, 7.0]}))
    assert ce["F"] == pytest.approx(8.0, rel=1e-14) and ce["dof"] == [1, 2]
    assert ce["p_value"] == pytest.approx(1 - math.sqrt(0.8), rel=1e-10)
    assert math.isnan(cal.condition_effect(_runs({0: [1.0], 1: [2.0]}))["F"])  # no repeats: no scatter to compare


def test_condition_effect_of_exact_repeats():
    """Repeats that agree exactly: conditions that differ are an effect beyond any doubt (F = inf, p = 0),
    conditions that agree too no question at all (nan)."""
    ce = cal.condition_effect(_runs({0: [1.0, 1.0], 1: [2.0, 2.0], 2: [5.0]}))
    assert ce["F"] == math.inf and ce["p_value"] == 0.0 and ce["dof"] == [2, 2]
    assert math.isnan(cal.condition_effect(_runs({0: [3.0, 3.0], 1: [3.0]}))["p_value"])


def test_condition_effect_of_table1():
    """Seven conditions, ten runs: F = (51.9/6)/(4.905/3) (hand sums), p about 0.10, not significant at 5 %."""
    ce = cal.condition_effect(cal.load_calibration(CASES / "calibration" / "table1.toml").runs)
    means = {8.3: 1, 8.0: 2, 4.5: 1, 3.1: 1, 4.45: 2, 6.5: 1, 9.7: 2}
    grand = 66.7 / 10
    between = sum(n * (m - grand) ** 2 for m, n in means.items())
    assert ce["dof"] == [6, 3] and ce["F"] == pytest.approx((between / 6) / ((1.8**2 + 0.9**2 + 2.4**2) / 2 / 3), rel=1e-12)
    assert 0.09 < ce["p_value"] < 0.11


def test_exact_model_odds_count_is_poisson_binomial():
    """The exact count distribution against enumeration of the 2^4 outcomes; a loose error target makes the joint
    Monte Carlo probability the count's (to its sampling error)."""
    import itertools

    sigma, s = [0.5, 1.0, 2.0, 0.2], 1.1
    p = [math.erf(x / (s * math.sqrt(2))) for x in sigma]
    for want in range(5):
        brute = sum(math.prod(pi if hit else 1 - pi for pi, hit in zip(p, outcome))
                    for outcome in itertools.product([0, 1], repeat=4) if sum(outcome) >= want)
        o = cal.exact_model_odds(sigma, s, want, 1e9, draws=40_000)
        assert o["p_within"] == pytest.approx(brute, abs=1e-14)
        assert o["p_error"] == 1.0 and abs(o["p_both"] - brute) < 5 * math.sqrt(brute * (1 - brute) / 40_000) + 1e-12
    assert cal.exact_model_odds(sigma, s, 0, 1e9)["expected_within"] == pytest.approx(sum(p))
    # the mean |error| of n normal errors: E = s sqrt(2/pi); a target far below it is almost never met
    assert cal.exact_model_odds(sigma, s, 0, 0.1 * s)["p_error"] < 1e-3
    exact = cal.exact_model_odds(sigma, 0.0, 4, 2.0)
    assert exact["p_both"] == 1.0 and exact["p_within"] == 1.0


def test_calibrate_reports_what_the_data_allow():
    """The report carries the ANOVA and the exact model's odds at the pooled scatter and its 95 % bound
    (s sqrt(3/chi2_0.05,3), chi2_0.05,3 = 0.3518)."""
    calib = cal.load_calibration(CASES / "calibration" / "table1.toml")
    rp = cal.repeat_scatter(calib.runs)
    em = cal.exact_model([1.3, 0.8, 5.2, 1.2, 1.5, 2.0], rp)
    assert em["targets"] == {"within_sigma": 4, "mean_abs_error_D": 2.0}
    assert em["scatter_upper95_D"] == pytest.approx(rp["scatter_D"] * math.sqrt(3 / 0.351846), rel=1e-5)
    assert 0.7 < em["odds"]["p_both"] < 0.95 and em["odds_upper95"]["p_both"] < 0.2
    assert em["odds"]["p_both"] <= em["odds"]["p_within"] + 5 * math.sqrt(0.25 / 200_000)  # both within the count's (MC error)


@pytest.mark.parametrize(
    "text,key",
    [
        ('bogus = 1\n', "bogus"),
        ('objective = "l3"\n', "objective"),
        ('[free."physics.nope"]\nmin = 1.0\nmax = 2.0\n', "physics.nope"),
        ('[free."physics.grain_viscosity"]\nmin = 5.0\nmax = 2.0\n', "free.physics.grain_viscosity"),
        ('[free."closure.model"]\nmin = 1.0\nmax = 2.0\n', "free.closure.model"),
        ('celerity_at = "some"\n', "celerity_at"),
    ],
)
def test_bad_calibration_file(tmp_path, text, key):
    (tmp_path / "table1.csv").write_text((ROOT / "data" / "table1.csv").read_text())
    path = tmp_path / "c.toml"
    path.write_text(f'base_case = "{BASE.as_posix()}"\ndata = "table1.csv"\n{text}' + ("" if "free" in text else ETA))
    with pytest.raises(CaseError, match=key.replace(".", r"\.")):
        cal.load_calibration(path)


def test_cli_json_schema(tmp_path, capsys):
    """``granpde calibrate --json``: one object with the keys the issue lists (small fit)."""
    _write_calib(tmp_path, ETA, "table1.csv", '[fixed]\n"physics.wall_exponent" = 4.0\n"physics.granular_pressure" = 0.2\n')
    assert main(["calibrate", str(tmp_path / "calib.toml"), "--train", "1,3,6,8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("params", "train", "predictions", "within_sigma", "n_heldout", "mean_abs_error_D", "constant_predictor"):
        assert key in out
    assert out["train"] == [1, 3, 6, 8] and out["n_heldout"] == 6
    assert [p["run"] for p in out["predictions"]] == [2, 4, 5, 7, 9, 10]
    for p in out["predictions"]:
        assert set(p) >= {"run", "lambda_over_D", "measured", "sigma", "celerity_over_v0"}
        assert p["within_sigma"] == (abs(p["lambda_over_D"] - p["measured"]) <= p["sigma"])
    errs = [abs(p["lambda_over_D"] - p["measured"]) for p in out["predictions"]]
    assert out["mean_abs_error_D"] == pytest.approx(sum(errs) / 6)
    assert out["within_sigma"] == sum(p["within_sigma"] for p in out["predictions"])
    assert set(out["params"]) == {"physics.grain_viscosity"}
    assert math.isfinite(out["params"]["physics.grain_viscosity"])


@pytest.mark.parametrize("train", ["1,99", "1,1", "a,b", "1,2,3,4,5,6,7,8,9,10"])
def test_cli_bad_train(train, capsys):
    assert main(["calibrate", str(CASES / "calibration" / "table1.toml"), "--train", train]) == 2
    err = capsys.readouterr().err
    assert "--train" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("path", sorted((CASES / "calibration").glob("table1*.toml")), ids=lambda p: p.stem)
def test_shipped_calibration_files_load(path):
    """Every shipped calibration file is valid: its fixed laws and free keys pass the parameter table."""
    calib = cal.load_calibration(path)
    assert calib.free and calib.runs
    case = calib.case_for(calib.runs[0], {f.key: f.low for f in calib.free})
    assert case.closure.model == "plug_train"


LAG = '[free."physics.air_lag"]\nmin = 0.0\nmax = 1.0\nscale = "linear"\n'


def test_recovers_the_air_lag_past_constants_without_a_basic_state(tmp_path):
    """The air lag that generated synthetic wavelengths is found again, although the free range
    reaches lags whose counterflow would lift the grains at run 4 (159 um, 0.8 g/s: xi >= 0.676):
    there the runs are refused (no wave, named) instead of stopping the fit."""
    truth = {"physics.air_lag": 0.3}
    fixed = FIXED + '"physics.wall_exponent" = 6.0\n"physics.grain_viscosity" = 20.0\n'
    calib = _synthetic(tmp_path, truth, LAG, fixed)
    res = cal.fit(calib, [1, 3, 4])
    assert res["params"]["physics.air_lag"] == pytest.approx(0.3, rel=2e-3)
    assert all(abs(r["error_D"]) < 1e-2 for r in res["train_fit"])
    rows = cal.predict(calib, {"physics.air_lag": 1.0}, [calib.run(1), calib.run(4)])
    assert "refused" not in rows[0] and math.isfinite(rows[0]["lambda_over_D"])
    assert math.isnan(rows[1]["lambda_over_D"]) and not rows[1]["within_sigma"]
    assert rows[1]["refused"].startswith("physics.air_lag: xi = 1 would carry phi")


def test_only_a_missing_basic_state_is_counted_as_no_wave(tmp_path):
    """A lag that lifts the grains is a run without a wave; a wrong combination of keys (here the air's
    share given twice, by physics.air_weight_share and by the free physics.air_lag) still stops the fit."""
    fixed = '[fixed]\n"physics.air_weight_share" = 0.5\n'
    calib = cal.load_calibration(_write_calib(tmp_path, LAG, "table1.csv", fixed))
    with pytest.raises(CaseError, match="physics.air_weight_share: physics.air_lag sets phi") as err:
        cal.predict(calib, {"physics.air_lag": 0.3}, [calib.run(1)])
    assert not isinstance(err.value, NoBasicState)
    with pytest.raises(CaseError, match="physics.air_weight_share: physics.air_lag sets phi"):
        cal.fit(calib, [1, 3])
