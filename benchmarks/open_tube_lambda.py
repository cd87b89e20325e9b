"""Does the open-tube predictor's lambda/D have Table 1's U in W?  A linear map at the Table 1 d's.

Table 1 ordered by the flow rate is one U (minimum near 0.65 g/s; benchmarks/table1_phenomenology.py):
8.30, 8.00, 4.50, 4.45, 3.10, 6.50, 9.70 D at 0.39, 0.52, 0.55, 0.60, 0.67, 0.74, 0.80 g/s.  The
temporal fastest mode has no minimum in W (benchmarks/lambda_flatness.py).  This maps, for a grid of
the plug-train constants (n, Pi_0, eta; b = Gamma/D, c_0 = 0.6, D = 3 mm), the open-tube predictor
(granpde.linear.open_tube_mode: absolute -> Re omega_0 and k_0; convective -> the most amplified real
frequency) and the temporal fastest mode over W = 0.3-1.0 g/s at d = 256 and 159 um, and reports:

- at the seven Table 1 conditions: the ratios r159 = lambda(0.80)/lambda(0.60) (measured 2.18) and
  r256 = lambda(0.67)/lambda(0.52) (measured 0.39); whether the seven, ordered by W, form a U (the
  smallest at an interior condition, both ends at least 1.3 times it); the correlation of ln lambda with
  the ln of the measured means;
- over the W grid at each d: whether lambda(W) has an interior minimum;
- the instability's character at each point (absolute / convective / stable);

over all constant sets with a growing wave at all seven conditions, and over those whose celerity is
also >= 0 there.

    python benchmarks/open_tube_lambda.py -o benchmarks/results/open_tube_lambda.json
    python benchmarks/open_tube_lambda.py --table benchmarks/results/open_tube_lambda.json
    python benchmarks/open_tube_lambda.py --stats benchmarks/results/open_tube_lambda.json

``--stats`` prints, from a results file, the numbers docs/plugs.md quotes beyond the table: the
characters at the seven conditions over the sets growing at all seven, the open/temporal lambda ratio
(median, quartiles, largest and where) over the points of the sets with celerity >= 0 at all seven,
and the deepest interior minimum in W of those sets at each d with its lambda/D series.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from lambda_flatness import CONDITIONS as _BY_D  # the one list of Table 1's conditions

from granpde.jsonio import read_json, write_json

#: the seven distinct Table 1 conditions (d m, W kg/s, measured mean lambda/D), ordered by W
CONDITIONS = sorted(_BY_D, key=lambda c: c[1])
GRID = {"n": [2.0, 3.0, 4.0, 6.0, 9.0, 14.0, 20.0], "Pi0": [0.01, 0.05, 0.2, 1.0], "eta": [1.0, 3.0, 10.0, 30.0, 100.0]}
W_GRID = [0.3e-3, 0.36e-3, 0.45e-3, 0.6e-3, 0.8e-3, 1.0e-3]


def _point(case):
    from granpde import linear
    from granpde.analysis import regime

    g = case.with_overrides({"forcing.mode": "gravity"})
    m = linear.open_tube_mode(g, full=False)
    f = regime.fastest(case)
    return {"open": m["wavelength"] / case.D, "open_cel": m["celerity"] / case.v0, "character": m["character"],
            "temporal": f["lambda_over_D"], "temporal_cel": f["celerity_over_v0"]}


def _u_shape(lam) -> bool:
    lam = np.asarray(lam)
    i = int(np.argmin(lam))
    return bool(0 < i < lam.size - 1 and lam[0] >= 1.3 * lam[i] and lam[-1] >= 1.3 * lam[i])


def scan() -> dict:
    from granpde import load_case

    base = load_case(ROOT / "cases" / "table1" / "run01.toml")
    meas = np.log([c[2] for c in CONDITIONS])
    sets = []
    for n, Pi0, eta in itertools.product(*GRID.values()):
        over = {"physics.wall_exponent": n, "physics.granular_pressure": Pi0, "physics.grain_viscosity": eta}
        row = {"n": n, "Pi0": Pi0, "eta": eta, "conditions": [], "W_grid": {}}
        for d, W, _ in CONDITIONS:
            row["conditions"].append(_point(base.with_overrides({**over, "physics.grain_diameter": d, "physics.mass_flow_rate": W})))
        for d in (256e-6, 159e-6):
            row["W_grid"][f"{d * 1e6:.0f}"] = [_point(base.with_overrides({**over, "physics.grain_diameter": d, "physics.mass_flow_rate": W}))
                                              for W in W_GRID]
        for key in ("open", "temporal"):
            lam = np.array([p[key] for p in row["conditions"]])
            cel = np.array([p[key + "_cel"] for p in row["conditions"]])
            ok = bool(np.all(np.isfinite(lam)) and np.all(np.isfinite(cel)))
            row[key] = {"growing_all": ok, "celerity_ok": ok and bool(np.all(cel >= 0))}
            if ok:
                row[key]["r159"] = float(lam[6] / lam[3])
                row[key]["r256"] = float(lam[4] / lam[1])
                row[key]["u_shape"] = _u_shape(lam)
                row[key]["corr"] = float(np.corrcoef(np.log(lam), meas)[0, 1]) if np.ptp(lam) > 0 else math.nan
            for dkey, pts in row["W_grid"].items():
                g = np.array([p[key] for p in pts])
                row[key][f"interior_min_{dkey}"] = bool(np.all(np.isfinite(g)) and 0 < int(np.argmin(g)) < g.size - 1)
        sets.append(row)
    return {"grid": GRID, "W_grid": W_GRID, "conditions": CONDITIONS, "sets": sets}


def _depths(s: dict, key: str) -> dict:
    """U depths: min of the two ends over the minimum, over the 7 conditions (measured: 2.68) and over the W grid."""
    out = {}
    lam = np.array([p[key] for p in s["conditions"]])
    out["depth_conditions"] = float(min(lam[0], lam[-1]) / lam.min()) if np.all(np.isfinite(lam)) else math.nan
    for dkey, pts in s["W_grid"].items():
        g = np.array([p[key] for p in pts])
        out[f"depth_{dkey}"] = float(min(g[0], g[-1]) / g.min()) if np.all(np.isfinite(g)) else math.nan
    return out


def summary(res: dict) -> list[dict]:
    out = []
    for key in ("open", "temporal"):
        for only_ok in (False, True):
            rows = [{**s[key], **_depths(s, key)} for s in res["sets"]
                    if s[key]["growing_all"] and (s[key]["celerity_ok"] or not only_ok)]

            def rng(name, rows=rows):
                v = [r[name] for r in rows if math.isfinite(r.get(name, math.nan))]
                return [min(v), max(v)] if v else [math.nan, math.nan]

            out.append({"predictor": key, "celerity_ok_only": only_ok, "sets": len(rows),
                        "r159": rng("r159"), "r256": rng("r256"), "u_shape": sum(r["u_shape"] for r in rows),
                        "corr": rng("corr"),
                        "interior_min_256": sum(r["interior_min_256"] for r in rows),
                        "interior_min_159": sum(r["interior_min_159"] for r in rows),
                        "depth_conditions": rng("depth_conditions"), "depth_256": rng("depth_256"),
                        "depth_159": rng("depth_159")})
    chars = {}
    for s in res["sets"]:
        for p in s["conditions"]:
            chars[p["character"]] = chars.get(p["character"], 0) + 1
    out.append({"characters_at_conditions": chars})
    return out


def table(res: dict) -> str:
    lines = ["| predictor | sets | r159 (meas. 2.18) | r256 (meas. 0.39) | U over the 7 conditions (ends ≥ 1.3 × min) | largest U depth over the 7 (meas. 2.68) | corr(ln λ, ln measured) | interior minimum in W, 256 / 159 µm (largest depth) |",
             "|---|---|---|---|---|---|---|---|"]
    for s in res["summary"][:-1]:
        name = s["predictor"] + (", celerity ≥ 0 at all 7" if s["celerity_ok_only"] else ", growing at all 7")
        lines.append(f"| {name} | {s['sets']} | {s['r159'][0]:.2f}–{s['r159'][1]:.2f} | {s['r256'][0]:.2f}–{s['r256'][1]:.2f} | "
                     f"{s['u_shape']} | {s['depth_conditions'][1]:.3f} | {s['corr'][0]:.2f} – {s['corr'][1]:.2f} | "
                     f"{s['interior_min_256']} / {s['interior_min_159']} ({s['depth_256'][1]:.3f} / {s['depth_159'][1]:.3f}) |")
    lines.append(f"\ncharacters at the 7 conditions over all sets: {res['summary'][-1]['characters_at_conditions']}")
    return "\n".join(lines)


def stats(res: dict) -> str:
    """The numbers behind docs/plugs.md's reading of the map (see the module docstring)."""
    lines = []
    growing = [s for s in res["sets"] if s["open"]["growing_all"]]
    chars: dict = {}
    for s in growing:
        for p in s["conditions"]:
            chars[p["character"]] = chars.get(p["character"], 0) + 1
    lines.append(f"open, growing at all 7: {len(growing)} sets; characters at the 7 conditions: {chars}")
    ok = [s for s in growing if s["open"]["celerity_ok"]]
    ratios = [(p["open"] / p["temporal"], s, CONDITIONS[i]) for s in ok for i, p in enumerate(s["conditions"])]
    r = np.array([x[0] for x in ratios])
    q1, med, q3 = np.percentile(r, [25, 50, 75])
    chars_ok = sorted({p["character"] for s in ok for p in s["conditions"]})
    lines.append(f"open, celerity >= 0 at all 7: {len(ok)} sets, {r.size} points, characters {chars_ok}; "
                 f"open/temporal lambda: median {med:.3f}, quartiles {q1:.3f}-{q3:.3f}, range {r.min():.3f}-{r.max():.3f}")
    top, s, cond = max(ratios, key=lambda x: x[0])
    lines.append(f"  largest ratio {top:.2f} at W = {cond[1] * 1e3:.2f} g/s, d = {cond[0] * 1e6:.0f} um "
                 f"(n = {s['n']:g}, Pi0 = {s['Pi0']:g} Pa, eta = {s['eta']:g} Pa s)")
    for dkey in ("256", "159"):
        best = None
        for s in ok:
            g = np.array([p["open"] for p in s["W_grid"][dkey]])
            if np.all(np.isfinite(g)) and 0 < int(np.argmin(g)) < g.size - 1:
                depth = float(min(g[0], g[-1]) / g.min())
                if best is None or depth > best[0]:
                    best = (depth, s, g)
        if best is None:
            lines.append(f"d = {dkey} um: no interior minimum in W among the celerity >= 0 sets")
            continue
        depth, s, g = best
        w = res["W_grid"][int(np.argmin(g))] * 1e3
        lines.append(f"d = {dkey} um: deepest interior minimum {depth:.3f} (n = {s['n']:g}, Pi0 = {s['Pi0']:g} Pa, "
                     f"eta = {s['eta']:g} Pa s): lambda/D " + ", ".join(f"{x:.2f}" for x in g)
                     + " at W = " + ", ".join(f"{x * 1e3:.2f}" for x in res["W_grid"]) + f" g/s; minimum at {w:.2f} g/s")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output")
    ap.add_argument("--table", metavar="RESULTS.json")
    ap.add_argument("--stats", metavar="RESULTS.json")
    args = ap.parse_args(argv)
    if args.stats:
        print(stats(read_json(args.stats)))
        return 0
    if args.table:
        res = read_json(args.table)
        res["summary"] = summary(res)
        print(table(res))
        return 0
    warnings.simplefilter("ignore", RuntimeWarning)
    t0 = time.process_time()
    res = scan()
    res["summary"] = summary(res)
    res["cpu_s"] = time.process_time() - t0
    if args.output:
        write_json(args.output, res, default=lambda x: x.item() if hasattr(x, "item") else str(x))
    print(table(res))
    print(f"CPU {res['cpu_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
