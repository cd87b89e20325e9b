"""Reflection of a compactness pulse at the open tube's outlet, per outlet condition.

    python benchmarks/open_tube_reflection.py [free_exit basic_stress extrapolated relaxed 0.1 0.03 ...] [--points 200] [--t-end 0.3]

The scene of tests/test_open_tube.py::test_a_pulse_leaves_through_the_outlet_without_reflection
(cases/open_tube.toml at 5 g/s, wall exponent 5, fed inlet, 0.1 m of 200 cells, a Gaussian
compactness pulse of 1e-4 at 0.05 m): the largest difference from the same run on a tube twice
as long, over 0.3 s, relative to the pulse.  An argument is an ``outlet.grains`` option or a
number, the ``outlet.relaxation_length`` (m) of the ``relaxed`` exit.  ``--points``: cells of the
short tube (the long one has twice as many), ``--t-end``: the span (s).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granpde.case import load_case
from granpde.model import GranularFlowPDE
from granpde.run import simulate

DOWN = {"inlet.perturbation": "none", "inlet.amplitude": 0.0, "inlet.frequency": None, "inlet.speed": "feed",
        "physics.wall_exponent": 5.0, "physics.mass_flow_rate": 5e-3}


def reflection(extra: dict, points: int = 200, t_end: float = 0.3) -> float:
    out = {}
    for length, n in ((0.1, points), (0.2, 2 * points)):
        case = load_case(ROOT / "cases" / "open_tube.toml", {**DOWN, **extra, "domain.length": length, "domain.points": n,
                                                               "output.t_end": t_end, "output.interval": 0.01})
        m = GranularFlowPDE(case)
        u = m.initial_data()
        u[2, :n] *= 1 + 1e-4 * np.exp(-(((m.z - 0.05) / 0.005) ** 2))
        out[length] = simulate(case, initial=u).c.values
    pulse = np.abs(out[0.2] - 0.6).max()
    return float(np.abs(out[0.1] - out[0.2][:, :points]).max() / pulse)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("outlets", nargs="*", default=["relaxed", "free_exit", "basic_stress", "extrapolated"],
                    help="outlet.grains options or relaxation lengths (m)")
    ap.add_argument("--points", type=int, default=200, help="cells of the 0.1 m tube (default 200)")
    ap.add_argument("--t-end", type=float, default=0.3, help="span, s (default 0.3)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    for arg in args.outlets:
        try:
            extra = {"outlet.grains": "relaxed", "outlet.relaxation_length": float(arg)}
        except ValueError:
            extra = {"outlet.grains": arg}
        print(f"{arg}: reflection {100 * reflection(extra, args.points, args.t_end):.3f} % of the pulse", flush=True)


if __name__ == "__main__":
    main()
