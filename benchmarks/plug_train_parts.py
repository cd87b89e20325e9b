"""The plug-train parts of the quick benchmark in one process (issue 17), without the growth scenes.

Usage::

    python benchmarks/plug_train_parts.py --out benchmarks/results/issue17_s2_parts.json

Runs, from ``work_precision.py``: the saturated plug-train scene with the
quick settings (rodas4 at rtol 1e-6, 3e-7, 1e-7; scipy BDF at 1e-6, 1e-8;
py-pde RK45 at 1e-8 unless ``--no-rk45``; reference rodas4 at rtol 1e-10),
rodas4's cost per step
against its floor at N = 256 ... 8192, and ``granpde run`` of the shipped
default and plug-train cases (warm caches); ``--startup``: also the cold and
warm start-up of ``cases/default.toml`` (etdrk4, rk4 and rodas4 on the
plug train).  The load average is recorded between the parts.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import work_precision as wp

from granpde.jsonio import write_json


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--points", default="256,1024,4096,8192", help="N of the cost-per-step table")
    ap.add_argument("--startup", action="store_true", help="also cold and warm start-up")
    ap.add_argument("--no-rk45", action="store_true", help="leave out py-pde's RK45 (~450 s of CPU here)")
    args = ap.parse_args(argv)
    if args.no_rk45:
        sweeps = wp.sweeps
        wp.sweeps = lambda *a, **k: [(name, s) for name, s in sweeps(*a, **k) if name != "pypde-rk45"]
    t0 = time.perf_counter()
    rec = {"load_start": os.getloadavg()[0]}
    sat = wp.scene_saturated(True, 3, None, with_dedalus=False)["plug_train_saturated"]
    rec["plug_train_saturated"] = sat
    rec["load_after_saturated"] = os.getloadavg()[0]
    rows = wp.rosenbrock_cost_per_step(tuple(int(n) for n in args.points.split(",")))
    rec["rodas4_cost_per_step"] = rows
    rec["rodas4_cost_per_step_over_floor"] = max(r["rodas4_over_floor"] for r in rows)
    rec["load_after_costs"] = os.getloadavg()[0]
    rec.update(wp.shipped_runs())
    rec["load_after_shipped"] = os.getloadavg()[0]
    if args.startup:
        rec["startup"] = wp.startup(wp.ROOT / "cases" / "default.toml", cold=True)
        rec["startup_plug_train"] = wp.startup(wp.ROOT / "cases" / "plug_train.toml", solvers=("rodas4",), cold=True)
    rec["load_end"] = os.getloadavg()[0]
    rec["wall_s"] = time.perf_counter() - t0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, rec, default=float)
    print(json.dumps({"speedups": sat["speedups"] if sat else None, "time_at_target": sat["time_at_target"] if sat else None,
                      "plug_train_run_s": rec["plug_train_run_s"], "plug_train_run_error": rec["plug_train_run"].get("error"),
                      "default_run_s": rec["default_run_s"], "rodas4_cost_per_step_over_floor": rec["rodas4_cost_per_step_over_floor"],
                      "load": [rec["load_start"], rec["load_end"]]}, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
