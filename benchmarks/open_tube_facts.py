"""The single numbers docs/plugs.md quotes about the open-tube predictor, each printed by one section.

    python benchmarks/open_tube_facts.py [SECTION ...]

Sections (all by default):

- ``grid``: :func:`granpde.linear.pinch_point` over the calibration's starting grid of
  ``cases/calibration/table1.toml`` (4 x 4 x 4, log-spaced between the bounds) at run 1 with gravity
  forcing: the sets where the continuation ended away from the reported pinch (``k_continued`` vs
  ``k0``), whether that end is a pinch, and the character;
- ``saddles``: ω_0 and k_0 D of the two shipped open tubes (``open_tube_mode``) and where
  ``pinch_point``'s continuation ended;
- ``absolute``: on ``cases/open_tube.toml``, the group velocity at the temporal maximum and the
  open-tube against the temporal λ;
- ``flow_rate``: ``pinch_point`` on ``cases/open_tube.toml`` at W = 2.0 and 2.2 g/s (docs/physics.md
  section 8): the highest pinch's growth, and the ω at the continuation's end;
- ``fit``: at the session-3 temporal 1,3,6,8 fit of ``table1.toml`` (n = 2, Π_0 = 0.1144 Pa,
  η = 2.014 Pa s; ``benchmarks/results/calibration_fit_1368.json``), the group velocity / v_0 and the
  open-tube over temporal λ at the seven Table 1 conditions;
- ``splits``: run 5's held-out prediction in each split of the open-tube splits file;
- ``weber_bond``: the temporal predictor at the constants of the open-tube ``weber_bond`` 1,3,6,8 fit
  (first split of ``calibration_splits_table1_weber_bond_open_tube.json``);
- ``cost``: CPU per call (``time.process_time``, 5 calls) of ``open_tube_mode`` (full and not),
  ``pinch_point`` (default steps and steps = 20) and ``regime.fastest`` on the two shipped tubes and
  run 1 with gravity forcing.

Costs depend on the machine and its load; quote them with the load.
"""

from __future__ import annotations

import itertools
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from granpde.jsonio import read_json

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
GRAVITY = {"forcing.mode": "gravity"}


def _case(name, over=None):
    from granpde import load_case

    c = load_case(ROOT / "cases" / name)
    return c.with_overrides(over) if over else c


def grid():
    from granpde import linear
    from granpde.analysis.calibrate import load_calibration

    calib = load_calibration(ROOT / "cases" / "calibration" / "table1.toml")
    pts = calib.grid_points
    axes = {f.key: [f.value(x) for x in np.linspace(0.0, 1.0, pts)] for f in calib.free}
    base = _case("table1/run01.toml", GRAVITY)
    moved = 0
    for values in itertools.product(*axes.values()):
        over = dict(zip(axes, values))
        c = base.with_overrides(over)
        p = linear.pinch_point(c)
        if abs(p["k_continued"] - p["k0"]) <= 1e-6 * max(abs(p["k0"]), 1.0 / c.D):
            continue
        moved += 1
        A = linear.polynomial_matrix(linear._as_model(c))
        k = p["k_continued"]
        w = _saddle_omega(A, k)
        level = 2.0 * max(p["temporal_growth"], 0.0) + 1.0 + abs(w.imag)
        label = ", ".join(f"{key.split('.')[-1]} = {v:.4g}" for key, v in over.items())
        print(f"  {label}: the continuation ended at kD = {k * c.D:.4g}, omega = {w:.4g} 1/s "
              f"(a pinch: {linear._pinches(A, k, w, level, c.D)}); reported k0 D = {p['k0'] * c.D:.4g}, "
              f"omega0 = {p['omega0']:.4g} 1/s, {p['character']}")
    print(f"grid: {moved} of {pts ** len(axes)} sets of {calib.path.name}'s starting grid at run 1 where the "
          "continuation did not end on the reported pinch")


def _saddle_omega(A, k):
    """omega on the branch of A(k) whose d omega/dk is smallest at k (the saddle's branch)."""
    from granpde import linear

    best = None
    for lr in np.linalg.eigvals(A[0] + k * A[1] + k * k * A[2]):
        lam, dl = linear._branch_derivative(A, k, lr)
        if best is None or abs(dl) < abs(best[1]):
            best = (lam, dl)
    return complex(1j * best[0])


def saddles():
    from granpde import linear

    for name in ("open_tube.toml", "open_tube_convective.toml"):
        c = _case(name)
        m = linear.open_tube_mode(c)
        p = linear.pinch_point(c)
        print(f"saddles: {name}: {m['character']}, omega0 = {m['omega0']:.6g} 1/s, k0 D = {m['k0'] * c.D:.5g}; "
              f"pinch_point: omega0 = {p['omega0']:.6g}, continuation ended at kD = {p['k_continued'] * c.D:.5g}")


def absolute():
    from granpde import linear
    from granpde.analysis import regime

    c = _case("open_tube.toml")
    p = linear.pinch_point(c)
    m = linear.open_tube_mode(c)
    f = regime.fastest(c)
    lo, lt = m["wavelength"] / c.D, f["lambda_over_D"]
    print(f"absolute: open_tube.toml: group velocity at the temporal maximum {p['group_velocity']:.4g} m/s "
          f"({p['group_velocity'] / c.v0:.4g} v_0); lambda/D open {lo:.4g}, temporal {lt:.4g} "
          f"(differ by {abs(lo / lt - 1) * 100:.2g} %)")


def flow_rate():
    from granpde import linear

    for W in (2.0e-3, 2.2e-3):
        c = _case("open_tube.toml", {"physics.mass_flow_rate": W})
        p = linear.pinch_point(c)
        A = linear.polynomial_matrix(linear._as_model(c))
        w = _saddle_omega(A, p["k_continued"])
        print(f"flow_rate: open_tube.toml at W = {W * 1e3:.1f} g/s: {p['character']}, absolute growth "
              f"{p['absolute_growth']:.4g} 1/s (k0 D = {p['k0'] * c.D:.4g}); the continuation ended at "
              f"kD = {p['k_continued'] * c.D:.4g}, Im omega = {w.imag:.4g} 1/s")


def _table1_conditions():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from lambda_flatness import CONDITIONS

    return sorted(CONDITIONS, key=lambda c: c[1])


def fit():
    from granpde import linear
    from granpde.analysis import regime

    params = json.loads((RESULTS / "calibration_fit_1368.json").read_text())["params"]
    base = _case("table1/run01.toml", params)
    vg, ratio = [], []
    for d, W, _ in _table1_conditions():
        c = base.with_overrides({"physics.grain_diameter": d, "physics.mass_flow_rate": W})
        g = c.with_overrides(GRAVITY)
        vg.append(linear.pinch_point(g)["group_velocity"] / g.v0)
        ratio.append(linear.open_tube_mode(g, full=False)["wavelength"] / c.D / regime.fastest(c)["lambda_over_D"])
    label = ", ".join(f"{key.split('.')[-1]} = {v:.4g}" for key, v in params.items())
    print(f"fit: {label}: group velocity / v_0 "
          f"{min(vg):.3f}-{max(vg):.3f}; open/temporal lambda - 1: "
          + ", ".join(f"{(r - 1) * 100:+.2f} %" for r in ratio))


def splits():
    res = read_json(RESULTS / "calibration_splits_table1_open_tube.json")  # calibration_splits' strict JSON: null -> NaN
    for s in res["splits"]:
        r5 = [p for p in s["predictions"] if p["run"] == 5]
        if r5:
            print(f"splits: train {','.join(map(str, s['train']))}: run 5 predicted {r5[0]['lambda_over_D']:.4g} D "
                  f"(measured {r5[0]['measured']} ± {r5[0]['sigma']}), celerity {r5[0]['celerity_over_v0']:.3g} v_0")


def weber_bond():
    from granpde.analysis import calibrate

    s = read_json(RESULTS / "calibration_splits_table1_weber_bond_open_tube.json")["splits"][0]
    calib = calibrate.load_calibration(ROOT / "cases" / "calibration" / "table1_weber_bond.toml")
    held = [r for r in calib.runs if r.run not in s["train"]]
    rows = calibrate.predict(calib, s["params"], held)
    err = [abs(r["error_D"]) for r in rows]
    print(f"weber_bond: train {','.join(map(str, s['train']))}, params {s['params']}; temporal predictor: "
          + ", ".join(f"run {r['run']} {r['lambda_over_D']:.2f} D" for r in rows)
          + f"; within sigma {sum(r['within_sigma'] for r in rows)} of {len(rows)}, mean |error| {np.mean(err):.3f} D")


def cost():
    from granpde import linear
    from granpde.analysis import regime

    def t(f, reps=5):
        t0 = time.process_time()
        for _ in range(reps):
            f()
        return (time.process_time() - t0) / reps

    for name, over in (("open_tube.toml", None), ("open_tube_convective.toml", None), ("table1/run01.toml", GRAVITY)):
        c = _case(name, over)
        print(f"cost: {name}: open_tube_mode {t(lambda c=c: linear.open_tube_mode(c)):.3f} s, full=False "
              f"{t(lambda c=c: linear.open_tube_mode(c, full=False)):.3f} s, pinch_point "
              f"{t(lambda c=c: linear.pinch_point(c)):.3f} s (steps=20 {t(lambda c=c: linear.pinch_point(c, steps=20)):.3f} s), "
              f"regime.fastest {t(lambda c=c: regime.fastest(c)):.4f} s")


SECTIONS = {"grid": grid, "saddles": saddles, "absolute": absolute, "flow_rate": flow_rate, "fit": fit, "splits": splits,
            "weber_bond": weber_bond, "cost": cost}


def main(argv=None):
    names = (argv if argv is not None else sys.argv[1:]) or list(SECTIONS)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        raise SystemExit(f"unknown section(s) {unknown}; choose from {list(SECTIONS)}")
    warnings.simplefilter("ignore", RuntimeWarning)
    for n in names:
        SECTIONS[n]()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
