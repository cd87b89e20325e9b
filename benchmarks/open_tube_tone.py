"""Spatial growth of an inlet tone in the open tube against the complex-k theory.

    python benchmarks/open_tube_tone.py [--case cases/open_tube_convective.toml] [--set key=value ...] [--json]
    python benchmarks/open_tube_tone.py --absolute    # cases/open_tube.toml (absolutely unstable): the scene below
    python benchmarks/open_tube_tone.py --absolute --t-ends 1.5,1.75,2,2.25,2.5,2.75,3 \
        --z-range 0.3:0.9 --z-range 0.4:0.99 --z-range 0.5:0.99     # the scan over the window's end T

``--t-ends`` (and a repeated ``--z-range``): one run to the largest T, then the lock-in and fit
over the window ending at each T (the run cut at T) on each range; prints, per T, the relative
error of -Im k against the semi-discrete root (and the measured -Im k) on each range and max |c - c_0|
at T over the first range.

``--absolute``: cases/open_tube.toml with a 4 Hz tone switched on smoothly
(inlet.ramp = 0.5 s), 2 s, lock-in over the last 4 periods, the air pressure p
fitted with a downstream and a reflected wave over 0.3-0.9 m (docs/physics.md
section 8: why only there and then).

Runs the case (an inlet tone, small amplitude), locks in on the tone over the
last ``--window`` seconds and fits its growth along ``--z-range``; prints the
measured -Im k with the continuous and semi-discrete predictions
(granpde.linear.spatial_branches) and the mass budgets.
"""

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granpde.analysis.open_tube import mass_budget, tone_growth
from granpde.case import load_case, parse_overrides
from granpde.run import simulate

#: the tone on cases/open_tube.toml's tube, measurable in the linear window before the absolute mode
ABSOLUTE = ["inlet.frequency=4.0", "inlet.ramp=0.5", "output.t_end=2.0", "output.interval=0.015625"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default=str(ROOT / "cases" / "open_tube_convective.toml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--window", type=float, default=1.0, help="lock-in window at the end of the run, s")
    ap.add_argument("--z-range", action="append", default=None, help="fit range along the tube, m (repeat for a scan)")
    ap.add_argument("--t-ends", default=None, help="comma-separated window ends T, s: a scan over T")
    ap.add_argument("--field", default=None, choices=("p", "v", "c"), help="default c; p with --absolute")
    ap.add_argument("--waves", type=int, default=None, choices=(1, 2),
                    help="fit one wave, or a downstream and a reflected one (default 1; 2 with --absolute)")
    ap.add_argument("--absolute", action="store_true", help="the absolutely unstable cases/open_tube.toml scene")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.absolute:
        args.case = str(ROOT / "cases" / "open_tube.toml")
        args.set = ABSOLUTE + args.set
        args.window = 1.0
        args.field, args.waves = args.field or "p", args.waves or 2
        args.z_range = args.z_range or ["0.3:0.9"]
    args.field, args.waves = args.field or "c", args.waves or 1
    ranges = [tuple(float(x) for x in r.split(":")) for r in (args.z_range or ["0.1:0.3"])]
    t_ends = [float(x) for x in args.t_ends.split(",")] if args.t_ends else None
    if t_ends:
        args.set = args.set + [f"output.t_end={max(t_ends)}"]
    case = load_case(args.case, parse_overrides(args.set))
    if t_ends or len(ranges) > 1:
        return scan(case, args, ranges, t_ends or [case.output.t_end])
    z0, z1 = ranges[0]
    wall = time.perf_counter()
    ds = simulate(case)
    wall = time.perf_counter() - wall
    res = tone_growth(ds, case, case.inlet.frequency, args.window, (z0, z1), field=args.field, waves=args.waves)
    res["budget"] = mass_budget(ds, case)
    res["wall_time_s"] = wall
    res["case"] = case.name
    if args.json:
        print(json.dumps(res, default=str, indent=1))
        return 0
    print(f"{case.name}: tone f = {case.inlet.frequency} Hz (omega = {res['omega']:.6g} rad/s), {case.domain.points} cells, "
          f"t_end = {case.output.t_end} s, fit of {args.field} ({args.waves} wave(s)) over {z0}-{z1} m, wall {wall:.1f} s")
    print(f"  measured  -Im k = {res['measured_growth']:.6g} 1/m, Re k = {res['measured_k']:.6g} 1/m "
          f"(residual of the fit {res['fit_residual']:.2g})")
    for name in ("continuous", "discrete"):
        th = res[name]
        print(f"  {name:10s} -Im k = {th['growth']:.6g} 1/m, Re k = {th['k'].real:.6g} 1/m; "
              f"relative difference {res[f'rel_error_{name}']:.3g}")
    b = res["budget"]
    print(f"  mass budget: grain {b['grain']:.3g}, air {b['air']:.3g} (relative; {b['grain_through']:.3g} tube contents fed)")
    return 0


def scan(case, args, ranges, t_ends) -> int:
    """The fit over several window ends and ranges of one run (see the module docstring)."""
    t0 = time.process_time()
    ds = simulate(case)
    cpu = time.process_time() - t0
    rows = []
    for T in t_ends:
        part = ds.sel(time=slice(None, T + 1e-9))
        errs = [tone_growth(part, case, case.inlet.frequency, args.window, r, field=args.field, waves=args.waves)
                for r in ranges]
        z = part.z.values
        inside = (z >= ranges[0][0]) & (z <= ranges[0][1])
        dc = float(abs(part.c.values[-1][inside] - case.physics.compactness).max())
        rows.append({"T": T, "rel_error_discrete": [e["rel_error_discrete"] for e in errs],
                     "measured_growth": [e["measured_growth"] for e in errs], "max_dc": dc})
    if args.json:
        print(json.dumps({"case": case.name, "ranges": ranges, "rows": rows, "cpu_s": cpu}, default=str, indent=1))
        return 0
    print(f"{case.name}: tone f = {case.inlet.frequency} Hz, ramp {case.inlet.ramp} s, {case.domain.points} cells, "
          f"fit of {args.field} ({args.waves} wave(s)); run {cpu:.1f} s CPU")
    print("| T (s) | " + " | ".join(f"rel. error of -Im k (measured -Im k, 1/m), {a}-{b} m" for a, b in ranges) + f" | max abs(c - c_0) at T over {ranges[0][0]}-{ranges[0][1]} m |")
    print("|---" * (len(ranges) + 2) + "|")
    for r in rows:
        print(f"| {r['T']:g} | " + " | ".join(f"{e:.2g} ({g:.3g})" for e, g in zip(r["rel_error_discrete"], r["measured_growth"]))
              + f" | {r['max_dc']:.2g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
