"""``granpde dispersion``: the linear dispersion relation of a case.

Prints (or writes as netCDF / JSON) omega_r and omega_i of every branch on a
kD grid, the unstable band (cut-off wavenumbers, refined by root finding) and
the fastest-growing mode, in SI units and in the paper's normalisation
(omega_i t_d against kD).
"""

from __future__ import annotations

import math

import numpy as np

from ..parameters import CaseError
from .common import add_case_arguments, add_json_argument, load_from_args, print_json

__all__ = ["add_parser", "cmd_dispersion", "parse_kD", "summary_dict"]


def parse_kD(specs: list[str] | None) -> np.ndarray:
    """``["MIN:MAX:N", ...]`` -> sorted union of the linspaces (kD, 1).

    Raises
    ------
    CaseError
        On a malformed range (the message names ``--kD``).
    """
    specs = specs or ["0:5:1001"]
    grids = []
    for spec in specs:
        parts = spec.split(":")
        try:
            if len(parts) != 3:
                raise ValueError
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise CaseError(f"--kD: expected MIN:MAX:N (e.g. 0:5:1001), got {spec!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi <= lo:
            raise CaseError(f"--kD: need 0 <= MIN < MAX, got {spec!r}")
        if n < 2:
            raise CaseError(f"--kD: need N >= 2 points, got {spec!r}")
        grids.append(np.linspace(lo, hi, n))
    return np.unique(np.concatenate(grids))


def summary_dict(ds) -> dict:
    """The JSON form of a dispersion Dataset (:func:`granpde.analysis.dispersion.dispersion_dataset`)."""
    a = ds.attrs
    out = {
        "case": a["case_name"],
        "wall_stress_sign": a["wall_stress_sign"],
        "coefficients": a["coefficients"],
        "discrete": bool(a["discrete"]),
        "t_d": a["t_d"],
        "D": a["D"],
        "unstable_band_kD": [[float(lo), float(hi)] for lo, hi in zip(np.atleast_1d(a["band_kD_low"]), np.atleast_1d(a["band_kD_high"]))],
        "fastest": {
            "kD": a["fastest_kD"],
            "wavelength_over_D": a["fastest_wavelength_over_D"],
            "growth": a["fastest_growth"],
            "growth_td": a["fastest_growth_td"],
            "celerity": a["fastest_celerity"],
            "at_long_wave_end": bool(a["fastest_at_long_wave_end"]),
        },
        "kD": ds["kD"].values.tolist(),
        "omega_r": ds["omega_r"].values.tolist(),
        "omega_i": ds["omega_i"].values.tolist(),
        "omega_i_td": ds["omega_i_td"].values.tolist(),
    }
    if "long_wave_limit_growth_td" in a:
        out["fastest"]["long_wave_limit_growth_td"] = a["long_wave_limit_growth_td"]
    for name in ("quartic_printed", "quartic_correct"):
        if name in ds:
            vals = ds[name].values
            out[name] = [[None if np.isnan(x) else float(x) for x in row] for row in vals]
    return out


def table_rows(kD: np.ndarray, rows: int, bands, fastest_kD: float, per_band: int = 5) -> list[int]:
    """Indices of the table's rows: about ``rows`` evenly spaced ones, plus ``per_band`` inside each
    unstable band and the fastest mode (a narrow band would otherwise fall between two rows)."""
    picks = set(range(0, len(kD), max(1, len(kD) // rows)))
    for lo, hi in bands:
        inside = np.flatnonzero((kD > lo) & (kD < hi))
        if inside.size:
            picks.update(inside[np.linspace(0, inside.size - 1, min(per_band, inside.size)).astype(int)].tolist())
    picks.add(int(np.argmin(np.abs(kD - fastest_kD))))
    return sorted(picks)


def _print_text(ds, rows: int) -> None:
    a = ds.attrs
    td, D = a["t_d"], a["D"]
    kind = f"semi-discrete ({a['numerics_scheme']}, N = {a['points']})" if a["discrete"] else "continuous"
    print(f"case {a['case_name']}: {kind} dispersion, wall stress {a['wall_stress_sign']}, coefficients {a['coefficients']}")
    print(f"t_d = {td:.6g} s, D = {D:.6g} m, terms: {a['terms']}")
    kD = ds["kD"].values
    nb = ds.sizes["branch"]
    lows, highs = np.atleast_1d(a["band_kD_low"]), np.atleast_1d(a["band_kD_high"])
    if rows > 0:
        head = f"{'kD':>10s}" + "".join(f"  {'omega_r' + str(b):>13s}  {'omega_i' + str(b):>13s}  {'w_i t_d' + str(b):>11s}" for b in range(nb))
        print(head + "     (rad/s, rad/s, 1; * inside an unstable band)")
        wr, wi = ds["omega_r"].values, ds["omega_i"].values
        for j in table_rows(kD, rows, list(zip(lows, highs)), float(a["fastest_kD"])):
            inside = any(lo < kD[j] < hi for lo, hi in zip(lows, highs))
            line = f"{kD[j]:10.5g}" + "".join(f"  {wr[b, j]:13.6g}  {wi[b, j]:13.6g}  {wi[b, j] * td:11.4g}" for b in range(nb))
            print(line + (" *" if inside else ""))
    if lows.size == 0:
        print(f"unstable band: none (max omega_i < 0 at every kD > 0 of the {kD[kD > 0].size} sampled in [{kD[0]:g}, {kD[-1]:g}])")
    for lo, hi in zip(lows, highs):
        lam = "inf" if lo == 0 else f"{2 * np.pi / lo:.4g}"
        print(
            f"unstable band: {lo:.6g} < kD < {hi:.6g}, i.e. {lo / D:.6g} < k < {hi / D:.6g} 1/m "
            f"(2 pi/{hi:.6g} = {2 * np.pi / hi:.4g} < lambda/D < {lam})"
        )
    where = " (at the long-wave end of the grid: growth increases as k -> 0)" if a["fastest_at_long_wave_end"] else ""
    label = "fastest growing" if a["fastest_growth"] > 0 else "least damped (nothing grows)"
    print(
        f"{label}: kD = {a['fastest_kD']:.6g}, lambda/D = {a['fastest_wavelength_over_D']:.6g}, "
        f"omega_i = {a['fastest_growth']:.6g} rad/s, omega_i t_d = {a['fastest_growth_td']:.6g}, "
        f"celerity omega_r/k = {a['fastest_celerity']:.6g} m/s{where}"
    )
    if "long_wave_limit_growth_td" in a:
        print(f"long-wave limit (k -> 0+): omega_i t_d = {a['long_wave_limit_growth_td']:.6g}")


def _plot(ds, path: str) -> None:
    from .. import plotting  # matplotlib only when a figure is asked for

    try:
        plotting.save(plotting.dispersion([ds]), path)
    except ValueError as err:
        raise CaseError(f"--plot: {err}") from None


def cmd_dispersion(args) -> int:
    kD = parse_kD(args.kD)
    case = load_from_args(args)
    from ..analysis.dispersion import dispersion_dataset  # (xarray: not imported by the other commands)
    from ..io import write_dataset

    ds = dispersion_dataset(case, kD / case.D, discrete=args.discrete)
    if args.output:
        try:
            write_dataset(ds, args.output)
        except OSError as err:
            raise CaseError(f"-o: cannot write {args.output} ({err})") from None
    if args.plot:
        _plot(ds, args.plot)
    if args.json:
        print_json(summary_dict(ds), indent=1)
    else:
        _print_text(ds, args.rows)
        for path in (args.output, args.plot):
            if path:
                print(f"wrote {path}")
    return 0


def add_parser(sub):
    p = sub.add_parser("dispersion", help="linear dispersion relation: branches, unstable band, fastest mode")
    add_case_arguments(p)
    p.add_argument("--kD", action="append", metavar="MIN:MAX:N", help="kD grid (repeatable, merged; default 0:5:1001)")
    p.add_argument("--discrete", action="store_true", help="semi-discrete: the symbols of the case's stencils on its grid spacing")
    p.add_argument("-o", "--output", metavar="FILE.nc", help="write the branches, band and fastest mode as netCDF")
    add_json_argument(p, "print JSON instead of text")
    p.add_argument("--plot", metavar="FIG.png", help="plot omega_i t_d against kD (granpde.plotting.dispersion)")
    p.add_argument("--rows", type=int, default=20, help="about this many table rows in the text output (0: none)")
    p.set_defaults(func=cmd_dispersion)

