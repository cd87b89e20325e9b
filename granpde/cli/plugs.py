"""``granpde plugs RUN.nc``: plug-train statistics of a run (:mod:`granpde.analysis.plugs`)."""

from __future__ import annotations

import json

from ..analysis.plugs import summary
from ..io import open_run
from ..parameters import CaseError


def cmd_plugs(args) -> int:
    try:
        ds = open_run(args.run)
    except (OSError, ValueError) as err:
        raise CaseError(f"{args.run}: cannot open run ({err})") from None
    if ds.sizes.get("time", 0) < 3:
        raise CaseError(f"{args.run}: needs at least 3 stored times, has {ds.sizes.get('time', 0)}")
    if not 0 < args.last <= 1:
        raise CaseError(f"--last: must lie in (0, 1], got {args.last}")
    try:
        result = summary(ds, args.field, args.last, args.threshold)
    except KeyError as err:
        raise CaseError(f"--field: {err.args[0]}") from None
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    for key, value in result.items():
        if isinstance(value, float):
            print(f"{key:28s} {value:.6g}")
        else:
            print(f"{key:28s} {value}")
    return 0


def add_parser(sub):
    p = sub.add_parser("plugs", help="plug-train statistics of a run (wavelength, celerity, saturation)")
    p.add_argument("run", help="netCDF output of granpde run")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--field", choices=("c", "v", "p"), help="plug indicator (default: c if present, else -v)")
    p.add_argument("--last", type=float, default=1 / 3, help="fraction of the run analysed (default 1/3)")
    p.add_argument("--threshold", type=float, help="plug threshold (default: (min + max)/2 of each profile)")
    p.set_defaults(func=cmd_plugs)
