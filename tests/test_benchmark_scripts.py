"""Every script in benchmarks/ (and docs/make_gallery.py) runs its own code path on a tiny size.

The measurements themselves are too long for a test; these run each script's
``main`` (or the functions it is made of) in this process with few points, a
short span and one repetition, writing to ``tmp_path``, and check what the
script prints or writes: its rows and keys, finite numbers, an agreement it
asserts, or a number docs/ quotes from a stored result.  A script that fails
here has rotted.  The Dedalus side (``dedalus_growth.py``,
``dedalus_plug_train.py``) needs Dedalus, which CI does not install: those
tests are skipped without it; the granpde side of the peer runs anyway.
"""

from __future__ import annotations

import ast
import json
import math
import os
import re
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from granpde.kernels import cache_dir

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT / "benchmarks"))

slow = pytest.mark.slow


def _finite(*xs):
    return all(isinstance(x, (int, float)) and math.isfinite(x) for x in xs)


def _json_lines(out: str) -> list:
    return [json.loads(line) for line in out.splitlines() if line.startswith(("{", "["))]


def _code_references(source: str) -> tuple[set, list]:
    """The modules a test file imports, and its string constants outside docstrings and comments.

    A comment or a docstring that mentions a script does not run it, so neither counts.
    """
    tree = ast.parse(source)
    docstrings = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)
                  and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)}
    imported, strings = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            imported.add(node.module.split(".")[0])
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            strings.append(node.value)
    return imported, strings


def scripts_no_test_runs(test_sources, scripts) -> list[str]:
    """The scripts (paths) that no test imports or names as a module or a file in its code."""
    imported, strings = set(), []
    for src in test_sources:
        i, s = _code_references(src)
        imported |= i
        strings += s
    named = set(strings)
    files = "\n".join(strings)

    def used(f: Path) -> bool:
        return f.stem in imported or f.stem in named or re.search(rf"(^|[/\s\"']){re.escape(f.name)}", files, re.M)

    return [f.name for f in scripts if not used(f)]


# scripts that run only in Dedalus's own virtualenv, started as subprocesses by a module the tests import
# (test_dedalus_growth_and_plug_train_scripts_run, when Dedalus is installed)
STARTED_BY = {"dedalus_growth.py": "work_precision.py", "dedalus_plug_train.py": "dedalus_plug.py"}


def test_every_script_is_run_by_a_test():
    """A new script in benchmarks/ (or docs/make_gallery.py) comes with a test that imports or runs it."""
    tests = [f.read_text() for f in Path(__file__).parent.glob("test_*.py")]
    scripts = [*(ROOT / "benchmarks").glob("*.py"), ROOT / "docs" / "make_gallery.py"]
    assert scripts_no_test_runs(tests, [f for f in scripts if f.name not in STARTED_BY]) == []
    for script, starter in STARTED_BY.items():
        assert scripts_no_test_runs([(ROOT / "benchmarks" / starter).read_text()], [ROOT / "benchmarks" / script]) == []
        # the starter itself is imported by a test (this file's own STARTED_BY names it as a string: not enough)
        imported = set().union(*(_code_references(src)[0] for src in tests))
        assert Path(starter).stem in imported, starter


def test_the_script_guard_ignores_comments_and_docstrings():
    script = [Path("benchmarks/new_study.py")]
    for src in ('"""new_study is run elsewhere."""\n', "# new_study\nx = 1\n",
                'def f():\n    """see new_study.py"""\n'):
        assert scripts_no_test_runs([src], script) == ["new_study.py"]
    for src in ("import new_study\n", "from new_study import main\n", 'm = importlib.import_module("new_study")\n',
                'subprocess.run([sys.executable, str(ROOT / "benchmarks" / "new_study.py")])\n',
                'subprocess.run(["python", "benchmarks/new_study.py", "--quick"])\n'):
        assert scripts_no_test_runs([src], script) == []
    assert scripts_no_test_runs(['x = "old_new_study.py"\n'], script) == ["new_study.py"]


# ------------------------------------------------------------ linear theory, data
def test_table1_phenomenology_prints_the_numbers_docs_plugs_quotes(capsys):
    import table1_phenomenology

    table1_phenomenology.main()
    out = capsys.readouterr().out
    # docs/plugs.md, "Table 1 as one curve in W"
    for row in ("| 0.39 | 256 | 5 | 8.30 |", "| 0.55 | 256 | 3 | 4.50 |", "| 0.80 | 159 | 8, 9 | 9.70 |"):
        assert row in out
    assert "| 1,3,6,8 | 2/6, 3.51 |" in out
    assert "| mean over 8 splits | 2.38, 3.38 | 2.25, 2.31 |" in out


def test_calibration_splits_table_of_the_shipped_results_and_the_splits(capsys, monkeypatch):
    import calibration_splits as cs

    monkeypatch.setattr(sys, "argv", ["calibration_splits.py", "--table", str(RESULTS / "calibration_splits_table1.json")])
    cs.main()
    out = capsys.readouterr().out
    # docs/plugs.md quotes this table
    assert "| 1,3,6,8 | 2 | 0.114 | 2.01 | 2/6 / 2/6 | 2.34 / 2.02 | yes | 4/6, 2.02 |" in out
    assert "| 3,5,8,9 | 3.83 | 0.442 | 1.76 | 3/6 / 3/6 | 1.72 / 2.58 | yes | 3/6, 1.75 |" in out
    assert "| mean over 8 splits | | | | 2.50 / 2.25 | 2.58 / 2.31 | | |" in out
    splits = cs.stratified_splits([[1, 2, 3, 4, 5], [6, 7, 8, 9, 10]], 8)
    assert splits[0] == [1, 3, 6, 8] and len(splits) == 8 and len({tuple(s) for s in splits}) == 8
    assert all(sum(r <= 5 for r in s) == 2 and len(s) == 4 for s in splits)


def test_calibration_splits_table_of_a_strict_file_with_a_missing_error(tmp_path, monkeypatch):
    """A split whose held-out mean |error| is NaN (calibrate.calibrate: a held-out run without a basic state under
    the air lag, or without a growing mode) is written strictly, as null (granpde.jsonio); its table reads it back
    as NaN, as it read the NaN token of the files written before: the row says nan, the mean over the splits leaves
    it out (json.loads gave None, and the row's format raised TypeError)."""
    import calibration_splits as cs

    stored = json.loads((RESULTS / "calibration_splits_table1.json").read_text())
    first = dict(stored["splits"][0], mean_abs_error_D=math.nan)
    first["predictions"] = [dict(first["predictions"][0], lambda_over_D=math.nan, error_D=math.nan), *first["predictions"][1:]]
    res = {**stored, "splits": [first, *stored["splits"][1:]]}
    monkeypatch.setattr(cs, "run", lambda *args, **kwargs: res)
    out = tmp_path / "splits.json"
    cs.main([str(CASES / "calibration" / "table1.toml"), "-o", str(out)])
    text = out.read_text()
    assert "NaN" not in text and '"mean_abs_error_D": null' in text
    table = cs.table(str(out))
    assert "| 1,3,6,8 | 2 | 0.114 | 2.01 | 2/6 / 2/6 | nan / 2.02 | yes | 4/6, 2.02 |" in table
    rest = np.mean([s["mean_abs_error_D"] for s in stored["splits"][1:]])
    assert f"| 2.50 / 2.25 | {rest:.2f} / 2.31 | | |" in table


def test_open_tube_facts_splits_of_a_strict_file_with_a_refused_run(tmp_path, monkeypatch, capsys):
    """open_tube_facts reads calibration_splits' strict files: run 5 refused (lambda null) prints nan, as the NaN
    token did (json.loads gave None, which the format refused)."""
    import open_tube_facts

    stored = json.loads((RESULTS / "calibration_splits_table1_open_tube.json").read_text())
    for s in stored["splits"]:
        s["predictions"] = [dict(p, lambda_over_D=math.nan) if p["run"] == 5 else p for p in s["predictions"]]
    from granpde.jsonio import write_json

    write_json(tmp_path / "calibration_splits_table1_open_tube.json", stored)
    monkeypatch.setattr(open_tube_facts, "RESULTS", tmp_path)
    open_tube_facts.main(["splits"])
    assert "train 1,4,6,8: run 5 predicted nan D" in capsys.readouterr().out


@slow
def test_calibration_splits_runs_one_split_with_a_small_search(tmp_path, capsys):
    import calibration_splits as cs

    out = tmp_path / "splits.json"
    cs.main(["--splits", "1", "--grid-points", "2", "--starts", "1", "--max-evaluations", "10",
             str(CASES / "calibration" / "table1.toml"), "-o", str(out)])
    res = json.loads(out.read_text())
    (row,) = res["splits"]
    assert row["train"] == [1, 3, 6, 8] and row["n_heldout"] == 6 and 0 <= row["within_sigma"] <= 6
    assert set(row["params"]) == {"physics.wall_exponent", "physics.granular_pressure", "physics.grain_viscosity"}
    # the constant predictor does not depend on the search: docs/plugs.md's 2/6, 2.02 D
    assert row["constant_within_sigma"] == 2 and row["constant_mean_abs_error_D"] == pytest.approx(2.02, abs=0.005)
    printed = _json_lines(capsys.readouterr().out)
    assert printed[0]["train"] == [1, 3, 6, 8]
    assert "| 1,3,6,8 |" in cs.table(str(out))


def test_crossover_125_one_grid_point_matches_the_stored_scan(tmp_path, monkeypatch, capsys):
    import crossover_125 as cr

    stored = json.loads((RESULTS / "crossover_125.json").read_text())
    row = next(r for r in stored["rows"] if math.isfinite(r["W_c_125_g_s"]))
    monkeypatch.setattr(cr, "GRID", {k: [row[k]] for k in cr.GRID})
    cr.main(["-o", str(tmp_path / "c.json")])
    got = json.loads((tmp_path / "c.json").read_text())
    (new,) = got["rows"]
    assert new["W_c_125_g_s"] == pytest.approx(row["W_c_125_g_s"], rel=1e-6)
    assert new["celerity_table1"] == pytest.approx(row["celerity_table1"], rel=1e-6)
    summary = json.loads(capsys.readouterr().out)
    assert summary["points"] == 1 and summary == {**got["summary"], "cpu_s": summary["cpu_s"]}
    # docs/plugs.md: 288 sets, 109 with celerity >= 0 at all seven conditions, 13 with W_c in 2-3 g/s
    s = stored["summary"]
    assert (s["points"], s["celerity_nonnegative_at_table1"], s["W_c_125_in_2_3"]) == (288, 109, 13)


def test_lambda_flatness_conditions_table_and_a_one_point_scan(monkeypatch, capsys):
    import lambda_flatness as lf

    rows = lf.conditions()
    # docs/plugs.md's table: R and the needed eta at 0.39 and 0.80 g/s
    assert round(rows[0]["R"]) == 719 and round(rows[6]["R"]) == 741
    assert rows[0]["needed_eta_rel"] == pytest.approx(1.32, abs=0.005) and rows[1]["needed_eta_rel"] == 1.0
    lf.main(["--table", str(RESULTS / "lambda_flatness.json")])
    out = capsys.readouterr().out
    assert "| gamma_over_D | constant | 351/432 | 229 | 0.62–1.16 | 0.84–1.17 | 0.90–1.16 | 0.92–1.17 | 1.063 |" in out
    assert "| 256 | 0.39 | 0.0368 | 533 | 185 | 719 | 8.3 | 1.32 |" in out
    monkeypatch.setattr(lf, "GRID", {"n": [5.0], "Pi0": [0.1], "eta": [10.0], "c0": [0.6], "Gamma": [0.072]})
    res = lf.law_scan("gamma_over_D", "constant")
    assert res["points"] == 1 and res["growing_everywhere"] == 1
    assert res["r159_range"][0] == res["r159_range"][1] and 0.5 < res["r159_range"][0] < 2.0
    assert 0.8 < res["spread_lambda_over_estimate_median"] < 1.5


def test_lambda_flatness_ordering_slopes_counts_and_the_viscous_estimate(capsys):
    import lambda_flatness as lf

    one = {"n": [5.0], "Pi0": [0.1], "eta": [10.0], "c0": [0.6], "Gamma": [0.072]}
    rmap = {"physics.wall_exponent": [8.0], "physics.granular_pressure": [0.2], "physics.grain_viscosity": [20.0],
            "terms.grain_stress": [True, False], "physics.compactness": [0.6]}
    res = lf.ordering(grid=one, regime_map=rmap, fits=[RESULTS / "calibration_fit_1368_airlag.json"], optimised=[])
    sets = {s["name"]: s for s in res["sets"]}
    rows = [r for s in res["sets"] for r in s["rows"]]
    for s in res["sets"]:
        ok = [r for r in s["rows"] if "S159" in r]
        assert s["points"] == len(s["rows"]) and s["growing"] == len(ok)
        assert s["ordered"] == sum(r["S159"] > r["S256"] for r in ok)
        assert s["data_signs"] == sum(r["S159"] > 0 > r["S256"] for r in ok)
        assert s["data_signs_celerity_ok"] == sum(r["S159"] > 0 > r["S256"] and all(c >= 0 for c in r["celerity_over_v0_table1"])
                                                  for r in ok)
        if ok:
            assert s["diff_range"] == [min(r["S159"] - r["S256"] for r in ok), max(r["S159"] - r["S256"] for r in ok)]
    assert res["total"]["points"] == len(rows) == 6 + 2 + 1
    for r in (r for r in rows if "S159" in r):
        lam = r["lambda_over_D"]
        # the slopes are the reported lambdas' (256: 0.52, 0.67; 159: 0.60, 0.80 g/s)
        assert r["S159"] == pytest.approx(math.log(lam[3] / lam[2]) / math.log(0.80 / 0.60), rel=1e-12)
        assert r["S256"] == pytest.approx(math.log(lam[1] / lam[0]) / math.log(0.67 / 0.52), rel=1e-12)
        # the viscous-length estimate orders the sizes as the derivation says: the wall's share s of R is
        # smaller at 159 um, so S159 < S256 for the estimate at every point
        assert r["S159_estimate"] < r["S256_estimate"] and max(r["s"][2:]) < min(r["s"][:2])
        if "lambda_over_D_table1" in r:
            assert [r["lambda_over_D_table1"][i] for i in (1, 3, 4, 6)] == lam
    # nothing grows without the grain-stress term; with it, the paper's b = Gamma/D keeps S159 < S256 ...
    assert [("S159" in r) for r in sets["regime map"]["rows"]] == [True, False]
    assert sets["grid gamma_over_D/constant"]["ordered"] == 0 and sets["regime map"]["ordered"] == 0
    # ... and weber_bond's b(v_0, d) gives Table 1's signs at this point (S159 > 0 > S256)
    assert sets["grid weber_bond/constant"]["data_signs"] == 1
    # physics.air_lag enters the estimate: the air carries almost all the weight at 159 um, 0.80 g/s
    (lag,) = sets["fit calibration_fit_1368_airlag.json"]["rows"]
    assert lag["s"][3] < 0.01 < 0.3 < lag["s"][0]
    # the committed file's summary row (docs/plugs.md)
    lf.main(["--table", str(RESULTS / "lambda_ordering.json")])
    out = capsys.readouterr().out
    assert "| all | 2839 | 1996 | -0.95 to +2.46 | 148 | 75 | 17 | 6 | -1.80 to +2.80 | -1.59 to +0.64 | -0.14 to -0.08 | 0 |" in out


@slow
def test_lambda_flatness_optimise_from_one_start_lowers_its_objective():
    import lambda_flatness as lf

    x0 = (math.log(6.0), math.log(0.5), math.log(0.3), 0.6)
    (row,) = lf.optimise("gamma_over_D", starts=[x0])
    assert math.isfinite(row["objective"]) and row["objective"] < 100.0
    assert len(row["lambda_over_D_eta10"]) == 4 and row["r159"] > 0 and row["r256"] > 0
    assert "| gamma_over_D |" in lf.optimised_table({"optimised": {"gamma_over_D": [row]}})


def test_linear_convergence_prints_an_order_per_scheme(capsys):
    import linear_convergence

    assert linear_convergence.main([str(CASES / "paper_fig3.toml"), "--points", "100,200,400"]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.split() and line.split()[0] in
            ("upwind1", "upwind2", "centred", "spectral")}
    assert set(rows) == {"upwind1", "upwind2", "centred", "spectral"}
    # three errors then the orders log2(e_N/e_2N) of the two halvings
    upwind1, upwind2 = [float(x) for x in rows["upwind1"][4:6]], [float(x) for x in rows["upwind2"][4:6]]
    assert all(0.8 < o < 1.3 for o in upwind1) and all(1.7 < o < 2.5 for o in upwind2)


# ------------------------------------------------------------------- solvers
@slow
def test_hard_cases_runs_one_solver_on_one_case_in_its_subprocess_and_tabulates(tmp_path, capsys):
    import hard_cases

    out = tmp_path / "hard.json"
    assert hard_cases.main(["--solvers", "rodas4", "--cases", "large_pressure", "--timeout", "300",
                            "--json", str(out)]) in (0, None)
    (rec,) = json.loads(out.read_text())["results"]
    # the case's documented diagnosis: rodas4 stops with the step size collapsed on the pressure
    assert rec["solver"] == "rodas4" and rec["case"] == "large_pressure" and rec["outcome"] == "pass"
    assert "step size fell below" in rec["report"]
    text = capsys.readouterr().out
    assert "| rodas4 | 1/1 | - |" in text and "| rodas4 | large_pressure | pass |" in text
    hard_cases.main(["--report", str(out)])
    assert "| rodas4 | large_pressure | pass |" in capsys.readouterr().out


@slow
def test_verify_solvers_row_of_rk4(capsys):
    import verify_solvers

    verify_solvers.main(["rk4"])
    (row,) = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| rk4 |")]
    err = row.strip("| ").split(" | ")[-1]
    assert "failed" not in err and float(err) < 1e-2


@slow
def test_verify_amplitude_one_amplitude_on_a_small_grid(capsys):
    import verify_amplitude

    verify_amplitude.main(["--amplitudes", "1e-6", "--set", "domain.points=70", "--set", "output.t_end=0.05"])
    (row,) = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| 1e-06 |")]
    errs = [float(x) for x in row.strip("| ").split(" | ")[1:]]
    assert len(errs) == 3 and all(0 <= e < 0.1 for e in errs)


def test_jacobian_cost_json_at_a_small_grid(capsys):
    import jacobian_cost

    assert jacobian_cost.main(["--points", "32", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    (row,) = rec["rows"]
    assert row["N"] == 32 and row["colours"] > 0
    assert _finite(*(row[k] for k in ("rhs_us", "jacobian_analytic_us", "jacobian_forward_us", "factor_us", "solve_us")))
    # the interpolated saturated state is the stored one at its own grid
    u = jacobian_cost.saturated(256)
    d = np.load(RESULTS / "plug_train_saturated.npz")
    assert np.array_equal(u[2], d["c"])


def test_jacobian_compile_time_prints_the_three_parts(capsys):
    import jacobian_compile_time

    assert jacobian_compile_time.main(["--points", "32"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.rsplit(" ", 1)[0] for line in lines] == ["rhs module", "analytic jac", "fd jac"]
    assert all(float(line.rsplit(" ", 1)[1]) >= 0 for line in lines)


def test_banded_vs_lapack_agree_and_time_each_part(capsys):
    import banded_vs_lapack

    banded_vs_lapack.main(["--rounds", "1", "--calls", "1"])
    first, times = capsys.readouterr().out.splitlines()
    assert first.startswith("N = 256, half-width 8: LAPACK and compiled solutions differ by ")
    assert float(first.rsplit(" ", 1)[1]) < 1e-10
    keys = ("lapack_dgbtrf_us", "lapack_dgbtrs_us", "band_lu_us (incl. copy)", "band_solve_us (incl. copy)",
            "superlu_factor_periodic_us")
    res = eval(times)  # the printed dict
    assert tuple(res) == keys and all(v >= 0 for v in res.values())


@slow  # compiles etd_floor's kernel (numba's FFT), which nothing else compiles
def test_etd_floor_step_is_its_arithmetic():
    import etd_floor

    rng = np.random.default_rng(1)
    nf, nk = 3, 9
    wh = rng.standard_normal((nf, nk)) + 1j * rng.standard_normal((nf, nk))
    E2 = rng.standard_normal((nk, nf, nf)) + 0j
    Q = rng.standard_normal((nk, nf, nf)) + 0j
    n = 2 * (nk - 1)
    acc = 0.0
    for _ in range(4):  # the kernel's arithmetic with numpy: n_inverse = 2, n_forward = 1
        for i in range(2):
            x = np.fft.irfft(wh[i % nf], n)
            acc += x[0]
        y = np.fft.rfft(x)
        acc += y[1].real
        out = np.einsum("kij,jk->ik", E2, wh) + np.einsum("kij,k->ik", Q, y)
        acc += out[0, 1].real
    assert etd_floor.floor_step(wh, E2, Q, 2, 1) == pytest.approx(acc, rel=1e-12)


def test_long_tube_step_parts_and_bit_identical_rerun(tmp_path, capsys):
    import long_tube_step

    small = ["--points", "64", "--length-over-d", "12.5", "--span", "0.02"]
    assert long_tube_step.main([*small, "--save", str(tmp_path / "a.npy")]) == 0
    assert long_tube_step.main([*small, "--no-parts", "--compare", str(tmp_path / "a.npy")]) == 0
    out = capsys.readouterr().out
    for part in ("rhs", "jacobian", "forcing_row", "factor", "solve"):
        assert f"  {part} " in out
    assert out.count("stepping 0.02 s: ") == 2
    assert "identical to the bit: True; max |difference| 0" in out


@slow
def test_plug_train_error_phases_against_a_short_reference(tmp_path, capsys):
    import plug_train_error_phases as pe

    ref, res = tmp_path / "ref.npz", tmp_path / "phases.json"
    argv = ["rodas4:state:1e-6", "rodas4:state:1e-6:nohold", "--t-end", "0.01", "--reference", str(ref), "--out", str(res)]
    assert pe.main(argv) == 0
    assert tuple(np.load(ref)["times"]) == (0.001, 0.01)
    recs = json.loads(res.read_text())
    assert [r["setting"] for r in recs] == argv[:2] and [r["hold"] for r in recs] == [True, False]
    for r in recs:
        assert r["times"] == [0.001, 0.01] and len(r["error"]) == 2 and r["steps"][1] >= r["steps"][0] > 0
        assert all(0 <= e < 1e-3 for e in r["error"]) and _finite(r["flux_drift"])
    assert abs(recs[0]["flux_drift"]) < 1e-9  # the held grain flux
    assert json.loads(capsys.readouterr().out) == recs
    # a reference of other times is used for nothing and kept (it was the shipped 60 s one)
    assert pe.main(["rodas4:state:1e-6", "--t-end", "0.001", "--reference", str(ref)]) == 0
    assert tuple(np.load(ref)["times"]) == (0.001, 0.01)
    (rec,) = json.loads(capsys.readouterr().out)
    assert rec["times"] == [0.001] and rec["error"][0] < 1e-3


def test_plug_train_sensitivity_two_tolerances(tmp_path, capsys):
    import plug_train_sensitivity as ps

    out = tmp_path / "sens.json"
    assert ps.main(["--rtols", "1e-5,1e-7", "--t-end", "0.01", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    loose, tight = res["runs"]
    assert res["t_end"] == 0.01 and tight["difference_to_tightest"] == 0.0
    assert 0 < loose["difference_to_tightest"] < 1e-3 and loose["differences"]["1e-07"] == loose["difference_to_tightest"]
    assert set(np.load(tmp_path / "sens.npz").files) == {"rtol_1e-05", "rtol_1e-07"}
    assert json.loads(capsys.readouterr().out) == res


@slow
def test_saturated_cpu_on_a_short_window(capsys):
    import saturated_cpu

    assert saturated_cpu.main(["--json", "--no-forward", "--window", "0.002"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in out["runs"]] == ["rodas4 auto", "rodas4 auto", "scipy-bdf"]
    assert all(r["ok"] and 0 <= r["error"] < 1e-4 and r["cpu"] > 0 for r in out["runs"])
    assert out["reference"]["rtol"] == 1e-10 and out["reference"]["self_convergence"] < 1e-6


def test_plug_train_parts_assembles_its_record(tmp_path, monkeypatch, capsys):
    """The script's own glue (the parts stubbed: each is a quick-benchmark measurement of work_precision.py)."""
    import plug_train_parts
    import work_precision as wp

    calls = {}
    sat = {"speedups": {"rodas4": 2.0}, "time_at_target": {"rodas4": 1.0}}

    def scene_saturated(quick, repeats, ded, with_dedalus):
        calls["saturated"] = (quick, repeats, with_dedalus, [n for n, _ in wp.sweeps(None, True, "saturated")])
        return {"plug_train_saturated": sat}

    monkeypatch.setattr(wp, "scene_saturated", scene_saturated)
    monkeypatch.setattr(wp, "sweeps", lambda *a, **k: [("rodas4", {}), ("pypde-rk45", {})])
    monkeypatch.setattr(wp, "rosenbrock_cost_per_step", lambda ns: [{"N": n, "rodas4_over_floor": n / 100} for n in ns])
    monkeypatch.setattr(wp, "shipped_runs", lambda: {"plug_train_run_s": 3.0, "plug_train_run": {}, "default_run_s": 1.0})
    out = tmp_path / "parts.json"
    assert plug_train_parts.main(["--out", str(out), "--points", "32,64", "--no-rk45"]) == 0
    assert calls["saturated"] == (True, 3, False, ["rodas4"])
    rec = json.loads(out.read_text())
    assert rec["rodas4_cost_per_step_over_floor"] == 0.64 and rec["plug_train_saturated"] == sat
    printed = json.loads(capsys.readouterr().out)
    assert printed["speedups"] == sat["speedups"] and printed["plug_train_run_s"] == 3.0


@slow
def test_plug_train_parts_cost_per_step_at_a_small_grid():
    """The one part of plug_train_parts.py that runs small: rodas4's cost per step against its floor."""
    import work_precision as wp

    (row,) = wp.rosenbrock_cost_per_step((64,))
    assert row["N"] == 64 and row["rodas4_over_floor"] > 0 and math.isfinite(row["rodas4_over_floor"])


# ------------------------------------------------------------- plug trains
TINY_PLUG = {"domain.points": 32, "domain.length_over_D": 12.5, "output.t_end": 1.0, "output.interval": 0.05}


def test_plug_train_scans_one_tiny_job_and_its_table(tmp_path, monkeypatch, capsys):
    import plug_train_scans as pts

    pts.main(["--list", "--dir", str(tmp_path)])
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == list(pts.JOBS) and "table1_run10" in listed
    monkeypatch.setitem(pts.JOBS, "tiny", (pts.BASE, TINY_PLUG))
    pts.main(["tiny", "--dir", str(tmp_path)])
    printed = json.loads(capsys.readouterr().out)
    assert printed["job"] == "tiny" and printed["status"] == "complete"
    rec = json.loads((tmp_path / "tiny.json").read_text())
    assert (tmp_path / "tiny.nc").exists() and rec["overrides"] == TINY_PLUG
    assert 2 * np.pi / rec["linear_fastest_kD"] == pytest.approx(rec["linear_fastest_lambda_over_D"])
    assert rec["linear_growth"] > 0 and "wavelength_over_D" in rec
    pts.main(["--table", "--dir", str(tmp_path)])
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("| job | wavelength_over_D |") and table[-1].startswith("| tiny | ")


@slow  # ETDRK4 on the plug train: a kernel variant of its own
def test_plug_train_forcing_holds_the_flux_only_with_flow_rate(capsys):
    import plug_train_forcing

    assert plug_train_forcing.main(["--t-end", "1.0"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ["gravity", "flow_rate"]
    change = {line.split()[0]: float(line.split()[3]) for line in lines}
    # docs/plugs.md: gravity loses flux (-0.5 % in the first second here); the held flux moves by ~1e-6 (ETDRK4)
    assert abs(change["flow_rate"]) < 1e-5 and change["gravity"] < -1e-3


# ------------------------------------------------------------- open tubes
@slow
def test_open_tube_reflection_of_the_relaxed_exit(capsys):
    import open_tube_reflection as otr

    otr.main(["relaxed", "0.1", "--points", "50", "--t-end", "0.05"])
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == ["relaxed", "0.1"]
    for line in lines:
        pct = float(line.split("reflection ")[1].split(" %")[0])
        assert 0 <= pct < 100


@slow
def test_open_tube_steady_against_its_ode_on_a_coarse_grid(capsys):
    import open_tube_steady

    open_tube_steady.main(["--points", "50", "--set", "outlet.grains=free_exit"])
    (line,) = capsys.readouterr().out.splitlines()
    assert line.startswith("free_exit, N = 50: ")
    dc = float(line.split("max|c - c_ode| = ")[1].split(",")[0])
    steady = float(line.split("steady to ")[1])
    # second order in p on a smooth steady state: 3.7e-8 on 100 cells (tests/test_open_tube.py)
    assert dc < 1e-6 and steady < 1e-8


def test_open_tube_selection_measures_and_predicts(tmp_path, granpde_inproc, capsys):
    import open_tube_selection as ots

    nc = tmp_path / "open.nc"
    # scipy-bdf, not the case's rodas4: the open tube's compiled Rosenbrock try is in no other default test
    r = granpde_inproc("run", CASES / "open_tube.toml", "-o", nc, "-q", "--set", "domain.points=100",
                       "--set", "output.t_end=0.2", "--set", "output.interval=0.005", "--set", "solver.name=scipy-bdf")
    assert r.returncode == 0, r.stderr
    assert ots.main([str(nc), "--case", str(CASES / "open_tube.toml"), "--window", "0.3:0.7", "--last", "0.5",
                     "--pair", "0.3:0.7", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    m, p = res["measured"], res["predicted"]
    assert m["window"] == [0.3, 0.7] and len(m["omega"]) == len(m["spatial_growth"]) == len(m["k"]) > 0
    assert p["character"] in ("absolute", "convective") and _finite(p["omega"], p["lambda_over_D"], m["peak_omega"])
    assert m["max_growth_omega"] in m["omega"] and len(m["theory_growth_at_measured_omega"]) > 0
    assert ots.main([str(nc), "--case", str(CASES / "open_tube.toml"), "--pair", "0.3:0.7"]) == 0
    out = capsys.readouterr().out
    assert "measured spectrum peak" in out and f"predicted (open_tube_mode, {p['character']})" in out


def test_open_tube_table1_heldout_on_a_tiny_results_file(tmp_path, capsys):
    """`open_tube_table1.py heldout`: two conditions (runs 1, 2 and 10 of Table 1), one station each."""
    import open_tube_table1 as ot

    st = lambda lam: [{"label": "saturation + 20 D", "z": 0.3, "t_from": 25.0, "t_to": 40.0, "spacing_over_D": lam}]  # noqa: E731
    res = {"run01_6667": {"condition": "run01", "points": 6667, "length": 1.0, "dz_over_D": 0.05, "stations": st(8.0)},
           "run10_6667": {"condition": "run10", "points": 6667, "length": 1.0, "dz_over_D": 0.05, "stations": st(9.0)}}
    f = tmp_path / "res.json"
    f.write_text(json.dumps(res))
    ot.main(["heldout", str(f)])
    out = capsys.readouterr().out
    # run 2: 8.0 against 8.9 +- 1.3 (within); run 10: 9.0 against 6.5 +- 2.0 (not); runs 4, 5, 7, 9 missing
    assert "run 2 8.00 vs 8.9 +- 1.3 (-0.90 D, yes); run 10 9.00 vs 6.5 +- 2.0 (+2.50 D, no); missing [4, 5, 7, 9]" in out
    assert "model: 1 of 2 within +-sigma, mean |error| 1.70 D" in out and "the training mean, 6.85 D" in out
    ot.main(["heldout", str(f), "--json", "--train", "1,3,6,8"])
    got = json.loads(capsys.readouterr().out)
    m = got["stations"]["saturation + 20 D"]["model"]
    assert m["within_sigma"] == 1 and m["n"] == 2 and m["mean_abs_error"] == pytest.approx(1.7)
    assert got["grids"] == {"run01": {"points": 6667, "dz_over_D": 0.05}, "run10": {"points": 6667, "dz_over_D": 0.05}}
    # the same results in a 0.6 m tube: read with --length 0.6 (the default 1 m tube has none of them)
    f.write_text(json.dumps({k + "_L0.6": {**r, "length": 0.6} for k, r in res.items()}))
    ot.main(["heldout", str(f), "--length", "0.6"])
    out = capsys.readouterr().out
    assert "0.6 m tube" in out and "model: 1 of 2 within +-sigma, mean |error| 1.70 D" in out
    ot.main(["heldout", str(f), "--json"])
    assert json.loads(capsys.readouterr().out)["stations"] == {}
    # run 10 stopped at 30 s: with the window ending at 36 s it gives no prediction, and the five missing runs
    # (4, 5, 7, 9, 10) are counted as misses: 1 of 6 (run 2), the mean |error| over run 2 alone
    res["run10_6667"]["t_end"] = 30.0
    f.write_text(json.dumps({k + "_L0.6": {**r, "length": 0.6} for k, r in res.items()}))
    ot.main(["heldout", str(f), "--length", "0.6", "--t-to", "36"])
    out = capsys.readouterr().out
    assert "no prediction from run10: stops at t = 30 s, before the window's end 36 s" in out
    assert "counting the 5 missing runs as misses: 1 of 6 within +-sigma" in out
    assert "model: 1 of 1 within +-sigma, mean |error| 0.90 D" in out
    ot.main(["grids", str(f)])
    assert capsys.readouterr().out.splitlines() == [
        "run01 (saturation + 20 D): D/20 0.6 m, t 25-40 s: z 0.300 m, 8.00 D",
        "run10 (saturation + 20 D): D/20 0.6 m, t 25-40 s: z 0.300 m, 9.00 D"]


# ------------------------------------------------------------ jam study
@slow
def test_jam_study_run_and_its_analyses(tmp_path, capsys):
    import jam_study

    nc, js = tmp_path / "r04.nc", tmp_path / "r04.json"
    jam_study.main(["run", "run04", "--points", "64", "--t-end", "0.1", "--interval", "0.02", "--nc", str(nc),
                    "--out", str(js)])
    assert nc.exists() and js.exists()
    rec = json.loads(js.read_text())
    assert rec["cond"] == "run04" and rec["status"] == "complete" and rec["t_final"] == pytest.approx(0.1)
    assert 0 < rec["gap_last"] < 0.1 and len(rec["balance_at_peak_last"]) == 6

    def run(*argv):
        capsys.readouterr()
        jam_study.main(list(argv))
        return capsys.readouterr().out

    assert "| r04.nc | 0.100 | " in run("converge", str(nc), "--times", "0.05,0.1")
    out = run("balance", f"{nc}@0.1")
    assert "at the peak : inertia -v v_z" in out and "at the front: inertia" in out
    # the barrier bound the script states: Pi(c_peak) <= -min sigma <= B while the peak rises
    out = run("barrier", str(nc), "--times", "0.1")
    pi, sigma, bound = (float(out.split(key)[1].split()[0]) for key in ("Pi(c_peak) ", "-min sigma ", "<= B "))
    assert pi <= sigma <= bound
    ratio = float(run("peak", f"{nc}@0.1").rsplit("= ", 1)[1])
    assert 0.5 < ratio < 2.0
    out = run("summary", str(nc))  # the train's line (plugs.summary), gap and front
    assert "r04.nc (chain, 64 points): t_final 0.100 s" in out and float(out.split("gap ")[1].split(",")[0]) == pytest.approx(rec["gap_last"], abs=1e-4)
    # air and wall carry the weight: their shares sum to one
    out = run("shares", str(nc))
    air, wall = (float(out.split("all: air ")[1].split(",")[0]), float(out.split(", wall ")[1].split(";")[0]))
    assert air + wall == pytest.approx(1.0, abs=0.01)



def test_jam_study_shares_counts_the_periodic_scenes_mean_gradient(tmp_path, capsys):
    """On the periodic domain the stored pressure is P_0 (1 + p), without the basic state's mean gradient: at
    the uniform state of a scene whose air carries phi of the weight (physics.air_lag), ``shares`` must give
    the air phi and the wall 1 - phi, not 0 and 1 - phi."""
    import jam_study
    import xarray as xr

    from granpde import load_case

    case = load_case(CASES / "table1" / "run01.toml", {"physics.air_lag": 0.5, "domain.points": 8})
    phi, n, c0, v0 = case.air_weight_share, case.domain.points, case.physics.compactness, case.v0
    full = lambda x: (("time", "z"), np.full((3, n), x))  # noqa: E731
    ds = xr.Dataset({"c": full(c0), "v": full(v0), "pressure": full(case.physics.p_atm)},
                    coords={"time": [0.0, 1.0, 2.0], "z": (np.arange(n) + 0.5) * case.length / n},
                    attrs={"case_json": json.dumps(case.as_dict()), "case_text": case.text})
    ds.to_netcdf(tmp_path / "u.nc")
    capsys.readouterr()
    jam_study.main(["shares", str(tmp_path / "u.nc")])
    out = capsys.readouterr().out
    air, wall = (float(out.split("all: air ")[1].split(",")[0]), float(out.split(", wall ")[1].split(";")[0]))
    assert 0.1 < phi < 0.5 and air == pytest.approx(phi, abs=1e-4) and wall == pytest.approx(1 - phi, abs=1e-4)
    assert "plugs c > c_0: no cells" in out  # uniform: no plug, no bubble cell


def test_jam_study_balance_takes_the_closures_air_and_wall_terms():
    """``jam_study balance`` (and ``run``'s balance at the peak): the air and wall terms of v_t are the closure's own
    (granpde.analysis.plugs.weight_support), as ``shares``: at the uniform state of a scene whose air carries phi
    (physics.air_lag) the mean gradient gives -phi g and the wall (1 - phi) g, with the constant plug-length factor
    E the wall (1 - phi) E g (the hand-picked pressure_gradient_variable and wall_stress_compaction gave 0 and g)."""
    import jam_study

    from granpde import load_case

    a = 2e-2
    case = load_case(CASES / "table1" / "run01.toml", {"physics.air_lag": 0.5, "physics.plug_length_a": a,
                                                       "domain.points": 8})
    phi, g, E = case.air_weight_share, case.physics.gravity, math.exp(-a * 2 * math.pi / case.plug_wavelength)
    u = np.stack([np.zeros(8), np.full(8, case.v0), np.full(8, case.physics.compactness)])
    tm = jam_study.terms(case, u, case.dz)
    assert 0.1 < phi < 0.5 and E < 0.9
    assert tm["air -P_z/(rho_s c)"] == pytest.approx(np.full(8, -phi * g), rel=1e-12)
    assert tm["wall + gravity"] == pytest.approx(np.full(8, g - (1 - phi) * E * g), rel=1e-12)
    assert len(tm) == 6 and tm["inertia -v v_z"] == pytest.approx(np.zeros(8), abs=1e-12)


def test_weight_share_scripts_take_the_closures_wall_stress(tmp_path, capsys):
    """``calibration_confirm.wall_share`` and ``jam_study shares`` evaluate the closure's wall stress
    (granpde.analysis.plugs.weight_shares): with the constant plug-length factor E = exp(-a 2 pi/lambda) the
    uniform state's wall share is (1 - phi) E (the former hand copies of tau_w, without E, gave 1 - phi)."""
    import calibration_confirm
    import jam_study
    import xarray as xr

    from granpde import load_case

    a = 2e-2
    case = load_case(CASES / "table1" / "run01.toml", {"physics.air_weight_share": 0.25, "physics.plug_length_a": a,
                                                       "domain.points": 8})
    E, n = math.exp(-a * 2 * math.pi / case.plug_wavelength), case.domain.points
    full = lambda x: (("time", "z"), np.full((6, n), x))  # noqa: E731
    ds = xr.Dataset({"c": full(case.physics.compactness), "v": full(case.v0), "pressure": full(case.physics.p_atm)},
                    coords={"time": np.arange(6.0), "z": (np.arange(n) + 0.5) * case.length / n},
                    attrs={"case_json": json.dumps(case.as_dict()), "case_text": case.text})
    assert E < 0.9
    assert calibration_confirm.wall_share(ds, case) == pytest.approx(0.75 * E, rel=1e-12)
    ds.to_netcdf(tmp_path / "u.nc")
    capsys.readouterr()
    jam_study.main(["shares", str(tmp_path / "u.nc")])
    out = capsys.readouterr().out
    assert f"all: air +0.2500, wall {0.75 * E:.4f};" in out


# ------------------------------------------------------------ run control, sweeps
@slow
def test_run_control_ctrl_c_in_a_pty_and_one_broken_input(tmp_path, capsys):
    import run_control as rc

    out = tmp_path / "rc.json"
    # started from a background job (`cmd &` in a script) the benchmark inherits SIGINT ignored; its pty child
    # must still get Ctrl-C (before the fix the run ignored it and finished: exit 0)
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert rc.main(["--only", "ctrlc", "--trials", "1", "--case", "default", "--json", str(out)]) == 0
    finally:
        signal.signal(signal.SIGINT, old)
    (trial,) = json.loads(out.read_text())["ctrlc default.toml"]
    assert trial["ok"], trial
    assert "Ctrl-C default.toml: 1/1 ok" in capsys.readouterr().out
    name, text, sets, key = rc.BROKEN[0]
    res = rc.input_trial(name, text, sets, key, tmp_path)
    assert res["ok"], res


@pytest.fixture
def thread_sweeps(monkeypatch):
    """``granpde.sweep.run_sweep`` on an in-process dask cluster (threads) whatever ``workers`` it is given."""
    from distributed import Client

    import granpde.sweep
    from granpde.sweep.engine import LOCAL_ONLY

    # one thread: once (16:37 UTC, session 6; not reproduced in two reruns on empty caches) two runs at once in
    # one process met CPython 3.11's "SystemError: AST constructor recursion depth mismatch" (worker processes
    # do not share an interpreter)
    client = Client(processes=False, n_workers=1, threads_per_worker=1, **LOCAL_ONLY)
    real = granpde.sweep.run_sweep
    seen = []

    def run_sweep(spec, out_dir, *, workers=None, **kw):
        seen.append(workers)
        return real(spec, out_dir, client=client, **kw)

    monkeypatch.setattr(granpde.sweep, "run_sweep", run_sweep)
    yield seen
    client.close()


@slow
def test_sweep_scaling_main_on_an_in_process_cluster(thread_sweeps, capsys, monkeypatch):
    """main's four sweeps and its report, each sweep on threads (the worker processes: the slow test below)."""
    import sweep_scaling

    monkeypatch.setenv("GRANPDE_CACHE_DIR", str(cache_dir()))  # main's default would be the checkout's own cache
    assert sweep_scaling.main(["--points", "16", "--t-end", "0.002", "--runs", "2", "--tiny", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert thread_sweeps == [2, 1, 2, 1]  # fill the cache, one worker, two, the overhead sweep
    assert out["serial"]["runs"] == out["parallel"]["runs"] == 2 and out["overhead"]["runs"] == 3
    assert out["scene"] == "cases/default.toml, 16 points, t_end = 0.002 s, 2 runs (noise seeds)"
    assert _finite(out["ratio_wall"], out["ratio_span"], out["overhead"]["dask_gap_s"], out["overhead"]["task_fixed_s"])


@slow
def test_sweep_scaling_measure_on_a_local_cluster_of_worker_processes(tmp_path, monkeypatch):
    """The script's own cluster: run_sweep(workers=1) starts a LocalCluster whose worker is a process on 127.0.0.1."""
    import sweep_scaling

    monkeypatch.setenv("GRANPDE_CACHE_DIR", str(cache_dir()))  # main's default would be the checkout's own cache
    rec = sweep_scaling.measure(sweep_scaling.sweep_text(16, 0.002, 2, 0.002), 1, tmp_path / "serial")
    assert rec["workers"] == 1 and rec["runs"] == 2 and len(rec["pids"]) == 1 and rec["pids"][0] != os.getpid()
    assert rec["span_s"] > 0 and _finite(rec["gap_s"], rec["task_s_mean"]) and len(rec["setup_s"]) == 2


def test_sweep_scaling_sweep_text_parses():
    import sweep_scaling

    from granpde.sweep import parse_sweep

    spec = parse_sweep(sweep_scaling.sweep_text(16, 0.5, 3, 0.05))
    assert len(spec.points()) == 3


# ------------------------------------------------------------ compile profile
def test_compile_profile_runs_granpde_and_leaves_no_listener(tmp_path, capsys):
    import compile_profile
    from numba.core import event

    before = len(event._registered["numba:compile"])
    compile_profile._rows.clear()
    code = compile_profile.main(["run", str(CASES / "default.toml"), "-o", str(tmp_path / "o.nc"), "-q",
                                 "--set", "domain.points=32", "--set", "output.t_end=0.004",
                                 "--set", "output.interval=0.002"])
    assert code == 0 and (tmp_path / "o.nc").exists()
    out = capsys.readouterr().out
    assert out.startswith("imports ") and "compilations)" in out and "exclusive inclusive count function" in out
    assert "top level (inclusive, finished at):" in out
    assert len(event._registered["numba:compile"]) == before


# ------------------------------------------------------------ Dedalus peer
def test_dedalus_plug_errors_and_resampling_without_dedalus():
    import dedalus_plug as dp
    import work_precision as wp

    case, u = wp.saturated_plug_state()
    ref = u.copy()
    ref[2] *= 1.001
    # the peer's error measure is work_precision's, without compiling a model
    assert dp.rel_error(case, u, ref) == pytest.approx(wp.rel_error(case, u, ref), rel=1e-12)
    fe = dp.field_errors(case, u, ref)
    assert fe["p"] == fe["v"] == 0.0 and fe["c"] == pytest.approx(dp.rel_error(case, u, ref))
    # Fourier interpolation onto a finer grid of cell centres is exact for a resolved wave
    n, m = 32, 64
    z = lambda k: (np.arange(k) + 0.5) / k  # noqa: E731
    wave = np.array([np.cos(2 * np.pi * 3 * z(n)) + 0.5 * np.sin(2 * np.pi * 5 * z(n))] * 3)
    fine = dp.resample(wave, m)
    assert np.allclose(fine, np.cos(2 * np.pi * 3 * z(m)) + 0.5 * np.sin(2 * np.pi * 5 * z(m)), atol=1e-12)
    spec = dp.spec_for(case, u, "SBDF2", 10)
    assert spec["N"] == 256 and spec["dt"] == pytest.approx(case.output.t_end / 10) and set(spec["constants"]) == set(dp.NAMES)
    assert np.allclose(np.array(spec["w0"]) + case.v0, u[1]) and dp.spec_for(case, u, "RK443", 10, points=512)["N"] == 512


def test_dedalus_scripts_report_a_missing_dedalus(tmp_path, monkeypatch, capsys):
    """Without Dedalus: dedalus_plug.py says how to install it; a solve in a Python without it is a failed record."""
    import dedalus_plug as dp
    import work_precision as wp

    monkeypatch.setattr(wp, "dedalus_python", lambda: None)
    assert dp.main(["--quick"]) == 1
    assert "setup_dedalus.sh" in capsys.readouterr().err
    if __import__("importlib").util.find_spec("dedalus") is not None:
        pytest.skip("Dedalus is installed here")
    case, u = wp.saturated_plug_state()
    rec = dp.dedalus_plug_solve(case, u, "SBDF2", 2, sys.executable)
    assert rec["ok"] is False and "dedalus" in rec["failure"]
    growth = wp.growth_scene(points=32).with_overrides({"output.t_end": 0.01, "output.interval": 0.01})
    rec = wp.dedalus_solve(growth, "SBDF2", 2, sys.executable)
    assert rec["ok"] is False and "dedalus" in rec["failure"]


@slow
def test_dedalus_growth_and_plug_train_scripts_run():
    pytest.importorskip("dedalus")
    import dedalus_plug as dp
    import work_precision as wp

    growth = wp.growth_scene(points=32).with_overrides({"output.t_end": 0.01, "output.interval": 0.01})
    rec = wp.dedalus_solve(growth, "SBDF2", 4, sys.executable)
    assert rec["ok"], rec.get("failure")
    assert rec["u"].shape == (2, 32) and np.all(np.isfinite(rec["u"]))
    case, u = wp.saturated_plug_state()
    rec = dp.dedalus_plug_solve(case, u, "SBDF2", 4, sys.executable, t_end=0.004)
    assert rec["ok"], rec.get("failure")
    assert rec["u"].shape == (3, 256) and dp.rel_error(case, rec["u"], u) < 0.1


# ------------------------------------------------------------ docs/make_gallery.py
def _make_gallery():
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        import make_gallery
    finally:
        sys.path.remove(str(ROOT / "docs"))
    return make_gallery


@slow
def test_make_gallery_writes_the_page_from_tiny_runs_it_reuses(tmp_path, granpde_inproc):
    """main() end to end: the runs it would make are made tiny beforehand in its work folder (it reuses a run
    whose file exists), so every plot, analysis command and the page itself are its own."""
    make_gallery = _make_gallery()
    work, docs = tmp_path / "work", tmp_path / "docs"
    work.mkdir()
    kd = ["--kD", "0:5:51", "--rows", "0"]
    pre = [["dispersion", "paper_fig3", *kd, "-o", work / "published.nc"],
           ["dispersion", "paper_fig3", "--set", "closure.wall_stress_sign=resistive", *kd, "-o", work / "resistive.nc"],
           ["verify", "growth_check", "--modes", "1,3", "--set", "domain.points=70", "--set", "output.t_end=0.05",
            "-o", work / "verify.nc"],
           ["run", "default", "-q", "--set", "domain.points=32", "--set", "output.t_end=0.004",
            "--set", "output.interval=0.002", "-o", work / "default.nc"],
           # the page plots 0-25 s and 40-60 s of the plug train: 60 s kept, on 32 points of 12.5 D
           ["run", "plug_train", "-q", "--set", "domain.points=32", "--set", "domain.length_over_D=12.5",
            "--set", "output.interval=0.5", "-o", work / "plug_train.nc"]]
    for args in pre:
        r = granpde_inproc(*args)
        assert r.returncode in (0, 1), r.stderr
    assert make_gallery.main(["--work", str(work), "--docs", str(docs)]) == 0
    page = (docs / "gallery.md").read_text()
    images = [line.split("](gallery/")[1].rstrip(")") for line in page.splitlines() if line.startswith("![")]
    assert len(images) == page.count("\n## ") == 8
    assert all((docs / "gallery" / name).stat().st_size > 0 for name in images)
    assert "granpde plot gallery_work/plug_train.nc --t 40:60 --frame comoving -o docs/gallery/plug_saturated_comoving.png" in page
    assert str(tmp_path) not in page  # the page quotes gallery_work/ and docs/gallery/, not this machine's folders
    g = make_gallery.Gallery(work, docs)
    with pytest.raises(SystemExit, match="failed"):
        g.granpde("run", "no_such_case")


def test_air_lag_scan_reproduces_the_stored_ends_and_a_tiny_bound_fit(tmp_path, capsys):
    """scan: two lags per size at the stored fit give the stored xi = 0 and near-lift rows (docs/plugs.md
    quotes their rises); bounds: one small search runs and keeps the lag in its range."""
    import air_lag_scan as als

    stored = json.loads((RESULTS / "air_lag_scan.json").read_text())
    als.main(["scan", str(RESULTS / "calibration_fit_1368_airlag.json"), "--steps", "2", "-o", str(tmp_path / "s.json")])
    rows = json.loads((tmp_path / "s.json").read_text())
    assert len(rows) == 4
    for d in (256e-6, 159e-6):
        got = [r for r in rows if r["grain_diameter"] == d]
        ref = [r for r in stored if r["grain_diameter"] == d]
        for g, r in zip(got, (ref[0], ref[-1])):
            assert g["air_lag"] == pytest.approx(r["air_lag"], rel=1e-12, abs=1e-15)
            assert g["rise_D"] == pytest.approx(r["rise_D"], rel=1e-9)
    # docs/plugs.md: +0.89 -> +3.14 D at 256 um, +0.31 -> +0.69 D at 159 um; the lag steepens the rise
    rise = {d: [r["rise_D"] for r in stored if r["grain_diameter"] == d] for d in (256e-6, 159e-6)}
    assert [round(rise[256e-6][0], 2), round(rise[256e-6][-1], 2)] == [0.89, 3.14]
    assert [round(rise[159e-6][0], 2), round(rise[159e-6][-1], 2)] == [0.31, 0.69]
    assert all(np.diff(v).min() > 0 for v in rise.values())
    capsys.readouterr()
    (row,) = als.bounds([0.5], search={"grid_points": 2, "starts": 1, "max_evaluations": 6})
    assert 0.0 <= row["params"]["physics.air_lag"] <= 0.5 and 0 <= row["within_sigma"] <= 6
    assert "air_lag in [0, 0.5]" in capsys.readouterr().out
