"""Command line: ``granpde run | info | ...`` (also ``python -m granpde``).

Exit status: 0 success, 1 a run that stopped early (the file keeps what was
computed, with the reason), 2 invalid input (one line naming the key).
"""

from __future__ import annotations

import argparse
import sys

from .parameters import CaseError

__all__ = ["main", "COMMANDS"]


def _load(args):
    from .case import load_case, parse_overrides

    return load_case(args.case, parse_overrides(getattr(args, "set", None)))


def _add_case(p):
    p.add_argument("case", help="TOML case file")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a case key (repeatable)")


# ------------------------------------------------------------------ run
def cmd_run(args) -> int:
    from .run import RunStopped, resume, simulate
    from .solvers import SolverError

    if args.resume:
        if args.case or args.set or args.output:
            raise CaseError("--resume: give only the run file (the case is read from it)")
        out, done = args.resume, f"resumed and completed {args.resume}"

        def go():
            resume(out, progress=not args.quiet)

    else:
        if args.case is None:
            raise CaseError("run: give a CASE file (or --resume RUN.nc)")
        case = _load(args)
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


def _p_run(sub):
    p = sub.add_parser("run", help="integrate a case and write netCDF")
    p.add_argument("case", nargs="?", help="TOML case file")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a case key (repeatable)")
    p.add_argument("--resume", metavar="RUN.nc", help="continue an unfinished run from its last stored state")
    p.add_argument("-o", "--output", help="netCDF output (default: output.file or CASE.nc)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)


# ----------------------------------------------------------------- info
def info_dict(case) -> dict:
    """Derived quantities, step limits and the basic-state force balance."""
    from . import closures
    from .model import GranularFlowPDE
    from .solvers import EULER, RK4, explicit_dt_limit, simple_limits

    model = GranularFlowPDE(case)
    rho_c = case.physics.grain_density * case.physics.compactness
    prm = model.prm
    wall = prm[closures.K_WALL] * prm[closures.K_MU] * prm[closures.K_B] * prm[closures.K_EWS] / prm[closures.K_R] * case.physics.grain_density * case.v0**2
    if case.closure.model == "plug_train":  # tau_w = rho_s c_0 g (v/v_0)^2 (c/c_0)^n: gravity at the basic state
        wall = rho_c * case.physics.gravity * prm[closures.K_EWS]
    limits = simple_limits(case)
    return {
        "case": case.name,
        "v0": case.v0,
        "B1": case.B1,
        "c_s": case.c_s,
        "t_d": case.t_d,
        "D": case.D,
        "length": case.length,
        "points": case.domain.points,
        "dz": case.dz,
        "mu_s": case.mu_s,
        "b": case.b,
        "gravity_force": rho_c * case.physics.gravity,
        "wall_stress_at_v0": wall,
        "body_force": rho_c * prm[closures.K_FORCE] if case.forcing.mode == "balanced" else (rho_c * case.physics.gravity if case.forcing.mode == "gravity" else None),
        "dt_limit_diffusion": limits["diffusion"],
        "dt_limit_acoustic": limits["acoustic"],
        "dt_limit_euler": explicit_dt_limit(model, EULER),
        "dt_limit_rk4": explicit_dt_limit(model, RK4),
        "terms": list(dict.fromkeys([t.name for t in model.family.terms] + [t.name for t in model.family.flux_terms])),
    }


def cmd_info(args) -> int:
    import json

    from .parameters import table_text

    if args.keys:
        print(table_text())
        return 0
    if args.solvers:
        from .solvers import SOLVERS

        for name, spec in SOLVERS.items():
            kind = "fixed step" if spec.fixed_step else "adaptive"
            print(f"{name:22s} {kind:10s} {spec.description}")
        return 0
    if args.case is None:
        raise CaseError("info: give a CASE file (or --keys, --solvers)")
    case = _load(args)
    d = info_dict(case)
    if args.json:
        print(json.dumps(d, indent=1))
        return 0
    units = {
        "v0": "m/s", "B1": "m^2/s", "c_s": "m/s", "t_d": "s", "D": "m", "length": "m", "dz": "m",
        "gravity_force": "N/m^3", "wall_stress_at_v0": "N/m^3", "body_force": "N/m^3",
        "dt_limit_diffusion": "s", "dt_limit_acoustic": "s", "dt_limit_euler": "s", "dt_limit_rk4": "s",
    }
    labels = {
        "v0": "basic grain speed v_0", "B1": "Darcy diffusivity B_1", "c_s": "acoustic speed c_s",
        "t_d": "Stokes time t_d", "gravity_force": "gravity rho_s c g", "wall_stress_at_v0": "wall term (2/R) sigma_zr at v_0",
        "body_force": f"body force F ({case.forcing.mode})", "dt_limit_diffusion": "explicit limit dz^2/(2 B_1)",
        "dt_limit_acoustic": "acoustic limit dz/(v_0 + c_s)", "dt_limit_euler": "Euler stable step (eigenvalues)",
        "dt_limit_rk4": "RK4 stable step (eigenvalues)",
    }
    for key, value in d.items():
        label = labels.get(key, key)
        if isinstance(value, float):
            print(f"{label:38s} {value:.6g} {units.get(key, '')}")
        elif value is None:
            held = "<c v> = c_0 v_0" if case.closure.model == "plug_train" else "<v> = v_0"
            print(f"{label:38s} adjusted every step (holds {held})")
        else:
            print(f"{label:38s} {value}")
    if case.forcing.mode == "gravity":
        print("note: gravity forcing: the uniform state is not steady (gravity != wall term); the mean flow relaxes")
    return 0


def _p_info(sub):
    p = sub.add_parser("info", help="derived quantities, step limits, force balance")
    p.add_argument("case", nargs="?", help="TOML case file")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE")
    p.add_argument("--json", action="store_true")
    p.add_argument("--keys", action="store_true", help="print the parameter table")
    p.add_argument("--solvers", action="store_true", help="list the registered solvers")
    p.set_defaults(func=cmd_info)


#: sub-command builders; other modules append theirs (name -> builder(subparsers))
COMMANDS = {"run": _p_run, "info": _p_info}


def _load_plugins():
    """Sub-commands defined next to their feature (dispersion, verify, plugs, ...)."""
    import importlib

    for mod in ("granpde.linear_cli", "granpde.verify", "granpde.diagnostics", "granpde.bench"):
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as err:
            if err.name != mod:
                raise
            continue
        for name, builder in getattr(m, "CLI", {}).items():
            COMMANDS.setdefault(name, builder)


def build_parser() -> argparse.ArgumentParser:
    _load_plugins()
    parser = argparse.ArgumentParser(prog="granpde", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="store_true", help="print the version")
    sub = parser.add_subparsers(dest="command")
    for builder in COMMANDS.values():
        builder(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as err:  # argparse already printed a one-line usage error
        return int(err.code or 0)
    if args.version:
        from . import __version__

        print(__version__)
        return 0
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CaseError as err:
        print(f"granpde: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("granpde: interrupted", file=sys.stderr)
        return 130
