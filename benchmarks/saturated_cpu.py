"""CPU-time work-precision on the saturated plug train (1 s window): rodas4 with the analytic and the forward-difference
Jacobian, scipy's BDF; for a machine whose load makes wall times meaningless.

Usage::

    python benchmarks/saturated_cpu.py [--json] [--rk45] [--no-forward] [--window T]

Each solve goes through ``work_precision.solve`` (the path of ``granpde
run``) and is timed with ``time.process_time`` (this process's CPU time:
every solver here is single-threaded) after one warm-up solve of the same
setting (``--rk45``: also py-pde's adaptive RK45 at rtol 1e-8, one solve,
which includes py-pde's compilation of its stepper, as in the quick
benchmark's wall times).  Errors against ``work_precision.reference(kind="saturated_quick")``
(rodas4 at rtol 1e-10, central differences).  The time at 1e-6 is
``work_precision.time_at_target`` on the CPU times.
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

SETTINGS = [("rodas4", {"rtol": r, "atol": r * 1e-3, "jacobian": j}) for j in ("auto", "forward") for r in (1e-6, 3e-7)]
SETTINGS += [("scipy-bdf", {"rtol": 1e-8, "atol": 1e-11})]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--rk45", action="store_true", help="also py-pde's RK45 at rtol 1e-8 (~30 s of CPU idle)")
    ap.add_argument("--no-forward", action="store_true", help="leave out rodas4 with forward differences")
    ap.add_argument("--window", type=float, default=None,
                    help="s of flow from the saturated state (default: work_precision.SATURATED_WINDOW, 1 s)")
    args = ap.parse_args(argv)
    todo = [s for s in SETTINGS if not (args.no_forward and s[1].get("jacobian") == "forward")]
    if args.rk45:
        todo.append(("pypde-rk45", {"rtol": 1e-8}))
    load0 = os.getloadavg()[0]
    case, u0 = wp.saturated_plug_state()
    if args.window is not None:
        case = case.with_overrides({"output.t_end": args.window, "output.interval": args.window})
    ref, info = wp.reference(case, 0, "saturated_quick", initial=u0)
    runs = []
    for name, settings in todo:
        if name.startswith("rodas4"):
            wp.solve(case, name, initial=u0, **settings)  # warm-up (caches, per-process layouts)
        t = time.process_time()
        rec = wp.solve(case, name, initial=u0, **settings)
        rec["cpu"] = time.process_time() - t
        rec["error"] = wp.rel_error(case, rec.pop("u"), ref)
        rec["label"] = f"{name} {settings.get('jacobian', '')}".strip()
        runs.append(rec)
        wp.log(f"  {rec['label']:16s} {json.dumps(settings)}: cpu {rec['cpu']:.3g} s, wall {rec['wall']:.3g} s, "
               f"steps {rec['steps']}, error {rec['error']:.2e}")
    at = {}
    for label in dict.fromkeys(r["label"] for r in runs):
        at[label] = wp.time_at_target([r for r in runs if r["label"] == label], key="cpu")
    out = {"cpu_at_1e-6": at, "runs": runs, "reference": info, "load": [load0, os.getloadavg()[0]],
           "bdf_over_rodas4": at["scipy-bdf"] / at["rodas4 auto"] if at.get("rodas4 auto") and at.get("scipy-bdf") else None,
           "forward_over_analytic": at["rodas4 forward"] / at["rodas4 auto"] if at.get("rodas4 auto") and at.get("rodas4 forward") else None,
           "rk45_over_rodas4": at["pypde-rk45"] / at["rodas4 auto"] if at.get("rodas4 auto") and at.get("pypde-rk45") else None}
    print(json.dumps(out, default=float) if args.json else json.dumps({k: out[k] for k in ("cpu_at_1e-6", "bdf_over_rodas4", "rk45_over_rodas4", "forward_over_analytic", "load")}, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
