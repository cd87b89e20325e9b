"""CPU seconds to build (compile, on a cold cache) the plug train's rhs module, then its analytic and its
coloured forward-difference Jacobian, each with one evaluation.

Usage (cold: empty caches of its own)::

    GRANPDE_CACHE_DIR=/tmp/cold/g NUMBA_CACHE_DIR=/tmp/cold/n python benchmarks/jacobian_compile_time.py [--points N]
"""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granpde import load_case
from granpde.model import GranularFlowPDE
from granpde.solvers.sparsity import SparseJacobian


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=None, help="domain.points (default: the case's, 256)")
    args = ap.parse_args(argv)
    case = load_case(ROOT / "cases" / "plug_train.toml", {"domain.points": args.points} if args.points else None)
    t = time.process_time()
    m = GranularFlowPDE(case)
    u = m.initial_data()
    m.kernels.rhs(u, m.prm, m.mult, m.dz)
    print("rhs module", time.process_time() - t)
    t = time.process_time()
    SparseJacobian(m, method="analytic").evaluate(u)
    print("analytic jac", time.process_time() - t)
    t = time.process_time()
    SparseJacobian(m, method="forward").evaluate(u)
    print("fd jac", time.process_time() - t)
    return 0


if __name__ == "__main__":
    sys.exit(main())
