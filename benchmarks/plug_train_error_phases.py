"""Where the error of cases/plug_train.toml comes from: the error against a reference along the 60 s, per setting.

Usage::

    python benchmarks/plug_train_error_phases.py rodas4:state:1e-6 rodas5p:perturbation:1e-6 \
        rodas5p:state:1e-6:nohold --out benchmarks/results/issue17_s4_error_phases.json

Each setting is ``method:error_norm:rtol[:nohold]`` (atol = rtol / 1000;
``nohold``: without :meth:`granpde.solvers.sparsity.SparseJacobian.hold`,
the projection onto the held grain flux).  The shipped case (N = 256, from
its 0.1 % white noise) is run to each time of ``TIMES`` by one stepper
(``RosenbrockSolver.make_stepper``, the path of ``granpde run`` without
I/O); at each time the perturbation-norm difference
(``work_precision.rel_error``) to a reference trajectory is printed with the
step count and the drift of <c v>.  The reference is rodas4 at rtol 1e-9
(state norm, held flux; ~80 s of CPU), kept in ``--reference`` (npz; a file
there for other times, e.g. the shipped 60 s one under a shorter ``--t-end``,
is used only if its times match and is never overwritten); its
final state is 1.4e-7 from the rtol-1e-10 run of
``plug_train_sensitivity.py`` (session 3), the accuracy of this
measurement.  The final state is also compared with that rtol-1e-10 run when
``benchmarks/results/issue17_s3_plug_train_sensitivity.npz`` exists.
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
from granpde.model import GranularFlowPDE
from granpde.solvers import sparsity
from granpde.solvers.rodas4 import RosenbrockSolver

TIMES = (0.001, 0.01, 0.1, 0.5, 1, 2, 3, 5, 7.5, 10, 12.5, 15, 20, 25, 30, 40, 50, 60)
RESULTS = wp.ROOT / "benchmarks" / "results"


def trajectory(case, method, norm, rtol, hold=True, times=TIMES):
    """States at ``times`` (array (len(times), n_fields, N)), cumulative steps, CPU seconds."""
    model = GranularFlowPDE(case)
    state = model.initial_state()
    solver = RosenbrockSolver(model, rtol=rtol, atol=rtol * 1e-3, method=method, error_norm=norm)
    stepper = solver.make_stepper(state)
    keep = sparsity.SparseJacobian.hold
    if not hold:
        sparsity.SparseJacobian.hold = lambda self, u, u_new: u_new
    try:
        t, snaps, steps = 0.0, [], []
        cpu = time.process_time()
        for T in times:
            stepper(state, t, T)
            t = T
            snaps.append(state.data.copy())
            steps.append(solver.info["steps"])
        cpu = time.process_time() - cpu
    finally:
        sparsity.SparseJacobian.hold = keep
    return np.array(snaps), steps, cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("settings", nargs="+", help="method:error_norm:rtol[:nohold]")
    ap.add_argument("--t-end", type=float, default=60.0)
    ap.add_argument("--reference", type=Path, default=RESULTS / "plug_train_reference_trajectory.npz")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    times = tuple(t for t in TIMES if t <= args.t_end)
    base = load_case(wp.ROOT / "cases" / "plug_train.toml")
    case = base.with_overrides({"output.t_end": times[-1], "output.interval": times[-1]})
    if args.reference.exists() and tuple(np.load(args.reference)["times"]) == times:
        ref = np.load(args.reference)["u"]
    else:
        wp.log("reference trajectory: rodas4 at rtol 1e-9 (about 80 s of CPU)")
        ref, steps, cpu = trajectory(case, "rodas4", "state", 1e-9, times=times)
        if args.reference.exists():  # another span's reference (the shipped 60 s one by default): kept
            wp.log(f"  {args.reference} holds other times: not overwritten")
        else:
            np.savez(args.reference, times=times, u=ref, steps=steps, cpu=cpu)
    final = RESULTS / "issue17_s3_plug_train_sensitivity.npz"
    final = np.load(final)["rtol_1e-10"] if final.exists() and times[-1] == 60.0 else None
    out = []
    for spec in args.settings:
        method, norm, rtol, *rest = spec.split(":")
        hold = "nohold" not in rest
        load0 = os.getloadavg()[0]
        snaps, steps, cpu = trajectory(case, method, norm, float(rtol), hold, times)
        errs = [wp.rel_error(case, snaps[i], ref[i]) for i in range(len(times))]
        flux = [float(np.mean(s[2] * s[1])) for s in snaps]
        rec = {"setting": spec, "method": method, "error_norm": norm, "rtol": float(rtol), "hold": hold, "cpu_s": cpu,
               "load": [load0, os.getloadavg()[0]], "times": list(times), "steps": steps, "error": errs,
               "flux_drift": (flux[-1] - flux[0]) / flux[0]}
        if final is not None:
            rec["final_error_vs_rtol_1e-10"] = wp.rel_error(case, snaps[-1], final)
        wp.log(f"{spec}: {steps[-1]} steps, cpu {cpu:.1f} s, final error {errs[-1]:.2e}, <cv> drift {rec['flux_drift']:.1e}")
        wp.log("  " + " ".join(f"{t:g}:{e:.1e}" for t, e in zip(times, errs)))
        out.append(rec)
    if args.out:
        write_json(args.out, out, default=float)
    print(json.dumps(out, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
