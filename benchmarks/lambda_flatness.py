"""Why the fastest linear lambda/D hardly moves across Table 1, and what each closure law can change.

Part 1 (``conditions``): at the seven distinct Table 1 conditions (D = 3 mm, c_0 = 0.6) the grain
speed's relaxation rate R = 2g/v_0 + Lambda (wall stress plus the air's Darcy drag, Lambda =
mu_a/(rho_s c_0 K(c_0))), the viscous length 2 pi (eta/(rho_s c_0 R))^(1/2)/D at eta = 1 Pa s, and
the eta that this length would need to give the measured lambda/D (lambda^2 R, relative to run 1's).

Part 2 (``laws``): for each capillary law x viscosity law, over a grid of the free constants
(n, Pi_0, eta or eta*, c_0, Gamma), the fastest linear mode at the seven conditions; reported: the
range of the ratios r159 = lambda(159 um, 0.80 g/s)/lambda(159 um, 0.60 g/s) (measured 2.18) and
r256 = lambda(256 um, 0.67 g/s)/lambda(256 um, 0.52 g/s) (measured 0.39), over all grid points and
over those with celerity >= 0 at all seven; and the spread (max/min over the conditions) of
lambda/(viscous length), whose median near 1 says that lambda follows (eta/R)^(1/2).

Part 3 (``--optimise``): for each capillary law (constant viscosity, eta = 10 Pa s: the ratios do not
depend on eta's scale), Nelder-Mead over (log n, log Pi_0, log Gamma, c_0) from 12 starts, minimising
(ln(r159/2.18))^2 + (ln(r256/0.39))^2: how close any constants come to the measured trends.

Part 4 (``--ordering``): the local slopes of the fastest linear lambda against W at the two sizes,
S159 = ln(lambda(159, 0.80)/lambda(159, 0.60))/ln(0.80/0.60) and S256 = ln(lambda(256, 0.67)/
lambda(256, 0.52))/ln(0.67/0.52) (Table 1: +2.71 and -3.74), over part 2's grid for each law, the
regime map's grid (cases/calibration/regime_table1.toml: n, Pi_0, eta, grain stress on/off, c_0),
the calibrated constants (benchmarks/results/calibration_fit_*.json, each with its calibration
file's base case and fixed options, physics.air_lag included) and part 3's optimised constants.
Reported per set: the points with a growing mode at the four conditions (fastest mode inside the kD
grid), the range of S159 - S256, how many have S159 > S256 (Table 1's ordering) and S159 > 0 > S256
(its signs), and the same difference for the viscous-length estimate lambda ~ (eta/R)^(1/2),
R = (1 - phi) 2g/v_0 + Lambda (phi the air's weight share), whose slope is (alpha + s)/2 for
eta ~ v_0^alpha, s = (1 - phi)(2g/v_0)/R; the lambda/D at all seven conditions of every point with
Table 1's ordering.

Usage::

    python benchmarks/lambda_flatness.py -o benchmarks/results/lambda_flatness.json
    python benchmarks/lambda_flatness.py --optimise -o benchmarks/results/lambda_flatness_optimised.json
    python benchmarks/lambda_flatness.py --ordering -o benchmarks/results/lambda_ordering.json
    python benchmarks/lambda_flatness.py --table benchmarks/results/lambda_flatness.json
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from pathlib import Path

import numpy as np

from granpde.jsonio import dumps_json, read_json, write_json

ROOT = Path(__file__).resolve().parents[1]
#: the distinct Table 1 conditions (d mid-range m, W kg/s) and their measured mean lambda/D
CONDITIONS = [
    (256e-6, 0.39e-3, 8.3), (256e-6, 0.52e-3, 8.0), (256e-6, 0.55e-3, 4.5), (256e-6, 0.67e-3, 3.1),
    (159e-6, 0.60e-3, 4.45), (159e-6, 0.74e-3, 6.5), (159e-6, 0.80e-3, 9.7),
]
MEASURED = {"r159": 9.7 / 4.45, "r256": 3.1 / 8.0}
GRID = {
    "n": [2.0, 3.0, 5.0, 8.0, 12.0, 20.0],
    "Pi0": [0.01, 0.1, 1.0, 5.0],
    "eta": [1.0, 10.0, 100.0],  # Pa s (constant); eta* = 10x these (inertial: 0.016-0.032 Pa s per unit eta*)
    "c0": [0.5, 0.6],
    "Gamma": [0.01, 0.072, 0.5],
}
LAWS = [(cap, visc) for cap in ("gamma_over_D", "weber", "weber_bond") for visc in ("constant", "inertial")]
#: part 4: the four conditions of the two slopes, in this order (256 um: 0.52, 0.67 g/s; 159 um: 0.60, 0.80 g/s)
ORDER = [CONDITIONS[1], CONDITIONS[3], CONDITIONS[4], CONDITIONS[6]]
LN_W = {"S159": math.log(0.80 / 0.60), "S256": math.log(0.67 / 0.52)}
MEASURED_SLOPES = {"S159": math.log(9.7 / 4.45) / LN_W["S159"], "S256": math.log(3.1 / 8.0) / LN_W["S256"]}
#: part 4: the regime map's axes other than d and W (cases/calibration/regime_table1.toml), the paper's b = Gamma/D
REGIME_MAP = {
    "physics.wall_exponent": [4.0, 6.0, 8.0, 12.0, 20.0],
    "physics.granular_pressure": [0.02, 0.2, 2.0],
    "physics.grain_viscosity": [5.0, 20.0, 100.0, 200.0],
    "terms.grain_stress": [True, False],
    "physics.compactness": [0.45, 0.6],
}


def _base():
    from granpde import load_case

    return load_case(ROOT / "cases" / "table1" / "run01.toml")


def conditions() -> list[dict]:
    base = _base()
    ph = base.physics
    rows = []
    for d, W, meas in CONDITIONS:
        case = base.with_overrides({"physics.grain_diameter": d, "physics.mass_flow_rate": W})
        c0, v0 = ph.compactness, case.v0
        lam = ph.air_viscosity / (ph.grain_density * c0 * (1 - c0) ** 3 * d * d / (180 * c0 * c0))
        R = 2 * ph.gravity / v0 + lam
        rows.append({"d_um": d * 1e6, "W_g_s": W * 1e3, "v0": v0, "2g_over_v0": 2 * ph.gravity / v0, "Lambda": lam, "R": R,
                     "viscous_length_over_D_eta1": 2 * math.pi * math.sqrt(1.0 / (ph.grain_density * c0 * R)) / case.D,
                     "measured_lambda_over_D": meas, "needed_eta_rel": meas * meas * R})
    ref = rows[1]["needed_eta_rel"]
    for r in rows:
        r["needed_eta_rel"] /= ref
    return rows


def _law_overrides(cap: str, visc: str, n, Pi0, eta, c0, gam) -> dict:
    """Case overrides of one point of part 2's grid (eta* = 10 eta for the inertial law)."""
    over = {"physics.wall_exponent": n, "physics.granular_pressure": Pi0, "physics.compactness": c0,
            "physics.surface_tension": gam, "physics.capillary_law": cap, "physics.viscosity_law": visc}
    if visc == "inertial":
        over["physics.grain_viscosity_number"] = 10.0 * eta
    else:
        over["physics.grain_viscosity"] = eta
    return over


def law_scan(cap: str, visc: str) -> dict:
    from granpde.analysis import regime

    base = _base()
    kD = np.geomspace(0.01, 40.0, 240)
    r159, r256, r159_ok, r256_ok, spread = [], [], [], [], []
    for n, Pi0, eta, c0, gam in itertools.product(*GRID.values()):
        over = _law_overrides(cap, visc, n, Pi0, eta, c0, gam)
        lam, cel, est = [], [], []
        for d, W, _ in CONDITIONS:
            case = base.with_overrides({**over, "physics.grain_diameter": d, "physics.mass_flow_rate": W})
            f = regime.fastest(case, kD)
            lam.append(f["lambda_over_D"])
            cel.append(f["celerity_over_v0"])
            ph = case.physics
            K = (1 - c0) ** 3 * d * d / (180 * c0 * c0)
            R = 2 * ph.gravity / case.v0 + ph.air_viscosity / (ph.grain_density * c0 * K)
            est.append(2 * math.pi * math.sqrt(case.eta / (ph.grain_density * c0 * R)) / case.D)
        if not all(math.isfinite(x) for x in lam):
            continue
        a, b = lam[6] / lam[4], lam[3] / lam[1]
        r159.append(a)
        r256.append(b)
        if all(x >= 0 for x in cel):
            r159_ok.append(a)
            r256_ok.append(b)
        q = np.array(lam) / np.array(est)
        spread.append(float(q.max() / q.min()))

    def rng(x):
        return [float(min(x)), float(max(x))] if x else [math.nan, math.nan]

    return {"capillary_law": cap, "viscosity_law": visc, "points": int(np.prod([len(v) for v in GRID.values()])),
            "growing_everywhere": len(r159), "celerity_ok": len(r159_ok),
            "r159_range": rng(r159), "r256_range": rng(r256), "r159_range_celerity_ok": rng(r159_ok),
            "r256_range_celerity_ok": rng(r256_ok), "spread_lambda_over_estimate_median": float(np.median(spread)) if spread else math.nan}


def optimise(cap: str, starts=None) -> list[dict]:
    from scipy.optimize import minimize

    from granpde.analysis import regime

    base = _base()
    kD = np.geomspace(0.01, 40.0, 240)
    conds = [CONDITIONS[1], CONDITIONS[3], CONDITIONS[4], CONDITIONS[6]]  # 256/0.52, 256/0.67, 159/0.60, 159/0.80

    def modes(x):
        n, Pi0, gam, c0 = math.exp(x[0]), math.exp(x[1]), math.exp(x[2]), float(x[3])
        if not (0.3 < c0 < 0.63 and 1.0 < n < 60.0):
            return None
        over = {"physics.wall_exponent": n, "physics.granular_pressure": Pi0, "physics.surface_tension": gam,
                "physics.compactness": c0, "physics.capillary_law": cap, "physics.grain_viscosity": 10.0}
        return [regime.fastest(base.with_overrides({**over, "physics.grain_diameter": d, "physics.mass_flow_rate": W}), kD)
                for d, W, _ in conds]

    def objective(x):
        m = modes(x)
        if m is None or not all(math.isfinite(f["lambda_over_D"]) for f in m):
            return 100.0
        r256, r159 = m[1]["lambda_over_D"] / m[0]["lambda_over_D"], m[3]["lambda_over_D"] / m[2]["lambda_over_D"]
        return math.log(r159 / MEASURED["r159"]) ** 2 + math.log(r256 / MEASURED["r256"]) ** 2

    gams = [0.02, 0.3]
    starts = starts or [(math.log(n), math.log(p), math.log(g), c) for n, p, g, c in
                        itertools.product([2.5, 6.0, 15.0], [0.03, 0.5], gams, [0.5, 0.6])]
    out = []
    for x0 in starts:
        res = minimize(objective, x0, method="Nelder-Mead", options={"maxfev": 120, "xatol": 1e-3, "fatol": 1e-5})
        m = modes(res.x)
        ok = m is not None and all(math.isfinite(f["lambda_over_D"]) for f in m)
        out.append({"capillary_law": cap, "objective": float(res.fun), "n": math.exp(res.x[0]), "Pi0": math.exp(res.x[1]),
                    "Gamma": math.exp(res.x[2]), "c0": float(res.x[3]),
                    "lambda_over_D_eta10": [f["lambda_over_D"] for f in m] if ok else None,
                    "celerity_over_v0": [f["celerity_over_v0"] for f in m] if ok else None,
                    "r256": m[1]["lambda_over_D"] / m[0]["lambda_over_D"] if ok else math.nan,
                    "r159": m[3]["lambda_over_D"] / m[2]["lambda_over_D"] if ok else math.nan})
    return sorted(out, key=lambda r: r["objective"])


def slopes(lam) -> dict:
    """S159 and S256 from lambda at :data:`ORDER`'s four conditions (256: 0.52, 0.67; 159: 0.60, 0.80 g/s)."""
    return {"S159": math.log(lam[3] / lam[2]) / LN_W["S159"], "S256": math.log(lam[1] / lam[0]) / LN_W["S256"]}


def _viscous(case) -> tuple[float, float]:
    """The viscous-length estimate 2 pi (eta/(rho_s c_0 R))^(1/2)/D, R = (1 - phi) 2g/v_0 + Lambda, and s, the
    wall's share (1 - phi)(2g/v_0)/R of R (phi: the air's weight share, 0 unless set)."""
    ph = case.physics
    wall = (1.0 - case.air_weight_share) * 2.0 * ph.gravity / case.v0
    R = wall + case.darcy_drag
    return 2 * math.pi * math.sqrt(case.eta / (ph.grain_density * ph.compactness * R)) / case.D, wall / R


def ordering_point(base, over: dict, kD) -> dict:
    """Part 4 at one set of constants: the fastest mode at :data:`ORDER`'s conditions, its two slopes and the
    estimate's; where S159 > S256 also lambda/D and the celerity at all seven Table 1 conditions.

    Returns
    -------
    dict
        ``lambda_over_D`` (four), ``celerity_min`` (/v_0, the lowest of the four), ``at_edge`` (any fastest
        mode at an end of the kD grid), ``refused`` (no basic state at a condition); with a growing mode inside
        the grid at all four: ``S159``, ``S256``, ``S159_estimate``, ``S256_estimate`` (the viscous length's,
        :func:`_viscous`) and ``s`` (its wall share at the four); where S159 > S256 ``lambda_over_D_table1`` and
        ``celerity_over_v0_table1`` at :data:`CONDITIONS`.
    """
    from granpde.analysis import regime
    from granpde.case import NoBasicState

    row = {"lambda_over_D": [], "celerity_min": math.nan, "at_edge": False}
    est, s, cel = [], [], []
    for d, W, _ in ORDER:
        try:
            case = base.with_overrides({**over, "physics.grain_diameter": d, "physics.mass_flow_rate": W})
        except NoBasicState as exc:
            return {**row, "refused": str(exc)}
        f = regime.fastest(case, kD)
        e, si = _viscous(case)
        row["lambda_over_D"].append(f["lambda_over_D"])
        cel.append(f["celerity_over_v0"])
        est.append(e)
        s.append(si)
        row["at_edge"] = row["at_edge"] or (f["at_edge"] and math.isfinite(f["lambda_over_D"]))
    if all(math.isfinite(x) for x in row["lambda_over_D"]) and not row["at_edge"]:
        row["celerity_min"] = min(cel)
        row.update(slopes(row["lambda_over_D"]))
        row.update({k + "_estimate": v for k, v in slopes(est).items()})
        row["s"] = s
        if row["S159"] > row["S256"]:
            modes = [regime.fastest(base.with_overrides({**over, "physics.grain_diameter": d, "physics.mass_flow_rate": W}), kD)
                     for d, W, _ in CONDITIONS]
            row["lambda_over_D_table1"] = [m["lambda_over_D"] for m in modes]
            row["celerity_over_v0_table1"] = [m["celerity_over_v0"] for m in modes]
    return row


def ordering_summary(rows: list[dict]) -> dict:
    """Counts and ranges of part 4 over one set's rows (:func:`ordering_point`)."""
    ok = [r for r in rows if "S159" in r]
    diff = [r["S159"] - r["S256"] for r in ok]
    est = [r["S159_estimate"] - r["S256_estimate"] for r in ok]

    def rng(x):
        return [float(min(x)), float(max(x))] if x else [math.nan, math.nan]

    ordered = [r for r in ok if r["S159"] > r["S256"]]
    return {"points": len(rows), "growing": len(ok), "at_edge": sum(bool(r["at_edge"]) for r in rows),
            "refused": sum("refused" in r for r in rows),
            "S159_range": rng([r["S159"] for r in ok]), "S256_range": rng([r["S256"] for r in ok]),
            "diff_range": rng(diff), "ordered": len(ordered),
            "ordered_celerity_ok": sum(all(c >= 0 for c in r["celerity_over_v0_table1"]) for r in ordered),
            "data_signs": sum(r["S159"] > 0 > r["S256"] for r in ok),
            "data_signs_celerity_ok": sum(r["S159"] > 0 > r["S256"] and all(c >= 0 for c in r["celerity_over_v0_table1"])
                                          for r in ordered),
            "estimate_diff_range": rng(est), "estimate_ordered": sum(x > 0 for x in est),
            "s_range": [rng([r["s"][i] for r in ok]) for i in range(len(ORDER))]}


def ordering_sets(grid=None, regime_map=None, fits=None, optimised=None) -> list[dict]:
    """Part 4's sets of constants: ``(name, base case, list of overrides, kD, extra)`` for each law over ``grid``
    (default :data:`GRID`), the regime map's ``regime_map`` (default :data:`REGIME_MAP`), each calibration fit
    file of ``fits`` (default ``benchmarks/results/calibration_fit_*.json``, its calibration file's base case
    with its fixed options) and part 3's best constants per law from ``optimised`` (default
    ``benchmarks/results/lambda_flatness_optimised.json``; ``[]``: none)."""
    from granpde.analysis import calibrate, regime

    grid = GRID if grid is None else grid
    regime_map = REGIME_MAP if regime_map is None else regime_map
    fits = sorted((ROOT / "benchmarks" / "results").glob("calibration_fit_*.json")) if fits is None else fits
    if optimised is None:
        optimised = ROOT / "benchmarks" / "results" / "lambda_flatness_optimised.json"
    base = _base()
    kD = np.geomspace(0.01, 40.0, 240)
    sets = []
    for cap, visc in LAWS:
        pts = [_law_overrides(cap, visc, *x) for x in itertools.product(*grid.values())]
        sets.append({"name": f"grid {cap}/{visc}", "base": base, "points": pts, "kD": kD})
    keys = list(regime_map)
    sets.append({"name": "regime map", "base": base, "kD": regime.DEFAULT_KD,
                 "points": [dict(zip(keys, x)) for x in itertools.product(*regime_map.values())]})
    for path in fits:
        fit = read_json(path)
        calib = calibrate.load_calibration(ROOT / fit["calibration"])
        sets.append({"name": f"fit {Path(path).name}", "base": calib.base, "points": [dict(fit["params"])],
                     "kD": calib.kD, "calibration": calib})
    if optimised:
        res = read_json(optimised)
        pts = []
        for cap, rows in res["optimised"].items():
            r = rows[0]
            pts.append({"physics.wall_exponent": r["n"], "physics.granular_pressure": r["Pi0"],
                        "physics.surface_tension": r["Gamma"], "physics.compactness": r["c0"],
                        "physics.capillary_law": cap, "physics.grain_viscosity": 10.0})
        sets.append({"name": "optimised (part 3)", "base": base, "points": pts, "kD": kD})
    return sets


def ordering(**kwargs) -> dict:
    """Part 4 over :func:`ordering_sets` (keyword arguments passed on): per set its summary and rows
    (``params``, the overrides, with :func:`ordering_point`'s entries); for a fit with the open-tube predictor
    also that predictor's lambda/D and slopes (``open_tube``)."""
    from granpde.analysis import calibrate

    out = []
    for st in ordering_sets(**kwargs):
        keys = sorted({k for over in st["points"] for k in over})
        rows = [{"x": [over.get(k) for k in keys], **ordering_point(st["base"], over, st["kD"])} for over in st["points"]]
        calib = st.get("calibration")
        if calib is not None and calib.predictor != "temporal":
            for over, r in zip(st["points"], rows):
                lam = [calibrate.mode(calib, st["base"].with_overrides({**over, "physics.grain_diameter": d,
                                                                      "physics.mass_flow_rate": W}))["lambda_over_D"]
                       for d, W, _ in ORDER]
                r[calib.predictor] = {"lambda_over_D": lam, **slopes(lam)}
        out.append({"name": st["name"], **ordering_summary(rows), "keys": keys, "rows": rows})
    total = ordering_summary([r for s in out for r in s["rows"]])
    return {"sets": out, "total": total, "measured_slopes": MEASURED_SLOPES, "grid": kwargs.get("grid") or GRID,
            "regime_map": kwargs.get("regime_map") or REGIME_MAP}


def ordering_table(res: dict) -> str:
    f = "{:+.2f} to {:+.2f}".format
    m = res["measured_slopes"]
    lines = [f"| constants | points | growing at the four | S159 − S256 (Table 1: {m['S159'] - m['S256']:+.2f}) | S159 > S256 | "
             f"of which growing, celerity ≥ 0 at all 7 | S159 > 0 > S256 | of which growing, celerity ≥ 0 at all 7 | "
             f"S159 (Table 1: {m['S159']:+.2f}) | "
             f"S256 (Table 1: {m['S256']:+.2f}) | estimate: S159 − S256 | estimate: S159 > S256 |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in [*res["sets"], {"name": "all", **res["total"]}]:
        lines.append(f"| {s['name']} | {s['points']} | {s['growing']} | {f(*s['diff_range'])} | {s['ordered']} | "
                     f"{s['ordered_celerity_ok']} | {s['data_signs']} | {s['data_signs_celerity_ok']} | "
                     f"{f(*s['S159_range'])} | {f(*s['S256_range'])} | {f(*s['estimate_diff_range'])} | {s['estimate_ordered']} |")
    lines += ["", "| constants | point (S159 > S256: the largest S159 − S256, of S159 > 0 > S256, and of those growing "
              "with celerity ≥ 0 at all 7) | S159 | S256 | celerity/v_0 ≥ 0 at all 7 | λ/D at the 7 Table 1 conditions "
              "(256 µm: 0.39, 0.52, 0.55, 0.67; 159 µm: 0.60, 0.74, 0.80 g/s; measured 8.3, 8.0, 4.5, 3.1, 4.45, 6.5, 9.7) |",
              "|---|---|---|---|---|---|"]
    for s in res["sets"]:
        ordered = sorted((r for r in s["rows"] if "lambda_over_D_table1" in r), key=lambda r: r["S256"] - r["S159"])
        signs = [r for r in ordered if r["S159"] > 0 > r["S256"]]
        admissible = [r for r in signs if all(c >= 0 for c in r["celerity_over_v0_table1"])]
        picks = []
        for r in ordered[:1] + signs[:1] + admissible[:1]:  # the largest S159 - S256; of Table 1's signs; and downwards
            if all(r is not q for q in picks):
                picks.append(r)
        for r in picks:
            x = ", ".join(f"{k.split('.')[-1]}={v:.3g}" if isinstance(v, float) else f"{k.split('.')[-1]}={v}"
                          for k, v in zip(s["keys"], r["x"]) if v is not None)
            lam = ", ".join(f"{v:.1f}" for v in r["lambda_over_D_table1"])
            ok = "yes" if all(c >= 0 for c in r["celerity_over_v0_table1"]) else "no"
            lines.append(f"| {s['name']} | {x} | {r['S159']:+.2f} | {r['S256']:+.2f} | {ok} | {lam} |")
    return "\n".join(lines)


def optimised_table(res: dict) -> str:
    lines = ["| capillary law | n | Π_0 (Pa) | Γ (N/m) | c_0 | r159 (meas. 2.18) | r256 (meas. 0.39) | λ/D at η = 10 Pa s (256: 0.52, 0.67; 159: 0.60, 0.80 g/s) | celerity/v_0 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for cap, rows in res["optimised"].items():
        r = rows[0]
        lam = ", ".join(f"{x:.1f}" for x in r["lambda_over_D_eta10"])
        cel = ", ".join(f"{x:.2f}" for x in r["celerity_over_v0"])
        lines.append(f"| {cap} | {r['n']:.3g} | {r['Pi0']:.3g} | {r['Gamma']:.3g} | {r['c0']:.3f} | {r['r159']:.2f} | {r['r256']:.2f} | {lam} | {cel} |")
    return "\n".join(lines)


def table(res: dict) -> str:
    if "sets" in res:
        return ordering_table(res)
    if "optimised" in res:
        return optimised_table(res)
    lines = ["| d (µm) | W (g/s) | v_0 (m/s) | 2g/v_0 (1/s) | Λ (1/s) | R (1/s) | measured λ/D | η needed, rel. to run 1 |",
             "|---|---|---|---|---|---|---|---|"]
    for r in res["conditions"]:
        lines.append(f"| {r['d_um']:.0f} | {r['W_g_s']:.2f} | {r['v0']:.4f} | {r['2g_over_v0']:.0f} | {r['Lambda']:.0f} | {r['R']:.0f} | "
                     f"{r['measured_lambda_over_D']:g} | {r['needed_eta_rel']:.2f} |")
    lines += ["", "| capillary law | viscosity law | growing at all 7 | of which celerity ≥ 0 | r159 (meas. 2.18) | r256 (meas. 0.39) | "
              "r159, celerity ≥ 0 | r256, celerity ≥ 0 | median spread of λ/viscous length |", "|---|---|---|---|---|---|---|---|---|"]
    for r in res["laws"]:
        f = "{:.2f}–{:.2f}".format
        lines.append(f"| {r['capillary_law']} | {r['viscosity_law']} | {r['growing_everywhere']}/{r['points']} | {r['celerity_ok']} | "
                     f"{f(*r['r159_range'])} | {f(*r['r256_range'])} | {f(*r['r159_range_celerity_ok'])} | {f(*r['r256_range_celerity_ok'])} | "
                     f"{r['spread_lambda_over_estimate_median']:.3f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-o", "--output")
    ap.add_argument("--table", metavar="RESULTS.json")
    ap.add_argument("--optimise", action="store_true", help="part 3 only")
    ap.add_argument("--ordering", action="store_true", help="part 4 only: the two local slopes of lambda against W")
    args = ap.parse_args(argv)
    if args.table:
        print(table(read_json(args.table)))
        return
    t0 = time.process_time()
    if args.ordering:
        res = ordering()
        res["cpu_s"] = time.process_time() - t0
        if args.output:
            write_json(args.output, res, indent=None)
        print(ordering_table(res))
        print(f"cpu {res['cpu_s']:.1f} s")
        return
    if args.optimise:
        res = {"optimised": {cap: optimise(cap) for cap in ("gamma_over_D", "weber", "weber_bond")}, "measured": MEASURED}
        res["cpu_s"] = time.process_time() - t0
        if args.output:
            write_json(args.output, res)
        print(optimised_table(res))
        print(f"cpu {res['cpu_s']:.1f} s")
        return
    res = {"conditions": conditions(), "laws": [law_scan(c, v) for c, v in LAWS], "grid": GRID, "measured": MEASURED}
    res["cpu_s"] = time.process_time() - t0
    text = dumps_json(res, indent=1)
    if args.output:
        Path(args.output).write_text(text)
    print(table(res))
    print(f"cpu {res['cpu_s']:.1f} s")


if __name__ == "__main__":
    main()
