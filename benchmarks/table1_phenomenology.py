"""Table 1 without a model: lambda/D against the flow rate alone, and what a smooth fit in W predicts.

Ordered by W, the seven distinct conditions of Table 1 form one U whatever the grain size (the 256 um
runs were made at the lower flow rates).  This script prints them in W order and scores the
phenomenological predictor lambda/D = a + b ln W + c (ln W)^2 (sigma-weighted least squares on the
training runs, three constants like the closure's n, Pi_0, eta) on the same eight training splits
as ``calibration_splits.py``, against the constant predictor (the training mean): an upper bound of
sorts on what three constants fitted to four runs can do on the others.

Usage::

    python benchmarks/table1_phenomenology.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def main() -> None:
    from calibration_splits import stratified_splits

    from granpde.analysis.calibrate import read_runs

    runs = {r.run: r for r in read_runs(ROOT / "data" / "table1.csv")}
    print("| W (g/s) | d (µm) | runs | λ/D (mean of the runs) |")
    print("|---|---|---|---|")
    conds = sorted({(r.mass_flow_rate, r.grain_diameter) for r in runs.values()})
    for W, d in conds:
        same = [r for r in runs.values() if (r.mass_flow_rate, r.grain_diameter) == (W, d)]
        print(f"| {W * 1e3:.2f} | {d * 1e6:.0f} | {', '.join(str(r.run) for r in same)} | {np.mean([r.lambda_over_D for r in same]):.2f} |")
    groups: dict[float, list[int]] = {}
    for r in runs.values():
        groups.setdefault(r.grain_diameter, []).append(r.run)
    splits = stratified_splits([groups[d] for d in sorted(groups, reverse=True)], 8)
    print("\n| train | quadratic in ln W: within ±σ, mean abs error (D) | constant: within ±σ, mean abs error (D) |")
    print("|---|---|---|")
    tot = np.zeros(4)
    for train in splits:
        tr = [runs[n] for n in train]
        held = [r for n, r in runs.items() if n not in train]
        p = np.polyfit(np.log([r.mass_flow_rate for r in tr]), [r.lambda_over_D for r in tr], 2, w=[1 / r.sigma for r in tr])
        mean = np.mean([r.lambda_over_D for r in tr])
        e_q = [np.polyval(p, np.log(r.mass_flow_rate)) - r.lambda_over_D for r in held]
        e_c = [mean - r.lambda_over_D for r in held]
        row = [sum(abs(e) <= r.sigma for e, r in zip(e_q, held)), np.mean(np.abs(e_q)),
               sum(abs(e) <= r.sigma for e, r in zip(e_c, held)), np.mean(np.abs(e_c))]
        tot += row
        print(f"| {','.join(map(str, train))} | {row[0]}/6, {row[1]:.2f} | {row[2]}/6, {row[3]:.2f} |")
    tot /= len(splits)
    print(f"| mean over {len(splits)} splits | {tot[0]:.2f}, {tot[1]:.2f} | {tot[2]:.2f}, {tot[3]:.2f} |")


if __name__ == "__main__":
    main()
