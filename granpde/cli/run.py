"""``granpde run CASE`` and ``granpde run --resume RUN.nc`` (:mod:`granpde.run`).

Exit status: 0 complete; 1 stopped early (non-physical state, solver
failure; the file keeps what was computed); 2 invalid input or refused by
the pre-flight check; 130 / 143 interrupted by SIGINT / SIGTERM (the file
``OUT.nc.part`` keeps every output time reached; ``--resume`` continues it).
"""

from __future__ import annotations

import sys

from ..parameters import CaseError, parse_override
from ..run import EXIT_STATUS, Progress, RunStopped, find_run, resume, simulate
from ..solvers import SolverError
from .common import add_case_arguments, check_seconds, load_from_args

#: set once ``granpde run`` has closed its file: :func:`granpde.cli.entry` may
#: then skip the interpreter's teardown (seconds on a loaded machine)
FINISHED = {"closed": False}


def _look_command(path) -> str:
    """What to type to look at a run file."""
    return f'python -c "from granpde.io import open_run; print(open_run(\'{path}\'))"'


#: keys ``--set`` may change on ``--resume``: the end time and the stall guard (how the run is watched, not what it is)
RESUME_KEYS = ("output.t_end", "solver.stall_rate", "solver.stall_window")


def _resume_overrides(items) -> tuple[float | None, dict]:
    """``--set`` with ``--resume``: ``output.t_end`` (continue a run further) and the stall guard's keys."""
    t_end, guard = None, {}
    for item in items or []:
        section, key, value = parse_override(item)
        name = f"{section}.{key}"
        if name not in RESUME_KEYS:
            raise CaseError(f"{name}: cannot be changed on --resume (only {', '.join(RESUME_KEYS)})")
        if name == "output.t_end":
            t_end = value
        else:
            guard[key] = value
    return t_end, guard


def cmd_run(args) -> int:
    check_seconds("--progress-every", args.progress_every)
    progress = False if args.quiet else Progress(every=args.progress_every)
    if args.resume:
        if args.case or args.output:
            raise CaseError("--resume: give only the run file (the case is read from it)")
        t_end, guard = _resume_overrides(args.set)
        out = find_run(args.resume)[1]

        def go():
            resume(args.resume, progress=progress, t_end=t_end, force=args.force, dataset=False, stall=guard)

    else:
        if args.case is None:
            raise CaseError("run: give a CASE file (or --resume RUN.nc)")
        case = load_from_args(args)
        out = args.output or case.output_file

        def go():
            # the file is the result: no in-memory Dataset
            simulate(case, output=out, overwrite=args.overwrite, progress=progress, force=args.force, dataset=False)

    try:
        go()
    except (FileExistsError, SolverError) as err:  # e.g. solver.dt above the stability limit
        raise CaseError(str(err)) from None
    except RunStopped as err:
        FINISHED["closed"] = True
        where = ""
        if err.path is not None:
            where = f"; states up to the last good output time are in {err.path} (status = {err.status})"
            if err.status == "interrupted":
                where += f"; continue with: granpde run --resume {err.path}"
        print(f"granpde: {err}{where}", file=sys.stderr)
        return EXIT_STATUS.get(err.signal, 1) if err.status == "interrupted" else 1
    FINISHED["closed"] = True
    if not args.quiet:
        print(f"wrote {out} (status = complete); look at it: {_look_command(out)}")
    return 0


def add_parser(sub):
    p = sub.add_parser("run", help="integrate a case and write netCDF")
    add_case_arguments(p, optional=True)
    p.add_argument("--resume", metavar="RUN.nc",
                   help="continue a run from its last stored state (finds RUN.nc.part); "
                        "--set output.t_end=T continues a finished or stopped one further; --set solver.stall_rate=R, "
                        "solver.stall_window=S change the stall guard")
    p.add_argument("-o", "--output", help="netCDF output (default: output.file or CASE.nc)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file (or an unfinished .part)")
    p.add_argument("--force", action="store_true", help="run even when the pre-flight estimate exceeds the limits")
    p.add_argument("--progress-every", type=float, default=10.0, metavar="S",
                   help="seconds between progress lines when stderr is not a terminal (default 10)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress, no summary")
    p.set_defaults(func=cmd_run)
