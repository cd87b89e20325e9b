"""``granpde warm-up CASE [--set ...]``: compile a case's kernels and solver loops into the caches, run nothing.

The first run of a scene spends its first seconds in numba's compiler; a
warm-up does that part alone (a step of 1e-9 t_end, no output), so that the
run after it, or every run of a sweep, starts from the on-disk caches
(``$GRANPDE_CACHE_DIR`` or ``~/.cache/granpde``, and numba's caches next to
the generated modules and in the package's ``__pycache__``).  Nothing is
installed or written elsewhere.
"""

from __future__ import annotations

from ..run import warm_up
from .common import add_case_arguments, add_json_argument, load_from_args, print_json


def cmd_warm_up(args) -> int:
    case = load_from_args(args)
    rec = warm_up(case)
    if args.json:
        print_json(rec)
    else:
        state = "loaded from the cache" if rec["cached_before"] else "compiled"
        print(f"{case.name}: kernels and {case.solver.name} loops {state} in {rec['seconds']:.1f} s")
    return 0


def add_parser(sub):
    p = sub.add_parser("warm-up", help="compile a case's kernels into the caches (no run, no output)")
    add_case_arguments(p)
    add_json_argument(p, 'print {"cached_before": ..., "seconds": ...}')
    p.set_defaults(func=cmd_warm_up)
