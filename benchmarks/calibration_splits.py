"""Leave-some-out table of the Table 1 calibration: the same fit over several training splits.

Each split trains on four runs (two of each grain size, as the issue's 1,3,6,8)
and predicts the other six with ``granpde.analysis.calibrate.calibrate``; the
first split is the issue's, the others are drawn without repeats from the
stratified splits by a seeded generator (not chosen by their result).

Usage::

    python benchmarks/calibration_splits.py cases/calibration/table1.toml --splits 8 \
        -o benchmarks/results/calibration_splits_table1.json
    python benchmarks/calibration_splits.py cases/calibration/table1.toml --splits 8 --objective abs \
        -o benchmarks/results/calibration_splits_table1_abs.json
    python benchmarks/calibration_splits.py cases/calibration/table1_weber_bond.toml --splits 8 --predictor open_tube \
        -o benchmarks/results/calibration_splits_table1_weber_bond_open_tube.json
    python benchmarks/calibration_splits.py --table benchmarks/results/calibration_splits_table1.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from pathlib import Path

import numpy as np

from granpde.jsonio import dumps_json, read_json


def stratified_splits(runs_by_group: list[list[int]], count: int, seed: int = 15) -> list[list[int]]:
    """The issue's split first, then ``count - 1`` distinct random two-per-group splits."""
    first = [1, 3, 6, 8]
    pool = [sorted(a + b) for a in itertools.combinations(runs_by_group[0], 2) for b in itertools.combinations(runs_by_group[1], 2)]
    pool = [s for s in pool if s != first]
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(pool), size=min(count - 1, len(pool)), replace=False)
    return [first] + [pool[i] for i in sorted(pick)]


def run(calib_path: str, count: int, objective: str | None = None, predictor: str | None = None,
        search: dict | None = None) -> dict:
    """``search``: overrides of the file's search (``grid_points``, ``starts``, ``max_evaluations``)."""
    from granpde.analysis import calibrate as cal

    over = {k: v for k, v in (("objective", objective), ("predictor", predictor)) if v}
    over.update(search or {})
    calib = cal.load_calibration(calib_path, over or None)
    groups: dict[float, list[int]] = {}
    for r in calib.runs:
        groups.setdefault(r.grain_diameter, []).append(r.run)
    splits = stratified_splits([groups[d] for d in sorted(groups, reverse=True)], count)
    rows = []
    for train in splits:
        t0 = time.process_time()
        res = cal.calibrate(calib, train)
        rows.append(
            {
                "train": train,
                "params": res["params"],
                "constraint_satisfied": res["constraint_satisfied"],
                "celerity_nonnegative_all": res["celerity_nonnegative_all"],
                "within_sigma": res["within_sigma"],
                "n_heldout": res["n_heldout"],
                "mean_abs_error_D": res["mean_abs_error_D"],
                "constant_within_sigma": res["constant_predictor"]["within_sigma"],
                "constant_mean_abs_error_D": res["constant_predictor"]["mean_abs_error_D"],
                "predictions": res["predictions"],
                "cpu_s": time.process_time() - t0,
            }
        )
        print(json.dumps({k: rows[-1][k] for k in ("train", "within_sigma", "mean_abs_error_D", "constant_within_sigma", "constant_mean_abs_error_D")}), flush=True)
    return {"calibration": calib_path, "objective": calib.objective, "predictor": calib.predictor, "splits": rows}


def table(path: str) -> str:
    """The splits as a markdown table; the last column is the best any constant does on each split's held-out
    runs (``constant_bounds`` of their measurements: the most within ±σ, the least mean |error|)."""
    from granpde.analysis.calibrate import constant_bounds

    data = read_json(path)  # strict (null for a missing number) or written before (NaN): NaN either way
    keys = list(data["splits"][0]["params"])
    head = ("| train | " + " | ".join(k.split(".")[1] for k in keys)
            + " | within ±σ (model / constant) | mean abs error, D (model / constant) | celerity ≥ 0 at all runs "
            "| best any constant: within ±σ, mean abs error (D) |")
    lines = [head, "|" + "---|" * (len(keys) + 5)]
    for s in data["splits"]:
        vals = " | ".join(f"{s['params'][k]:.3g}" for k in keys)
        err = s["mean_abs_error_D"]
        bc = constant_bounds([p["measured"] for p in s["predictions"]], [p["sigma"] for p in s["predictions"]])
        lines.append(
            f"| {','.join(map(str, s['train']))} | {vals} | {s['within_sigma']}/{s['n_heldout']} / {s['constant_within_sigma']}/{s['n_heldout']} | "
            f"{err:.2f} / {s['constant_mean_abs_error_D']:.2f} | {'yes' if s['celerity_nonnegative_all'] else 'no'} | "
            f"{bc['within_sigma']}/{bc['n']}, {bc['mean_abs_error_D']:.2f} |"
        )
    m = [s["mean_abs_error_D"] for s in data["splits"] if s["mean_abs_error_D"] is not None and math.isfinite(s["mean_abs_error_D"])]
    c = [s["constant_mean_abs_error_D"] for s in data["splits"]]
    w = [s["within_sigma"] for s in data["splits"]]
    cw = [s["constant_within_sigma"] for s in data["splits"]]
    lines.append(
        f"| mean over {len(data['splits'])} splits |" + " |" * len(keys)
        + f" {np.mean(w):.2f} / {np.mean(cw):.2f} | {np.mean(m):.2f} / {np.mean(c):.2f} | | |"
    )
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("calibration", nargs="?")
    ap.add_argument("--splits", type=int, default=8)
    ap.add_argument("--objective", choices=("chi2", "abs"), help="override the calibration file's objective")
    ap.add_argument("--predictor", choices=("temporal", "open_tube"), help="override the calibration file's predictor")
    for key in ("grid_points", "starts", "max_evaluations"):
        ap.add_argument(f"--{key.replace('_', '-')}", type=int, help=f"override the calibration file's {key}")
    ap.add_argument("-o", "--output")
    ap.add_argument("--table", metavar="RESULTS.json")
    args = ap.parse_args(argv)
    if args.table:
        print(table(args.table))
        return
    search = {k: getattr(args, k) for k in ("grid_points", "starts", "max_evaluations") if getattr(args, k) is not None}
    res = run(args.calibration, args.splits, args.objective, args.predictor, search)
    text = dumps_json(res, indent=1, default=lambda x: None)
    if args.output:
        Path(args.output).write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
