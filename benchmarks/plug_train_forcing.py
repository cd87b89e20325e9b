"""Held grain flux against real gravity: how much grain flux a gravity-driven periodic run loses.

Two runs of the small plug-train scene (12.5 D, 32 points, ETDRK4, 15 s, seeded
with mode n = 2 of c at 1 %), with ``forcing.mode = "gravity"`` and with
``"flow_rate"`` (held <c v>); prints the relative change of the mean grain flux
and the saturated train's statistics.

Usage::

    python benchmarks/plug_train_forcing.py [--points 32] [--t-end 15]
"""

import argparse
import sys
from pathlib import Path

from granpde import load_case
from granpde.analysis import plugs as dg
from granpde.run import simulate

CASE = Path(__file__).resolve().parents[1] / "cases" / "plug_train.toml"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=32, help="domain.points (default 32)")
    ap.add_argument("--t-end", type=float, default=15.0, help="s of flow (default 15)")
    args = ap.parse_args(argv)
    for mode in ("gravity", "flow_rate"):
        case = load_case(CASE, {"domain.points": args.points, "domain.length_over_D": 12.5, "solver.name": "etdrk4",
                                "output.t_end": args.t_end, "output.interval": 0.1, "forcing.mode": mode,
                                "initial.modes": [{"field": "c", "n": 2, "amplitude": 1e-2}]})
        ds = simulate(case)
        flux = (ds["c"] * ds["v"]).mean("z").values
        s = dg.summary(ds)
        print(f"{mode:9s} flux change {(flux[-1] - flux[0]) / flux[0]:+.4g}  lambda/D {s['wavelength_over_D']:.3g}  "
              f"saturated {s['saturated']}  celerity {s['celerity']:.4g} m/s  c {s['indicator_min']:.4f}-{s['indicator_max']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
