"""The banded LU of rodas4 against scipy's LAPACK and SuperLU, on the saturated plug train (N = 256).

Usage::

    python benchmarks/banded_vs_lapack.py [--rounds 2] [--calls 200]

The band part B of ``shift I - J`` (cell-major ordering, half-width 8) is
factored and solved by LAPACK's ``dgbtrf``/``dgbtrs`` (through scipy) and by
the compiled ``band_lu``/``band_solve`` of :mod:`granpde.solvers.banded`;
SuperLU factors the whole periodic matrix.  CPU time per call (best of 7
batches, two rounds), so that the other processes of a shared machine
disturb it less than wall time.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack
from scipy.sparse.linalg import splu

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import work_precision as wp

from granpde.model import GranularFlowPDE
from granpde.solvers.banded import band_lu, band_solve
from granpde.solvers.sparsity import SparseJacobian


def best(fn, n=200):
    fn()
    times = []
    for _ in range(7):
        t0 = time.process_time()
        for _ in range(n):
            fn()
        times.append((time.process_time() - t0) / n)
    return min(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=2, help="timing rounds (default 2)")
    ap.add_argument("--calls", type=int, default=200, help="calls per batch (default 200; SuperLU a quarter)")
    args = ap.parse_args(argv)
    calls, lu_calls = args.calls, max(1, args.calls // 4)
    case, u = wp.saturated_plug_state()
    model = GranularFlowPDE(case)
    jac = SparseJacobian(model, central=False)
    jac.evaluate(u)
    kl = ku = jac.banded.kl
    shift = 4e3
    nf, n = jac.shape
    m = nf * n
    J = sp.csc_matrix((jac.data, jac.pattern.indices, jac.pattern.indptr), shape=jac.pattern.shape).toarray()
    cm = (np.arange(m) % n) * nf + np.arange(m) // n
    P = np.argsort(cm)
    M = (shift * np.eye(m) - J)[P][:, P]  # cell-major, periodic
    i, j = np.indices(M.shape)
    B = np.where(np.abs(i - j) <= kl, M, 0.0)
    ab_lapack = np.zeros((2 * kl + ku + 1, m), order="F")
    ab_mine = np.zeros((m, 2 * kl + ku + 1))
    for r in range(m):
        for c in range(max(0, r - kl), min(m, r + ku + 1)):
            ab_lapack[kl + ku + r - c, c] = B[r, c]
            ab_mine[c, kl + ku + r - c] = B[r, c]
    b = np.random.default_rng(0).standard_normal(m)
    lu, piv, _ = lapack.dgbtrf(ab_lapack, kl, ku)
    ipiv = np.zeros(m, dtype=np.int64)
    factored = ab_mine.copy()
    band_lu(factored, kl, ku, ipiv)
    x1, _ = lapack.dgbtrs(lu, kl, ku, b, piv)
    x2 = b.copy()
    band_solve(factored, kl, ku, ipiv, x2)
    print(f"N = {n}, half-width {kl}: LAPACK and compiled solutions differ by {np.abs(x1 - x2).max() / np.abs(x1).max():.1e}")
    Ms = sp.csc_matrix(M)
    for _ in range(args.rounds):
        res = {
            "lapack_dgbtrf_us": best(lambda: lapack.dgbtrf(ab_lapack, kl, ku), calls),
            "lapack_dgbtrs_us": best(lambda: lapack.dgbtrs(lu, kl, ku, b, piv), calls),
            "band_lu_us (incl. copy)": best(lambda: band_lu(ab_mine.copy(), kl, ku, ipiv), calls),
            "band_solve_us (incl. copy)": best(lambda: band_solve(factored, kl, ku, ipiv, b.copy()), calls),
            "superlu_factor_periodic_us": best(lambda: splu(Ms, permc_spec="NATURAL"), lu_calls),
        }
        print({k: round(v * 1e6, 1) for k, v in res.items()})


if __name__ == "__main__":
    main()
