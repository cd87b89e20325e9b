"""CPU time per call of rodas4's parts on the saturated plug train: rhs, the Jacobian (analytic and coloured forward
differences), the banded factorisation with the bordered block and Sherman-Morrison, one solve.

Usage::

    python benchmarks/jacobian_cost.py [--points 256,1024,4096] [--json]

CPU time (``time.process_time``, best of 5 repeats) rather than wall time,
so that a loaded machine inflates the numbers less; the Jacobian is also
given in units of one rhs evaluation of the same run.  State: the
saturated train of ``benchmarks/results/plug_train_saturated.npz`` at
N = 256, interpolated (periodic, linear) to the other N.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granpde import load_case
from granpde.model import GranularFlowPDE
from granpde.solvers.sparsity import SparseJacobian


def cpu_us(fn, number):
    return min(timeit.Timer(fn, timer=time.process_time).repeat(number=number, repeat=5)) / number * 1e6


def saturated(n):
    d = np.load(ROOT / "benchmarks" / "results" / "plug_train_saturated.npz")
    u = np.array([d["p"], d["v"], d["c"]])
    m = u.shape[1]
    x = np.arange(n) * m / n
    return np.array([np.interp(x, np.arange(m + 1), np.r_[row, row[0]]) for row in u])


def row(n):
    case = load_case(ROOT / "cases" / "plug_train.toml").with_overrides({"domain.points": n})
    model = GranularFlowPDE(case)
    u = saturated(n)
    k, prm, mult, dz = model.kernels, model.prm, model.mult, model.dz
    num = max(5, 50 * 256 // n)
    out = {"N": n, "rhs_us": cpu_us(lambda: k.rhs(u, prm, mult, dz), 4 * num)}
    for method in ("analytic", "forward"):
        jac = SparseJacobian(model, method=method)
        out[f"jacobian_{method}_us"] = cpu_us(lambda jac=jac: jac.evaluate(u), num)
        out[f"jacobian_{method}_rhs"] = out[f"jacobian_{method}_us"] / out["rhs_us"]
    jac.evaluate(u)
    g = jac.forcing_row(u)
    solve = jac.solver(4e3, g)
    b = np.random.default_rng(0).standard_normal(u.size)
    out["factor_us"] = cpu_us(lambda: jac.solver(4e3, g), num)
    out["solve_us"] = cpu_us(lambda: solve(b), 4 * num)
    out["colours"] = jac.n_colours
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", default="256,1024,4096")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = [row(int(n)) for n in args.points.split(",")]
    rec = {"rows": rows, "load_average": os.getloadavg()[0]}
    if args.json:
        print(json.dumps(rec))
    else:
        for r in rows:
            print(f"N = {r['N']:5d}: rhs {r['rhs_us']:8.1f} us, analytic Jacobian {r['jacobian_analytic_us']:8.1f} us "
                  f"({r['jacobian_analytic_rhs']:.1f} rhs), forward differences {r['jacobian_forward_us']:8.1f} us "
                  f"({r['jacobian_forward_rhs']:.1f} rhs, {r['colours']} colours), factor + Sherman-Morrison "
                  f"{r['factor_us']:8.1f} us, solve {r['solve_us']:7.1f} us")
        print(f"load average {rec['load_average']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
