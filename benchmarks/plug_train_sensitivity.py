"""How well posed is "error <= 1e-6 at t = 60 s" for cases/plug_train.toml?  References at several tolerances.

Usage::

    python benchmarks/plug_train_sensitivity.py --rtols 1e-7,1e-8,1e-9,1e-10 --out benchmarks/results/plug_train_sensitivity.json

Runs ``cases/plug_train.toml`` (60 s, N = 256, from its 0.1 % white noise)
with rodas4 at each rtol (atol = rtol / 1000; one output at t_end, so no I/O)
through ``work_precision.solve`` (the path of ``granpde run``), and reports for each final state its
perturbation-norm difference (``work_precision.rel_error``) to the tightest
run, to every other run, and to the rtol-1e-9 state kept in
``benchmarks/results/plug_train_saturated.npz``; with the CPU time
(``time.process_time``, single-threaded) and the step counts.  The
difference between the two tightest runs is the accuracy the references
themselves have; a run whose difference to the tightest is below 1e-6 meets
the issue's error target.  The final states are kept in ``--states`` (npz).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import work_precision as wp

from granpde import load_case
from granpde.jsonio import write_json


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rtols", default="1e-6,1e-7,1e-8,1e-9,1e-10")
    ap.add_argument("--t-end", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--states", type=Path, default=None, help="npz of the final states (default: next to --out)")
    args = ap.parse_args(argv)
    base = load_case(wp.ROOT / "cases" / "plug_train.toml")
    runs = []
    for rtol in (float(r) for r in args.rtols.split(",")):
        case = base.with_overrides({"output.t_end": args.t_end, "output.interval": args.t_end})
        load0 = os.getloadavg()[0]
        t = time.process_time()
        got = wp.solve(case, "rodas4", rtol=rtol, atol=rtol * 1e-3)
        cpu = time.process_time() - t
        if not got.get("ok"):
            raise SystemExit(f"rtol {rtol:g}: {got.get('failure')}")
        rec = {"rtol": rtol, "cpu_s": cpu, "wall_s": got["wall"], "load": [load0, os.getloadavg()[0]],
               "steps": got["steps"], "u": got["u"]}
        runs.append(rec)
        wp.log(f"  rtol {rtol:g}: cpu {cpu:.1f} s, wall {rec['wall_s']:.1f} s, {rec['steps']} steps, load {rec['load']}")
    sat = wp.saturated_plug_state()
    tight = min(runs, key=lambda r: r["rtol"])
    for r in runs:
        r["difference_to_tightest"] = wp.rel_error(base, r["u"], tight["u"])
        r["differences"] = {f"{o['rtol']:g}": wp.rel_error(base, r["u"], o["u"]) for o in runs if o is not r}
        if sat is not None and args.t_end == wp.SATURATED_T:
            r["difference_to_saturated_npz"] = wp.rel_error(base, r["u"], sat[1])
    states = args.states or (args.out.with_suffix(".npz") if args.out else None)
    if states is not None:
        np.savez(states, **{f"rtol_{r['rtol']:g}": r["u"] for r in runs})
    out = {"t_end": args.t_end, "runs": [{k: v for k, v in r.items() if k != "u"} for r in runs]}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.out, out, default=float)
    print(json.dumps(out, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
