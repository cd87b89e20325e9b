"""``granpde growth RUN.nc``: growth rates of the dominant modes of one's own run, with linear theory
(:func:`granpde.analysis.plugs.mode_growth`)."""

from __future__ import annotations

from ..analysis.plugs import mode_growth
from ..io import open_run
from ..parameters import CaseError
from .common import add_json_argument, print_json
from .plot import _window


def cmd_growth(args) -> int:
    try:
        ds = open_run(args.run)
    except (OSError, ValueError) as err:
        raise CaseError(f"{args.run}: cannot open run ({err})") from None
    if "time" not in ds.dims or "z" not in ds.dims:
        raise CaseError(f"{args.run}: not a run file (no time and z dimensions)")
    if args.modes < 1:
        raise CaseError(f"--modes: must be >= 1, got {args.modes}")
    try:
        res = mode_growth(ds, args.field, _window(args.t), modes=args.modes)
    except KeyError as err:
        raise CaseError(f"--field: {err.args[0]}") from None
    except ValueError as err:
        raise CaseError(str(err)) from None
    if args.json:
        print_json(res, indent=1)
        return 0
    t0, t1 = res["window"]
    print(f"{ds.attrs.get('case_name', 'run')}: growth of the {len(res['modes'])} strongest Fourier modes of "
          f"{res['field']}, fitted over t = {t0:.4g} .. {t1:.4g} s ({res['samples']} samples)")
    print("convention: a mode ~ exp(i(kz - omega t)); omega_i > 0 grows; celerity omega_r/k > 0 travels down the tube")
    theory = "growth_semidiscrete" in res["modes"][0]
    head = f"{'m':>4} {'kD':>8} {'lambda/D':>9} | {'omega_i [rad/s]':>16} {'+-':>9} {'omega_i t_d':>11} {'celerity [m/s]':>14}"
    if theory:
        head += f" | {'theory: semi-discrete':>21} {'continuous':>11} [rad/s]"
    print(head)
    print("-" * len(head))
    for r in res["modes"]:
        line = (f"{r['m']:4d} {r['kD']:8.4f} {r['wavelength_over_D']:9.3g} | {r['growth']:16.6g} {r['growth_error']:9.2g} "
                f"{r.get('growth_td', float('nan')):11.4g} {r['celerity']:14.4g}")
        if theory:
            line += f" | {r['growth_semidiscrete']:21.6g} {r['growth_continuous']:11.6g}"
        print(line)
    return 0


def add_parser(sub):
    p = sub.add_parser("growth", help="growth rate and celerity of the dominant modes of a run, with linear theory")
    p.add_argument("run", help="netCDF output of granpde run")
    p.add_argument("--field", choices=("c", "p", "v"), help="field (default: c if present, else p)")
    p.add_argument("--t", metavar="START:END", help="fit window in s (default: until the rms reaches 0.1 of its maximum)")
    p.add_argument("--modes", type=int, default=3, help="number of modes, the strongest at the end of the window (default 3)")
    add_json_argument(p, "print JSON")
    p.set_defaults(func=cmd_growth)
