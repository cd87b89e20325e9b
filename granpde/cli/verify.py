"""``granpde verify CASE``: growth rates of small-amplitude runs against linear theory
(:mod:`granpde.analysis.verify`)."""

from __future__ import annotations

import sys

from ..parameters import CaseError
from ..run import RunStopped
from ..solvers import SolverError
from .common import add_case_arguments, add_json_argument, load_from_args, print_json


def _parse_modes(text: str) -> list[int]:
    out = []
    try:
        for part in text.split(","):
            if "-" in part:
                lo, hi = part.split("-")
                out.extend(range(int(lo), int(hi) + 1))
            elif part.strip():
                out.append(int(part))
    except ValueError:
        raise CaseError(f"--modes: expected mode numbers like 1,2,5 or 1-11, got {text!r}") from None
    return out


def cmd_verify(args) -> int:
    from ..analysis.verify import failures, measure, report_dataset, report_json, report_table  # (xarray)
    from ..io import write_dataset

    case = load_from_args(args)
    if args.tol <= 0:
        raise CaseError(f"--tol: must be > 0, got {args.tol!r}")
    modes = _parse_modes(args.modes) if args.modes else None
    try:
        meas = measure(case, modes=modes, amplitude=args.amplitude, single_run=args.single_run)
    except RunStopped as err:
        print(f"granpde: {err}", file=sys.stderr)
        return 1
    except SolverError as err:
        print(f"granpde: error: {err}", file=sys.stderr)
        return 2
    for note in meas.notes:
        print(note, file=sys.stderr)
    if meas.status != "complete":
        print(f"granpde: the run stopped early ({meas.stop_reason}); modes were fitted on the states reached", file=sys.stderr)
    report = report_dataset(meas, tol=args.tol) if (args.output or args.plot) else None
    if args.output:
        write_dataset(report, args.output)
    if args.json:
        print_json(report_json(meas))
    else:
        print(report_table(meas, args.tol))
    if args.plot:
        from .. import plotting  # matplotlib only when a figure is asked for

        try:
            plotting.save(plotting.verify([report]), args.plot)
        except ValueError as err:
            raise CaseError(f"--plot: {err}") from None
        if not args.json:
            print(f"wrote {args.plot}")
    bad = failures(meas, args.tol)
    if bad:
        print(
            f"granpde: {len(bad)} of {len(meas.modes)} modes differ from the semi-discrete growth rate by more "
            f"than --tol {args.tol:g} (largest {meas.max_rel_error_semidiscrete:.2e})",
            file=sys.stderr,
        )
        return 1
    return 0


def add_parser(sub):
    p = sub.add_parser(
        "verify",
        help="measure linear growth rates in small-amplitude runs and compare with linear theory",
        description="Seed each mode's eigenvectors at small amplitude, run the full nonlinear model, fit each "
        "mode's complex omega and compare with the semi-discrete and continuous linear theory. Exit status 1 "
        "when a relative error of omega_i vs the semi-discrete theory exceeds --tol.",
    )
    add_case_arguments(p, help="TOML case file (mode numbers from its initial.modes, or --modes)")
    p.add_argument("-o", "--output", help="write the report (netCDF) here")
    add_json_argument(p, "print one JSON object on stdout instead of the table")
    p.add_argument("--plot", metavar="FIG", help="plot measured points on the theoretical curves (granpde.plotting.verify)")
    p.add_argument("--tol", type=float, default=1e-3, help="tolerance on the relative error of omega_i vs semi-discrete theory (default 1e-3)")
    p.add_argument("--amplitude", type=float, default=1e-6, help="relative amplitude of each seeded wave (default 1e-6)")
    p.add_argument(
        "--single-run",
        action="store_true",
        help="seed every mode in one run (default: one run per triad-free group, so quadratic products never reach a measured mode)",
    )
    p.add_argument("--modes", help="mode numbers to measure, e.g. 1,2,5 or 1-11 (default: the n of initial.modes)")
    p.set_defaults(func=cmd_verify)
