"""The benchmark's own arithmetic and its report run on small inputs (the measurements live in benchmarks/)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import report  # noqa: E402
import work_precision as wp  # noqa: E402


def test_time_at_target_interpolates_log_log():
    runs = [{"ok": True, "wall": 1.0, "error": 1e-4}, {"ok": True, "wall": 4.0, "error": 1e-8},
            {"ok": False, "wall": 0.1, "error": 1e-12}]
    # log-linear between (1, 1e-4) and (4, 1e-8): 1e-6 is half-way in log error
    assert wp.time_at_target(runs, 1e-6) == pytest.approx(2.0)
    assert wp.time_at_target(runs, 1e-9) is None
    assert wp.time_at_target(runs, 1e-3) == pytest.approx(1.0)


def test_rel_error_is_on_the_perturbation():
    case = wp.load_case(ROOT / "cases" / "plug_train.toml", {"domain.points": 16})
    u0 = wp.GranularFlowPDE(case).uniform_state()
    u = u0.copy()
    u[2] += 1e-3
    ref = u0.copy()
    ref[2] += 2e-3
    assert wp.rel_error(case, u, ref) == pytest.approx(0.5)


def test_solve_from_a_given_state_with_rodas4():
    case = wp.load_case(ROOT / "cases" / "plug_train.toml",
                        {"domain.points": 32, "output.t_end": 0.01, "output.interval": 0.01})
    model = wp.GranularFlowPDE(case)
    u = model.initial_data()
    u[2] *= 1.01
    rec = wp.solve(case, "rodas4", initial=u, rtol=1e-6, atol=1e-9)
    assert rec["ok"] and rec["steps"] > 0 and math.isfinite(rec["wall"])
    # the run started from the given state: grain mass is that state's, not the case's
    assert np.mean(rec["u"][2]) == pytest.approx(np.mean(u[2]), rel=1e-12)


def test_report_of_the_shipped_results(capsys):
    report.main(ROOT / "benchmarks" / "results" / "work_precision.json")
    out = capsys.readouterr().out
    assert "**saturated plug train" in out and "| RODAS4/floor |" in out and "Dedalus peer" in out


def test_open_tube_facts_print_the_numbers_docs_plugs_quotes(capsys):
    """docs/plugs.md names open_tube_facts.py for these numbers: the script must still print them."""
    import open_tube_facts

    open_tube_facts.main(["splits", "absolute"])
    out = capsys.readouterr().out
    assert "train 1,4,6,8: run 5 predicted 41.25 D" in out and "train 3,4,9,10: run 5 predicted 14.43 D" in out
    assert "group velocity at the temporal maximum -0.003598 m/s" in out and "(differ by 1.5 %)" in out
    with pytest.raises(SystemExit, match="unknown section"):
        open_tube_facts.main(["nonsense"])


def test_open_tube_lambda_stats_from_the_shipped_map():
    import json

    import open_tube_lambda

    res = json.loads((ROOT / "benchmarks" / "results" / "open_tube_lambda.json").read_text())
    out = open_tube_lambda.stats(res)
    assert "75 sets; characters at the 7 conditions: {'convective': 316, 'absolute': 209}" in out
    assert "34 sets, 238 points, characters ['convective']" in out and "median 0.993, quartiles 0.932-1.043" in out
    assert "lambda/D 3.04, 2.37, 2.26, 2.39, 2.65, 2.91 at W" in out


@pytest.mark.slow
def test_open_tube_tone_scan_runs_once_and_fits_each_window_and_range(capsys):
    import open_tube_tone

    open_tube_tone.main(["--set", "domain.points=80", "--set", "output.interval=0.0125", "--window", "0.25",
                         "--t-ends", "0.5,0.75", "--z-range", "0.1:0.2", "--z-range", "0.1:0.3"])
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| 0.")]
    assert [r.split(" | ")[0] for r in rows] == ["| 0.5", "| 0.75"]
    assert all(r.count("(") == 2 for r in rows)  # one fit per range, each with its measured -Im k


def test_saturation_sampling_synthetic_and_jump_run(capsys):
    """docs/plugs.md quotes both scans; the session-5 comparator differs from the current criterion only
    in where the noise is measured, so white noise is saturated by both."""
    import saturation_sampling as ss

    ss.main(["synthetic", "--seeds", "2"])
    ss.main(["jump", "--seeds", "2"])
    out = capsys.readouterr().out
    assert out.count("OU tau") == 5 and out.count("jump 0.") == 20
    t = np.arange(0.0, 12.005, 0.01)
    ds = ss.run_with_rms(0.02 * (1.0 + 0.1 * np.random.default_rng(3).standard_normal(t.size)), t)
    assert ss.session5_saturation(ds) and ss.plugs.saturation(ds)["saturated"]
