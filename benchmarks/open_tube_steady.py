"""The open tube's steady state with a constant inlet against its ODE in z, on three grids.

    python benchmarks/open_tube_steady.py [--set outlet.grains=free_exit ...] [--points 100 200 400]

The scene of tests/test_open_tube.py::test_steady_state_matches_its_ode_in_z
(cases/open_tube.toml at 5 g/s, wall exponent 5, 0.1 m, c_in = 0.58); prints
max |c - c_ODE| and max |p - p_ODE| at t = 2 s for 100, 200 and 400 cells,
with the case's outlet (``outlet.grains`` of cases/open_tube.toml unless set).
``--points`` replaces the three grids (the tests run one coarse grid).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granpde.analysis.open_tube import steady_ode
from granpde.case import load_case, parse_overrides
from granpde.run import simulate

OVER = {"inlet.speed": "feed", "inlet.perturbation": "none", "inlet.amplitude": 0.0, "inlet.frequency": None, "physics.wall_exponent": 5.0,
        "physics.mass_flow_rate": 5e-3, "domain.length": 0.1, "inlet.compactness": 0.58, "output.t_end": 2.0,
        "output.interval": 0.5}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--points", type=int, nargs="+", default=[100, 200, 400], help="the grids (cells)")
    args = ap.parse_args(argv)
    extra = parse_overrides(args.set)
    for n in args.points:
        case = load_case(ROOT / "cases" / "open_tube.toml", {**OVER, **extra, "domain.points": n})
        sol, q = steady_ode(case, 0.58)
        ds = simulate(case)
        y = sol.sol(ds.z.values)
        print(f"{case.outlet.grains}, N = {n}: max|c - c_ode| = {np.abs(ds.c[-1].values - q / y[0]).max():.3g}, "
              f"max|p - p_ode| = {np.abs(ds.p[-1].values - y[2]).max():.3g} (max |p_ode| = {np.abs(y[2]).max():.3g}), "
              f"steady to {float(np.abs(ds.c[-1] - ds.c[-2]).max()):.2g}")


if __name__ == "__main__":
    main()
