"""Can the 125 um zero-to-positive celerity crossover (Aider et al.: 2.5 +- 0.5 g/s) coexist with
celerity >= 0 at every Table 1 condition?  A grid of closure constants and laws, linear theory.

For each point of the grid (n, Pi_0, eta, capillary law, c_0; Gamma = 0.1 N/m for weber_bond):
W_c(125 um) = :func:`granpde.analysis.regime.zero_celerity_flow_rate` in [0.3, 6] g/s at D = 3 mm,
and the fastest mode's celerity/v_0 at the seven distinct Table 1 conditions.

Usage::

    python benchmarks/crossover_125.py -o benchmarks/results/crossover_125.json
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from pathlib import Path

import numpy as np

from granpde.jsonio import dumps_json, write_json

ROOT = Path(__file__).resolve().parents[1]
CONDITIONS = [(256e-6, 0.39e-3), (256e-6, 0.52e-3), (256e-6, 0.55e-3), (256e-6, 0.67e-3),
              (159e-6, 0.60e-3), (159e-6, 0.74e-3), (159e-6, 0.80e-3)]
GRID = {"n": [3.0, 4.0, 5.0, 6.0, 8.0, 12.0, 20.0, 30.0], "Pi0": [0.03, 0.3, 3.0], "eta": [1.0, 10.0, 100.0],
        "capillary_law": ["gamma_over_D", "weber_bond"], "c0": [0.5, 0.6]}


def main(argv=None):
    from granpde import load_case
    from granpde.analysis import regime

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-o", "--output")
    args = ap.parse_args(argv)
    base = load_case(ROOT / "cases" / "table1" / "run01.toml")
    kD = np.geomspace(0.01, 40.0, 240)
    rows, t0 = [], time.process_time()
    for n, Pi0, eta, law, c0 in itertools.product(*GRID.values()):
        over = {"physics.wall_exponent": n, "physics.granular_pressure": Pi0, "physics.grain_viscosity": eta,
                "physics.compactness": c0, "physics.capillary_law": law}
        if law == "weber_bond":
            over["physics.surface_tension"] = 0.1
        case = base.with_overrides(over)
        wc = regime.zero_celerity_flow_rate(case.with_overrides({"physics.grain_diameter": 125e-6}), 3e-4, 6e-3, kD)
        cel = [regime.fastest(case.with_overrides({"physics.grain_diameter": d, "physics.mass_flow_rate": W}), kD)["celerity_over_v0"]
               for d, W in CONDITIONS]
        rows.append({**dict(zip(GRID, (n, Pi0, eta, law, c0))), "W_c_125_g_s": wc * 1e3, "celerity_table1": cel})
    ok = [r for r in rows if all(math.isfinite(x) and x >= 0 for x in r["celerity_table1"])]
    window = [r for r in rows if math.isfinite(r["W_c_125_g_s"]) and 2.0 <= r["W_c_125_g_s"] <= 3.0]
    summary = {
        "points": len(rows),
        "celerity_nonnegative_at_table1": len(ok),
        "their_W_c_125_g_s_max": max((r["W_c_125_g_s"] for r in ok if math.isfinite(r["W_c_125_g_s"])), default=math.nan),
        "their_without_crossing": sum(not math.isfinite(r["W_c_125_g_s"]) for r in ok),
        "W_c_125_in_2_3": len(window),
        "of_which_celerity_nonnegative_at_table1": sum(r in ok for r in window),
        "their_min_table1_celerity_range": [min(min(r["celerity_table1"]) for r in window), max(min(r["celerity_table1"]) for r in window)]
        if window else None,
        "cpu_s": time.process_time() - t0,
    }
    if args.output:
        write_json(args.output, {"summary": summary, "grid": GRID, "rows": rows})
    print(dumps_json(summary, indent=1))


if __name__ == "__main__":
    main()
