"""Every solver of granpde.solvers.SOLVERS on every hard case (cases/hard/).

Each (solver, case) runs in its own subprocess (a hung or crashing solver
cannot take the table down; ``--timeout`` bounds each), with the case's
short overrides (the ones tests/test_hard_cases.py uses) or, with
``--full``, the case file as it is; ``solver.name`` is replaced, everything
else (tolerances, ``solver.dt``) is kept.  The outcome is judged by the same
check as the test (``tests.test_hard_cases.verify``):

- ``pass``: completed and passed the case's stated check, or stopped with
  the case's documented diagnosis;
- ``check failed``: ran, but the check (or the expected diagnosis) failed;
- ``refused``: the solver declined before starting (e.g. ``solver.dt`` above
  its stability limit);
- ``error``: an exception escaped ``simulate`` (a bug: should not happen);
- ``timeout``: still running after ``--timeout`` seconds (killed).

Usage::

    python benchmarks/hard_cases.py [--solvers a,b] [--cases x,y] [--full]
        [--timeout 300] [--json results.json]
    python benchmarks/hard_cases.py --report results.json [more.json ...]

Prints a Markdown table (wall time of ``simulate`` in s, the step used, the
outcome and how a failure was reported).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from granpde.jsonio import write_json

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def run_one(solver: str, name: str, full: bool) -> dict:
    """Run one (solver, case) in this process; return the result record."""
    import numpy as np

    from granpde.run import RunStopped, simulate
    from granpde.solvers import SolverError
    from tests.test_hard_cases import HARD, HARD_CASES, load_case, verify

    spec = HARD_CASES[name]
    ovr = {} if full else dict(spec.short)
    ovr["solver.name"] = solver
    case = load_case(HARD / f"{name}.toml", ovr)
    rec = {"solver": solver, "case": name, "full": full}
    start = time.perf_counter()
    message, ds = None, None
    try:
        ds = simulate(case)
    except RunStopped as err:
        message, ds = str(err), err.dataset
    except SolverError as err:
        rec.update(outcome="refused", report=str(err), wall=time.perf_counter() - start)
        return rec
    except Exception as err:
        rec.update(outcome="error", report=f"{type(err).__name__}: {err}", wall=time.perf_counter() - start)
        return rec
    rec["wall"] = time.perf_counter() - start
    if ds is not None:
        dt = ds.attrs.get("solver_dt")
        rec["dt"] = dt
        rec["t_final"] = float(ds.time[-1])
        if isinstance(dt, (float, np.floating)):
            rec["steps"] = int(round((rec["t_final"] - float(ds.time[0])) / dt))
    rec["report"] = message or "completed"
    try:
        verify(name, case, ds, message, full=full)
        rec["outcome"] = "pass"
    except AssertionError as err:
        rec["outcome"] = "check failed"
        rec["check"] = str(err).strip().splitlines()[0][:160] if str(err).strip() else "assertion"
    return rec


def run_subprocess(solver: str, name: str, full: bool, timeout: float) -> dict:
    args = [sys.executable, __file__, "--one", solver, name] + (["--full"] if full else [])
    start = time.perf_counter()
    try:
        r = subprocess.run(args, capture_output=True, text=True, timeout=timeout,
                           env={**os.environ, "PYTHONWARNINGS": "ignore"})
    except subprocess.TimeoutExpired:
        return {"solver": solver, "case": name, "full": full, "outcome": "timeout", "wall": timeout,
                "report": f"killed after {timeout:g} s"}
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode != 0 or not lines:
        tail = (r.stderr.strip().splitlines() or ["no output"])[-1]
        return {"solver": solver, "case": name, "full": full, "outcome": "error", "report": tail[:200],
                "wall": time.perf_counter() - start}
    rec = json.loads(lines[-1])
    rec["process_wall"] = time.perf_counter() - start
    return rec


def _fmt_dt(rec) -> str:
    dt = rec.get("dt")
    if dt is None:
        return ""
    return f"{dt:.3g}" if isinstance(dt, float) else str(dt)


def table(results: list[dict]) -> str:
    lines = ["| solver | case | outcome | wall s | dt s | steps | report |", "|---|---|---|---|---|---|---|"]
    for r in results:
        report = r.get("report", "")
        if r.get("outcome") == "check failed":
            report = f"{report}; check: {r.get('check', '')}"
        report = report.replace("|", "/")
        if len(report) > 150:
            report = report[:147] + "..."
        wall = r.get("wall")
        lines.append(
            f"| {r['solver']} | {r['case']} | {r['outcome']} | {'' if wall is None else f'{wall:.2f}'} | "
            f"{_fmt_dt(r)} | {r.get('steps', '')} | {report} |"
        )
    return "\n".join(lines)


def summary(results: list[dict]) -> str:
    """Per solver: how many cases pass, and which do not."""
    by = {}
    for r in results:
        by.setdefault(r["solver"], []).append(r)
    lines = ["| solver | pass | not passing |", "|---|---|---|"]
    for solver, recs in by.items():
        ok = sum(r["outcome"] == "pass" for r in recs)
        bad = ", ".join(f"{r['case']} ({r['outcome']})" for r in recs if r["outcome"] != "pass")
        lines.append(f"| {solver} | {ok}/{len(recs)} | {bad or '-'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--solvers", help="comma-separated (default: all of SOLVERS)")
    p.add_argument("--cases", help="comma-separated hard-case names (default: all)")
    p.add_argument("--full", action="store_true", help="the case files as they are (default: short versions)")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds per run")
    p.add_argument("--json", help="write the records here")
    p.add_argument("--report", nargs="+", metavar="JSON", help="print the tables of earlier --json files (merged)")
    p.add_argument("--one", nargs=2, metavar=("SOLVER", "CASE"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.one:
        print(json.dumps(run_one(args.one[0], args.one[1], args.full)), flush=True)
        return 0
    if args.report:
        results = [r for f in args.report for r in json.loads(Path(f).read_text())["results"]]
        print(summary(results))
        print()
        print(table(results))
        return 0
    from granpde.solvers import SOLVERS
    from tests.test_hard_cases import HARD_CASES

    solvers = args.solvers.split(",") if args.solvers else list(SOLVERS)
    cases = args.cases.split(",") if args.cases else list(HARD_CASES)
    load = os.getloadavg()
    results = []
    for solver in solvers:
        for name in cases:
            rec = run_subprocess(solver, name, args.full, args.timeout)
            results.append(rec)
            print(f"# {solver} {name}: {rec['outcome']} ({rec.get('wall', 0):.1f} s)", file=sys.stderr, flush=True)
            if args.json:  # after every run, so that a long table survives an interruption
                write_json(args.json, {"load_before": load, "load_after": os.getloadavg(), "results": results})
    print(f"load average (1, 5, 15 min) before: {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}, "
          f"after: {' '.join(f'{x:.1f}' for x in os.getloadavg())}; {os.cpu_count()} cores\n")
    print(summary(results))
    print()
    print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
