"""``granpde info [CASE | --keys | --solvers]``: derived quantities, step limits, the tables."""

from __future__ import annotations

import math

from .. import closures
from ..model import GranularFlowPDE
from ..parameters import CaseError, table_text
from ..solvers import EULER, RK4, SOLVERS, explicit_dt_limit, simple_limits
from .common import add_case_arguments, add_json_argument, load_from_args, print_json


def info_dict(case) -> dict:
    """Derived quantities, step limits and the basic-state force balance.

    The step limits are ``solvers.simple_limits``'s textbook ones (``dt_limit_diffusion``, ``dt_limit_acoustic``,
    ``dt_limit_grain_diffusion`` = dz^2/(2 D_c), infinite without a compactness diffusivity D_c > 0) and the
    eigenvalue limits of explicit Euler and RK4 at the basic state; an infinite limit is null in ``--json``."""
    model = GranularFlowPDE(case)
    rho_c = case.physics.grain_density * case.physics.compactness
    prm = model.prm
    wall = prm[closures.K_WALL] * prm[closures.K_MU] * prm[closures.K_B] * prm[closures.K_EWS] / prm[closures.K_R] * case.physics.grain_density * case.v0**2
    if case.closure.model == "plug_train":  # tau_w = (1 - phi) rho_s c_0 g (v/v_0)^2 (c/c_0)^n: the wall's share of gravity
        wall = rho_c * case.physics.gravity * prm[closures.K_EWS] * prm[closures.K_WSHARE]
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
        # infinite without a compactness diffusivity D_c > 0: null in --json, as every infinite limit
        "dt_limit_grain_diffusion": limits["grain_diffusion"],
        "dt_limit_euler": explicit_dt_limit(model, EULER),
        "dt_limit_rk4": explicit_dt_limit(model, RK4),
        "terms": list(dict.fromkeys([t.name for t in model.family.terms] + [t.name for t in model.family.flux_terms])),
    }


def cmd_info(args) -> int:
    if args.keys:
        print(table_text())
        return 0
    if args.solvers:
        for name, spec in SOLVERS.items():
            kind = "fixed step" if spec.fixed_step else "adaptive"
            print(f"{name:22s} {kind:10s} {spec.description}")
        return 0
    if args.case is None:
        raise CaseError("info: give a CASE file (or --keys, --solvers)")
    case = load_from_args(args)
    d = info_dict(case)
    if args.json:
        print_json(d, indent=1)
        return 0
    units = {
        "v0": "m/s", "B1": "m^2/s", "c_s": "m/s", "t_d": "s", "D": "m", "length": "m", "dz": "m",
        "gravity_force": "N/m^3", "wall_stress_at_v0": "N/m^3", "body_force": "N/m^3",
        "dt_limit_diffusion": "s", "dt_limit_acoustic": "s", "dt_limit_euler": "s", "dt_limit_rk4": "s",
        "dt_limit_grain_diffusion": "s",
    }
    labels = {
        "v0": "basic grain speed v_0", "B1": "Darcy diffusivity B_1", "c_s": "acoustic speed c_s",
        "t_d": "Stokes time t_d", "gravity_force": "gravity rho_s c g", "wall_stress_at_v0": "wall term (2/R) sigma_zr at v_0",
        "body_force": f"body force F ({case.forcing.mode})", "dt_limit_diffusion": "explicit limit dz^2/(2 B_1)",
        "dt_limit_acoustic": "acoustic limit dz/(v_0 + c_s)", "dt_limit_euler": "Euler stable step (eigenvalues)",
        "dt_limit_rk4": "RK4 stable step (eigenvalues)", "dt_limit_grain_diffusion": "explicit limit dz^2/(2 D_c)",
    }
    for key, value in d.items():
        if key == "dt_limit_grain_diffusion" and not math.isfinite(value):
            continue  # no compactness diffusivity: the limit says nothing (the text names it only with one)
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


def add_parser(sub):
    p = sub.add_parser("info", help="derived quantities, step limits, force balance")
    add_case_arguments(p, optional=True)
    add_json_argument(p, "print the derived quantities and limits as one JSON object (an infinite limit, e.g. with a term off, is null)")
    p.add_argument("--keys", action="store_true", help="print the parameter table")
    p.add_argument("--solvers", action="store_true", help="list the registered solvers")
    p.set_defaults(func=cmd_info)
