"""Sweep scaling: 8 equal runs on one worker against two, and the per-task overhead.

Usage::

    python benchmarks/sweep_scaling.py --json                 # the acceptance measurement (runs to t = 4 s)
    python benchmarks/sweep_scaling.py --t-end 0.5 --json     # ~1 s runs: the fixed costs dominate

How the numbers are taken
-------------------------
The scene is ``cases/default.toml`` (the paper's model, RK4) on ``--points``
points to ``--t-end`` s; the 8 runs differ only in ``initial.noise_seed``
(``[run] linear_prediction = false``), so they cost the same and are
separate runs.  Each sweep goes through :func:`granpde.sweep.run_sweep` as
``granpde sweep`` does: a LocalCluster of 1 or 2 worker processes is started,
one warm-up task compiles the kernels into the on-disk cache (a first,
unmeasured sweep has filled it, so it loads them), every worker then loads
them, the runs go, the cluster is closed.

- ``wall_s``: the whole sweep, cluster start and close included;
- ``span_s``: first run started to last run finished (from the records);
- ``ratio``: two-worker ``wall_s`` over one-worker ``wall_s`` (also for ``span_s``);
- per-task overhead: a sweep of ``--tiny`` runs of one output step on one
  worker; ``dask_gap_s`` = (span - sum of the tasks' own wall times)/(n - 1),
  the time between one task's end and the next one's start (scheduler, result
  transfer, the client's record write); ``task_fixed_s`` = the mean wall time
  of such a run inside its task (case rebuild, model, solver set-up, one step,
  diagnostics), what every run pays whatever its length.
- ``load``: ``os.getloadavg()`` before and after; the machine has 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def sweep_text(points: int, t_end: float, seeds: int, interval: float) -> str:
    return f"""
base = "{ROOT / 'cases' / 'default.toml'}"
[set]
"domain.points" = {points}
"output.t_end" = {t_end}
"output.interval" = {interval}
"initial.noise_amplitude" = 1e-4
[axes]
"initial.noise_seed" = {list(range(1, seeds + 1))}
[run]
linear_prediction = false
"""


def measure(text: str, workers: int, work: Path) -> dict:
    from granpde.sweep import parse_sweep, run_sweep

    spec = parse_sweep(text)
    start = time.perf_counter()
    res = run_sweep(spec, work, workers=workers, overwrite=True, progress=False)
    wall = time.perf_counter() - start
    recs = list(res.records.values())
    assert all(r["status"] == "complete" for r in recs), [r["message"] for r in recs]
    t0 = min(r["t_started"] for r in recs)
    t1 = max(r["t_finished"] for r in recs)
    tasks = [r["timing"]["total_s"] for r in recs]
    return {
        "workers": workers,
        "runs": len(recs),
        "wall_s": wall,
        "span_s": t1 - t0,
        "task_s_mean": sum(tasks) / len(tasks),
        "run_s_mean": sum(r["timing"]["run_s"] for r in recs) / len(recs),
        "setup_s": [r["timing"]["setup_s"] for r in sorted(recs, key=lambda r: r["t_started"])],
        "warmup_s": [w["compile_s"] for w in res.warmup],
        "worker_load_s": [w["compile_s"] for w in res.loads],
        "gap_s": (t1 - t0 - sum(tasks)) / max(len(recs) - 1, 1) if workers == 1 else None,
        "pids": sorted({r["pid"] for r in recs}),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=128)
    # 4 s: runs of ~8 s on an idle machine, a sweep's runs rather than its fixed costs (a second
    # worker's start and kernel load, ~4 s); --t-end 0.5 (~1 s runs) measures those costs
    ap.add_argument("--t-end", type=float, default=4.0, help="s of simulated time per run (default 4)")
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--tiny", type=int, default=16, help="runs in the overhead sweep")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    os.environ.setdefault("GRANPDE_CACHE_DIR", str(ROOT / ".cache" / "granpde"))
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        text = sweep_text(args.points, args.t_end, args.runs, args.t_end / 10)
        tiny = sweep_text(args.points, 1e-6, args.tiny, 1e-6)
        measure(sweep_text(args.points, 1e-6, 2, 1e-6), 2, tmp / "fill")  # fills the kernel cache, not measured
        serial = measure(text, 1, tmp / "serial")
        parallel = measure(text, 2, tmp / "parallel")
        over = measure(tiny, 1, tmp / "tiny")
    out = {
        "scene": f"cases/default.toml, {args.points} points, t_end = {args.t_end} s, {args.runs} runs (noise seeds)",
        "serial": serial,
        "parallel": parallel,
        "ratio_wall": parallel["wall_s"] / serial["wall_s"],
        "ratio_span": parallel["span_s"] / serial["span_s"],
        "overhead": {"runs": over["runs"], "dask_gap_s": over["gap_s"], "task_fixed_s": over["task_s_mean"],
                     "wall_s": over["wall_s"]},
        "load_before": load_before,
        "load_after": os.getloadavg(),
        "cpus": os.cpu_count(),
    }
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"{out['scene']}\n1 worker:  wall {serial['wall_s']:.2f} s, span {serial['span_s']:.2f} s\n"
              f"2 workers: wall {parallel['wall_s']:.2f} s, span {parallel['span_s']:.2f} s\n"
              f"ratio: wall {out['ratio_wall']:.3f}, span {out['ratio_span']:.3f}\n"
              f"per task: dask gap {over['gap_s']:.3f} s, fixed cost in the task {over['task_s_mean']:.3f} s\n"
              f"load average before {load_before}, after {out['load_after']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
