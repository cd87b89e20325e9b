"""The long plug-train tube's Rosenbrock step (800 D, N = 4096): its parts, and steps from a stored state.

Usage::

    granpde run cases/plug_train.toml --set domain.length_over_D=800 --set domain.points=4096 \
        --set output.t_end=20 -o s20.nc -q
    python benchmarks/long_tube_step.py s20.nc --span 1 --save new.npy [--norm state]

The state is the last record of the netCDF file (or the case's initial
state without one).  Prints the CPU time (``time.process_time``, best of
several repeats) of each part of a step at h = 5 ms: the right-hand side,
the analytic Jacobian, the forcing's row, the banded factorisation and one
solve; then runs ``RosenbrockSolver.make_stepper`` (the path of ``granpde
run`` without I/O) over ``--span`` seconds from that state and prints the
steps and the CPU time per accepted step (rusage, user + system).
``--save``: the final state (``.npy``), so that two versions of the code
(e.g. one on ``PYTHONPATH``) can be compared to the bit (``--compare``).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def best(fn, repeats=7, inner=10, clock=time.process_time):
    fn()
    out = np.inf
    for _ in range(repeats):
        t0 = clock()
        for _ in range(inner):
            fn()
        out = min(out, (clock() - t0) / inner)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("state", nargs="?", help="netCDF output whose last record is the start state")
    ap.add_argument("--span", type=float, default=1.0, help="physical seconds to step (default 1)")
    ap.add_argument("--norm", default=None, help="solver.error_norm (default: the case's)")
    ap.add_argument("--save", type=Path, default=None, help="write the final state here (.npy)")
    ap.add_argument("--compare", type=Path, default=None, help="a saved final state to compare with")
    ap.add_argument("--no-parts", action="store_true", help="only the stepping")
    ap.add_argument("--points", type=int, default=4096, help="domain.points (default 4096)")
    ap.add_argument("--length-over-d", type=float, default=800.0, help="domain.length_over_D (default 800)")
    ap.add_argument("--threads", type=int, default=1, help="solver.threads (default 1); > 1: wall times too")
    args = ap.parse_args(argv)

    import granpde
    from granpde import load_case
    from granpde.model import GranularFlowPDE
    from granpde.solvers.rodas4 import TABLEAUS, RosenbrockSolver, parallel_kernels
    from granpde.solvers.sparsity import SparseJacobian

    case = load_case(ROOT / "cases" / "plug_train.toml").with_overrides(
        {"domain.length_over_D": args.length_over_d, "domain.points": args.points})
    if args.norm:
        case = case.with_overrides({"solver.error_norm": args.norm})
    model = GranularFlowPDE(case)
    if args.state:
        import xarray as xr

        ds = xr.open_dataset(args.state, decode_times=False)
        u = np.ascontiguousarray(np.stack([ds[f].values[-1] for f in model.fields]), dtype=float)
    else:
        u = model.initial_data()
    method = case.solver.name
    print(f"granpde from {Path(granpde.__file__).parent}; {method}, error_norm {case.solver.error_norm}, "
          f"rtol {case.solver.rtol:g}", flush=True)
    if not args.no_parts:
        kern, prm, mult, dz = model.kernels, model.prm, model.mult, model.dz
        if args.threads > 1:
            import numba

            if "OMP_WAIT_POLICY" not in os.environ:  # as RosenbrockSolver (threads > 1)
                os.environ.setdefault("GOMP_SPINCOUNT", "100000")
            numba.set_num_threads(args.threads)
            kern = parallel_kernels(model)
        jac = SparseJacobian(model, method=case.solver.jacobian, parts=args.threads)
        jac.evaluate(u)
        f_loc = kern.rhs_local(u, prm, mult, dz)
        shift = 1.0 / (5e-3 * TABLEAUS[method]["gamma"])
        solve = jac.factor(shift)
        r = np.random.default_rng(0).standard_normal(u.size)
        parts = {"rhs": lambda: kern.rhs(u, prm, mult, dz), "jacobian": lambda: jac.evaluate(u),
                 "forcing_row": lambda: jac.forcing_row(u, None, f_loc), "factor": lambda: jac.factor(shift),
                 "solve": lambda: solve(r)}
        for name, fn in parts.items():
            if name == "solve":
                jac.factor(shift)
            if args.threads > 1:
                print(f"  {name:12s} {best(fn) * 1e6:8.1f} us CPU {best(fn, clock=time.perf_counter) * 1e6:8.1f} us wall",
                      flush=True)
            else:
                print(f"  {name:12s} {best(fn) * 1e6:8.1f} us", flush=True)
    solver = RosenbrockSolver(model, rtol=case.solver.rtol, atol=case.solver.atol, method=method,
                              error_norm=case.solver.error_norm, threads=args.threads)
    state = model.state_from_data(u.copy())
    stepper = solver.make_stepper(state)
    stepper(state, 0.0, 1e-4)  # compiled and warm
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    w0 = time.perf_counter()
    stepper(state, 1e-4, args.span)
    wall = time.perf_counter() - w0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    steps = solver.info["steps"]
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    print(f"  stepping {args.span:g} s: {steps} steps, {solver.info['rejected']} rejected, {cpu:.2f} s CPU "
          f"({r1.ru_stime - r0.ru_stime:.2f} system), {cpu / steps * 1e3:.2f} ms per step, "
          f"{r1.ru_minflt - r0.ru_minflt} page faults; wall {wall:.2f} s, {wall / steps * 1e3:.2f} ms per step, "
          f"load {os.getloadavg()[0]:.2f}")
    if args.save:
        np.save(args.save, state.data)
    if args.compare:
        other = np.load(args.compare)
        print(f"  against {args.compare}: identical to the bit: {np.array_equal(other, state.data)}; "
              f"max |difference| {np.abs(other - state.data).max():.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
