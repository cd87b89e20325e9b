"""Spatial growth of an inlet tone in the open tube against the complex-k theory.

    python benchmarks/open_tube_tone.py [--case cases/open_tube_convective.toml] [--set key=value ...] [--json]
    python benchmarks/open_tube_tone.py --absolute    # cases/open_tube.toml (absolutely unstable): the scene below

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
    ap.add_argument("--z-range", default="0.1:0.3", help="fit range along the tube, m")
    ap.add_argument("--field", default="c", choices=("p", "v", "c"))
    ap.add_argument("--waves", type=int, default=1, choices=(1, 2), help="fit one wave, or a downstream and a reflected one")
    ap.add_argument("--absolute", action="store_true", help="the absolutely unstable cases/open_tube.toml scene")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.absolute:
        args.case = str(ROOT / "cases" / "open_tube.toml")
        args.set = ABSOLUTE + args.set
        args.window, args.z_range, args.field, args.waves = 1.0, "0.3:0.9", "p", 2
    case = load_case(args.case, parse_overrides(args.set))
    z0, z1 = (float(x) for x in args.z_range.split(":"))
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


if __name__ == "__main__":
    sys.exit(main())
