"""``granpde regime``: celerity and wavelength regimes of the plug-train closure (linear theory).

One case: its kinematic-wave speeds, fastest mode, unstable band and the flow
rate W_c where the fastest mode's celerity changes sign.  With ``--map
AXES.toml -o MAP.nc``: the same over a grid of case keys, written as netCDF
(:func:`granpde.analysis.regime.regime_map`).
"""

from __future__ import annotations

import math
from pathlib import Path

from ..io import write_dataset
from ..parameters import CaseError
from .common import add_case_arguments, add_json_argument, load_from_args, print_json

__all__ = ["add_parser", "cmd_regime", "point_dict"]


def point_dict(case, W_range=(0.3e-3, 6e-3)) -> dict:
    """Kinematic speeds, fastest mode and W_c of one case (what ``--json`` prints)."""
    from ..analysis import regime

    ks = regime.kinematic_speed(case)
    fast = regime.fastest(case)
    wc = regime.zero_celerity_flow_rate(case, *W_range)
    ph = case.physics
    return {
        "case": case.name,
        "grain_diameter": ph.grain_diameter,
        "tube_diameter": case.D,
        "mass_flow_rate": ph.mass_flow_rate,
        "compactness": ph.compactness,
        "wall_exponent": ph.wall_exponent,
        "v0": case.v0,
        "Lambda": ks["Lambda"],
        "air_weight_share": case.air_weight_share,
        "air_lag": ph.air_lag,
        "c_kin": ks["c_kin"],
        "c_kin_over_v0": ks["c_kin"] / case.v0,
        "c_kin_free": ks["c_kin_free"],
        "n_down": ks["n_down"],
        "fastest": {k: (bool(v) if k == "at_edge" else v) for k, v in fast.items()},
        "W_range": list(W_range),
        "W_c": wc,
    }


def _text(d: dict) -> None:
    f = d["fastest"]
    print(
        f"case {d['case']}: d = {d['grain_diameter'] * 1e6:.4g} um, D = {d['tube_diameter'] * 1e3:.4g} mm, "
        f"W = {d['mass_flow_rate'] * 1e3:.4g} g/s, c_0 = {d['compactness']:.4g}, n = {d['wall_exponent']:.4g}, "
        f"v_0 = {d['v0']:.5g} m/s"
    )
    print(
        f"kinematic waves: Lambda = {d['Lambda']:.5g} 1/s; air slaved c_kin = {d['c_kin']:.5g} m/s "
        f"= {d['c_kin_over_v0']:.4g} v_0; air moving with the grains (k -> 0) "
        f"{'not derived with air_weight_share > 0' if math.isnan(d['c_kin_free']) else format(d['c_kin_free'], '.5g') + ' m/s'}; "
        f"downwards for n < {d['n_down']:.4g}"
    )
    if d["air_weight_share"] > 0:
        xi = d["air_lag"]
        lag = "" if xi is None else f" (physics.air_lag = {xi:g}: the mean air at {1 - xi:.4g} v_0)"
        print(f"air-pressure gradient carries phi = {d['air_weight_share']:.4g} of the weight{lag}")
    if math.isnan(f["lambda_over_D"]):
        print(f"fastest mode: none grows (largest omega_i = {f['growth']:.5g} 1/s)")
    else:
        edge = " (at an end of the kD grid)" if f["at_edge"] else ""
        print(
            f"fastest mode: lambda/D = {f['lambda_over_D']:.5g}, kD = {f['kD']:.5g}, omega_i = {f['growth']:.5g} 1/s, "
            f"celerity = {f['celerity']:.5g} m/s = {f['celerity_over_v0']:.4g} v_0{edge}; "
            f"band {f['band_kD_low']:.4g} < kD < {f['band_kD_high']:.4g}"
        )
    lo, hi = (1e3 * w for w in d["W_range"])
    wc = "none" if math.isnan(d["W_c"]) else f"{d['W_c'] * 1e3:.5g} g/s"
    print(f"celerity turns non-negative (W_c) in [{lo:g}, {hi:g}] g/s: {wc}")


def _range(text: str):
    try:
        lo, hi = (1e-3 * float(x) for x in text.split(":"))
    except ValueError:
        raise CaseError(f"--W-range: expected MIN:MAX in g/s, got {text!r}") from None
    if not 0 < lo < hi:
        raise CaseError(f"--W-range: need 0 < MIN < MAX, got {text!r}")
    return lo, hi


def cmd_regime(args) -> int:
    from ..analysis import regime

    case = load_from_args(args)
    if case.closure.model != "plug_train":
        raise CaseError(f"closure.model: granpde regime needs plug_train, got {case.closure.model!r}")
    if args.map:
        if not args.output:
            raise CaseError("--map: give -o MAP.nc")
        axes = regime.load_axes(args.map)
        ds = regime.regime_map(case, axes)
        out = Path(args.output)
        try:
            write_dataset(ds, out)
        except OSError as err:
            raise CaseError(f"-o: cannot write {out} ({err})") from None
        summary = {"output": str(out), "points": int(ds["growth"].size), "dims": dict(ds.sizes)}
        if "W_c" in ds:
            summary["W_c_min"] = float(ds["W_c"].min())
            summary["W_c_max"] = float(ds["W_c"].max())
        if args.json:
            print_json(summary, indent=1)
        else:
            print(f"wrote {out}: {summary['points']} points, dimensions {summary['dims']}")
        return 0
    d = point_dict(case, _range(args.W_range))
    if args.json:
        print_json(d, indent=1)
    else:
        _text(d)
    return 0


def add_parser(sub):
    p = sub.add_parser("regime", help="plug-train regimes: kinematic speed, fastest mode, zero-celerity flow rate; maps")
    add_case_arguments(p, help="TOML case file (closure.model = plug_train)")
    p.add_argument("--W-range", default="0.3:6", metavar="MIN:MAX", help="flow rates (g/s) searched for W_c (default 0.3:6)")
    p.add_argument("--map", metavar="AXES.toml", help="grid of case keys ([axes]); writes -o MAP.nc")
    p.add_argument("-o", "--output", metavar="MAP.nc", help="netCDF output of --map")
    add_json_argument(p, "print JSON instead of text (no growing mode or no W_c in the range: null)")
    p.set_defaults(func=cmd_regime)

