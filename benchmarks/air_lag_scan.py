"""The air lag (``physics.air_lag``) against Table 1's trend: a scan of the lag, and the fit's bound.

``scan``: at the constants of the 1,3,6,8 air-lag fit (n, Pi_0, eta of ``--fit``, the JSON of
``granpde calibrate cases/calibration/table1_airlag.toml --train 1,3,6,8 --json``), the fastest
mode's lambda/D at the lowest and highest flow rate of each grain size of Table 1 over a range of
lags xi (those with a basic state): does any lag turn the sign of d(lambda)/dW at one size only, as
the data do (falling with W at 256 um, rising at 159 um)?

``bounds``: the same fit with the lag's upper bound moved (``--max`` values), to see whether the
fitted constants at the bound are a minimum or an artefact of where the bound sits.

Usage::

    granpde calibrate cases/calibration/table1_airlag.toml --train 1,3,6,8 --json \
        > benchmarks/results/calibration_fit_1368_airlag.json
    python benchmarks/air_lag_scan.py scan benchmarks/results/calibration_fit_1368_airlag.json \
        -o benchmarks/results/air_lag_scan.json
    python benchmarks/air_lag_scan.py bounds --max 0.676 -o benchmarks/results/air_lag_bounds.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from granpde.jsonio import write_json

ROOT = Path(__file__).resolve().parents[1]
CALIB = ROOT / "cases" / "calibration" / "table1_airlag.toml"
# (grain diameter m, (lowest, highest) flow rate kg/s of Table 1 at that size)
SIZES = ((256e-6, (0.39e-3, 0.67e-3)), (159e-6, (0.60e-3, 0.80e-3)))


def scan(fit: dict, steps: int = 12) -> list[dict]:
    """lambda/D at both ends of each size's flow rates, for lags from 0 to just below the lift."""
    from granpde.analysis import calibrate as cal
    from granpde.analysis import regime

    calib = cal.load_calibration(CALIB)
    params = {k: v for k, v in fit["params"].items() if k != "physics.air_lag"}
    base = calib.base.with_overrides(params)
    rows = []
    for d, (w_lo, w_hi) in SIZES:
        # phi is largest at the highest flow rate: the lift there bounds the lag for this size
        small = base.with_overrides({"physics.grain_diameter": d, "physics.mass_flow_rate": w_hi, "physics.air_lag": 1e-3})
        lift = 1e-3 / small.air_weight_share  # phi is linear in xi
        for xi in np.linspace(0.0, 0.999 * lift, steps):
            lam = [regime.fastest(base.with_overrides({"physics.grain_diameter": d, "physics.mass_flow_rate": W,
                                                       "physics.air_lag": float(xi)}))["lambda_over_D"] for W in (w_lo, w_hi)]
            rows.append({"grain_diameter": d, "air_lag": float(xi), "W_low": w_lo, "W_high": w_hi,
                         "lambda_low": lam[0], "lambda_high": lam[1], "rise_D": lam[1] - lam[0]})
            print(f"d = {d * 1e6:.0f} um  xi = {xi:.3f}  lambda/D {lam[0]:.3f} -> {lam[1]:.3f} over "
                  f"{w_lo * 1e3:.2f} -> {w_hi * 1e3:.2f} g/s  ({lam[1] - lam[0]:+.3f} D)", flush=True)
    return rows


def bounds(highs: list[float], train=(1, 3, 6, 8), search: dict | None = None) -> list[dict]:
    """The fit with the lag free in [0, high] for each ``high`` (``search``: calibration-file overrides,
    e.g. a smaller ``grid_points``)."""
    import tomllib

    from granpde.analysis import calibrate as cal

    raw = tomllib.loads(CALIB.read_text())
    out = []
    for hi in highs:
        free = dict(raw["free"])
        free["physics.air_lag"] = {"min": 0.0, "max": hi, "scale": "linear"}
        r = cal.calibrate(cal.load_calibration(CALIB, {"free": free, **(search or {})}), list(train))
        row = {"max": hi, "params": r["params"], "loss": r["loss"], "within_sigma": r["within_sigma"],
               "mean_abs_error_D": r["mean_abs_error_D"], "constraint_satisfied": r["constraint_satisfied"]}
        out.append(row)
        print(f"air_lag in [0, {hi:g}]: " + ", ".join(f"{k.split('.')[1]} = {v:.4g}" for k, v in r["params"].items())
              + f"; loss {r['loss']:.4g}; held out {r['within_sigma']} of 6, {r['mean_abs_error_D']:.3f} D", flush=True)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("scan")
    s.add_argument("fit", help="JSON of granpde calibrate cases/calibration/table1_airlag.toml --json")
    s.add_argument("--steps", type=int, default=12)
    b = sub.add_parser("bounds")
    b.add_argument("--max", type=float, nargs="+", required=True, help="upper bounds of physics.air_lag")
    for p in (s, b):
        p.add_argument("-o", help="write the rows as JSON")
    args = ap.parse_args(argv)
    rows = scan(json.loads(Path(args.fit).read_text()), args.steps) if args.cmd == "scan" else bounds(args.max)
    if args.o:
        write_json(args.o, rows)


if __name__ == "__main__":
    main()
