"""``granpde run CASE`` and ``granpde run --resume RUN.nc`` (:mod:`granpde.run`)."""

from __future__ import annotations

import sys

from ..parameters import CaseError
from ..run import RunStopped, resume, simulate
from ..solvers import SolverError
from .common import add_case_arguments, load_from_args


def cmd_run(args) -> int:
    if args.resume:
        if args.case or args.set or args.output:
            raise CaseError("--resume: give only the run file (the case is read from it)")
        out, done = args.resume, f"resumed and completed {args.resume}"

        def go():
            resume(out, progress=not args.quiet)

    else:
        if args.case is None:
            raise CaseError("run: give a CASE file (or --resume RUN.nc)")
        case = load_from_args(args)
        out, done = args.output or case.output_file, f"wrote {args.output or case.output_file}"

        def go():
            simulate(case, output=out, overwrite=args.overwrite, progress=not args.quiet)

    try:
        go()
    except (FileExistsError, SolverError) as err:  # e.g. solver.dt above the stability limit
        raise CaseError(str(err)) from None
    except RunStopped as err:
        print(f"granpde: {err}; states up to the last good output time are in {err.path}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(done)
    return 0


def add_parser(sub):
    p = sub.add_parser("run", help="integrate a case and write netCDF")
    add_case_arguments(p, optional=True)
    p.add_argument("--resume", metavar="RUN.nc", help="continue an unfinished run from its last stored state")
    p.add_argument("-o", "--output", help="netCDF output (default: output.file or CASE.nc)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)
