"""Semi-discrete vs continuous growth rate of a case as the grid is refined.

For grid modes n = 1, 2, 4 of the case's domain (inside the unstable band of
cases/paper_fig3.toml) prints, per scheme, the error of the fastest-growing
branch's omega_i on N = 100 ... 1600 points and the observed order
log2(e_N / e_2N).

Usage::

    python benchmarks/linear_convergence.py [cases/paper_fig3.toml] [--points 100,200,400,800,1600]
"""

from __future__ import annotations

import argparse

import numpy as np

from granpde import linear, load_case


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("case", nargs="?", default="cases/paper_fig3.toml")
    ap.add_argument("--points", default="100,200,400,800,1600", help="grids N (default 100,200,400,800,1600)")
    args = ap.parse_args(argv)
    case = load_case(args.case)
    k = 2 * np.pi * np.array([1, 2, 4]) / case.length
    points = tuple(int(n) for n in args.points.split(","))
    exact = linear.dispersion(case, k)[0][0]
    print(f"case {case.name}: kD = {np.array2string(k * case.D, precision=4)}, omega_i = {np.array2string(exact.imag, precision=6)} 1/s")
    print(f"{'scheme':9s} " + " ".join(f"{'N=' + str(n):>10s}" for n in points) + "   observed orders")
    for scheme in ("upwind1", "upwind2", "centred", "spectral"):
        conv = linear.semidiscrete_convergence(case.with_overrides({"numerics.scheme": scheme}), k, points, branch=0)
        errs = " ".join(f"{e:10.3e}" for e in conv["growth_error"])
        orders = " ".join("   -" if not np.isfinite(o) else f"{o:5.3f}" for o in conv["growth_order"])
        print(f"{scheme:9s} {errs}   {orders}")
    print("errors: max over the three k of |omega_i(grid) - omega_i(continuous)|, 1/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
