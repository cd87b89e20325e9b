"""``granpde plugs RUN.nc``: plug-train statistics of a run (:mod:`granpde.analysis.plugs`)."""

from __future__ import annotations

from ..analysis.plugs import PATTERN_THRESHOLD, summary
from ..io import open_run
from ..parameters import CaseError
from .common import add_json_argument, print_json


def cmd_plugs(args) -> int:
    try:
        ds = open_run(args.run)
    except (OSError, ValueError) as err:
        raise CaseError(f"{args.run}: cannot open run ({err})") from None
    if ds.sizes.get("time", 0) < 3:
        raise CaseError(f"{args.run}: needs at least 3 stored times, has {ds.sizes.get('time', 0)}")
    if not 0 < args.last <= 1:
        raise CaseError(f"--last: must lie in (0, 1], got {args.last}")
    if args.window:
        # a camera window on the tube (the open tube's experiments film a part of it); the
        # statistics treat the window as one period, so they are estimates there
        try:
            z0, z1 = (float(x) for x in args.window.split(":"))
        except ValueError:
            raise CaseError(f"--window: expected Z0:Z1 in m, got {args.window!r}") from None
        ds = ds.sel(z=slice(z0, z1))
        if ds.sizes["z"] < 8:
            raise CaseError(f"--window: {args.window} holds {ds.sizes['z']} cells, needs at least 8")
    try:
        # a window is a piece of the tube, not a period: only the fronts wholly inside it are measured
        result = summary(ds, args.field, args.last, args.threshold, args.min_amplitude,
                         periodic=False if args.window else None)
    except KeyError as err:
        raise CaseError(f"--field: {err.args[0]}") from None
    if args.json:
        print_json(result, indent=1)
        return 0
    print(report_text(ds, result, args.min_amplitude))
    return 0


_INDICATORS = {"c": ("compactness c", "1"), "v": ("slowness -v", "m/s"), "p": ("pressure perturbation p", "1")}


def report_text(ds, r: dict, min_amplitude: float) -> str:
    """The plug statistics in words, with units and the sign convention."""
    D = float(ds.attrs["D"])
    t = ds["time"].values
    what, unit = _INDICATORS[r["field"]]
    t0 = t[-1] - r["last_fraction"] * (t[-1] - t[0])
    lines = [
        f"{ds.attrs.get('case_name', 'run')}: plug indicator {what} [{unit}], last {r['last_fraction']:.3g} of the run "
        f"(t = {t0:.4g} .. {t[-1]:.4g} s), L = {r['length_over_D']:.4g} D, N = {ds.sizes['z']}, D = {1e3 * D:.3g} mm",
        "sign convention: z and v point down the tube; a celerity > 0 is a pattern travelling down (with the "
        "grains), < 0 up, in the tube's frame",
        f"{'amplitude (rms over z)':34s} {r['amplitude']:.3g} {unit}; relative half-range {r['relative_amplitude']:.3g} "
        f"(of the basic value)",
    ]
    if not r["pattern"]:
        lines.append(
            f"no pattern: the relative amplitude {r['relative_amplitude']:.2g} is below --min-amplitude {min_amplitude:g}; "
            "no plugs, wavelength or celerity are reported"
        )
        return "\n".join(lines)
    m = r["mode"]
    longer = "inf" if m <= 1 else f"{r['wavelength_longer_over_D']:.3g}"
    lines += [
        f"{'wavelength (spectrum peak)':34s} lambda = L/m = {r['wavelength_over_D']:.3g} D (m = {m}; resolution: the "
        f"neighbouring modes give {longer} D and {r['wavelength_shorter_over_D']:.3g} D)",
        f"{'wavelength (mean plug spacing)':34s} {r['wavelength_spacing_over_D']:.3g} D, spread between plugs "
        f"{r['spacing_std_over_D']:.2g} D (standard deviation)",
        f"{'plugs per profile':34s} {r['n_plugs']} (plug length {r['plug_length_over_D']:.3g} D, bubble length "
        f"{r['bubble_length_over_D']:.3g} D)",
    ]
    speed = f"{r['celerity']:.3g} m/s" + (f" = {r['celerity_over_v0']:.3g} v_0" if "celerity_over_v0" in r else "")
    direction = "down the tube" if r["celerity"] > 0 else "up the tube"
    lines += [
        f"{'celerity (cross-correlation)':34s} {speed}, {direction} (phase speed of mode {m}: {r['celerity_phase']:.3g} m/s)",
        f"{'saturated':34s} {'yes' if r['saturated'] else 'no'} (window means spread {r['amplitude_window_spread']:.2g}, "
        f"trend {r['amplitude_trend']:.2g}, relative; bounds {r['amplitude_spread_tolerance']:.2g}, "
        f"{r['amplitude_trend_tolerance']:.2g})",
        f"{'indicator range':34s} {r['indicator_min']:.4g} .. {r['indicator_max']:.4g} {unit}",
        *_front_lines(r, unit),
    ]
    drifts = [f"{k.removesuffix('_drift').replace('_', ' ')} {r[k]:.2g}" for k in r if k.endswith("_drift")]
    if drifts:
        lines.append(f"{'conservation (max relative drift)':34s} " + ", ".join(drifts))
    return "\n".join(lines)


def _length(x: float) -> str:
    """A length in m as printed: in um below 1 mm, in mm below 1 m."""
    return f"{x * 1e6:.3g} um" if x < 1e-3 else (f"{x * 1e3:.3g} mm" if x < 1.0 else f"{x:.3g} m")


def _front_lines(r: dict, unit: str) -> list[str]:
    """The front widths (10-90 % of each front's local jump) and the resolution verdict."""
    if not (r["n_fronts_rise"] or r["n_fronts_fall"]):
        return [f"{'front width (10-90 %)':34s} no fronts"]
    kinds = []
    for kind, what in (("rise", "rises (up along z: a plug's upper face)"), ("fall", "falls")):
        if r[f"n_fronts_{kind}"]:
            kinds.append(f"{what} {r[f'front_width_{kind}_cells']:.3g} cells = {_length(r[f'front_width_{kind}'])} "
                         f"(median of {r[f'n_fronts_{kind}']})")
    lines = [f"{'front width (10-90 %)':34s} " + "; ".join(kinds),
             f"{'':34s} bubbles' minimum {r['front_low']:.4g}, plugs' maximum {r['front_high']:.4g} {unit} (medians)"]
    w, limit = r["front_width_cells"], r["front_grid_scale_cells"]
    sharper = "rises" if r["front_sharper"] == "rise" else "falls"
    if r["fronts_grid_scale"]:
        lines.append(f"{'resolution':34s} grid-scale fronts: the {sharper} are {w:.3g} cells wide, under {limit:g}: "
                     "shocks about as sharp as the scheme makes them; the saturated amplitude and the coarsening are "
                     "then set by the grid, not by the model (compare a run on a grid twice as fine)")
    else:
        lines.append(f"{'resolution':34s} the {sharper} are {w:.3g} cells wide, {limit:g} or more: the differences "
                     "carry their slopes to a few per cent; whether the width is the model's or the grid's only a "
                     "finer grid shows (the model's would keep its width in m, the grid's would halve)")
    return lines


def add_parser(sub):
    p = sub.add_parser("plugs", help="plug-train statistics of a run (wavelength, celerity, saturation)")
    p.add_argument("run", help="netCDF output of granpde run")
    add_json_argument(p, "print JSON")
    p.add_argument("--field", choices=("c", "v", "p"), help="plug indicator (default: c if present, else -v)")
    p.add_argument("--last", type=float, default=1 / 3, help="fraction of the run analysed (default 1/3)")
    p.add_argument("--threshold", type=float, help="plug threshold (default: (min + max)/2 of each profile)")
    p.add_argument("--min-amplitude", type=float, default=PATTERN_THRESHOLD,
                   help=f"relative amplitude below which the run has no pattern (default {PATTERN_THRESHOLD:g})")
    p.add_argument("--window", metavar="Z0:Z1", help="analyse only the cells with Z0 <= z <= Z1 (m), like a camera window")
    p.set_defaults(func=cmd_plugs)
