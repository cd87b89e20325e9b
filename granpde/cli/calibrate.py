"""``granpde calibrate CALIB.toml --train RUNS [--json]``: fit the plug-train closure to measured wavelengths.

Fits the free constants named in the calibration file to the measured
lambda/D of the training runs (linear theory: the fastest mode, or with
``predictor = "open_tube"`` the open tube's selected wave), with the
celerity constraint; predicts every other run and compares with the constant
predictor (the mean of the training runs).  See
:mod:`granpde.analysis.calibrate`.
"""

from __future__ import annotations

import math

from ..parameters import CaseError
from .common import add_json_argument, print_json

__all__ = ["add_parser", "cmd_calibrate", "parse_runs"]


def parse_runs(text: str) -> list[int]:
    """``"1,3,6,8"`` -> [1, 3, 6, 8] (no repeats)."""
    try:
        runs = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CaseError(f"--train: expected run numbers separated by commas, got {text!r}") from None
    if not runs or len(set(runs)) != len(runs):
        raise CaseError(f"--train: expected distinct run numbers, got {text!r}")
    return runs


def _table(title: str, rows: list[dict]) -> None:
    print(title)
    print(f"  {'run':>3s} {'model':>8s} {'measured':>9s} {'sigma':>6s} {'error':>7s} {'within':>6s} {'celerity/v0':>11s}")
    for r in rows:
        print(
            f"  {r['run']:3d} {r['lambda_over_D']:8.3f} {r['measured']:9.2f} {r['sigma']:6.2f} {r['error_D']:+7.3f} "
            f"{'yes' if r['within_sigma'] else 'no':>6s} {r['celerity_over_v0']:11.4f}"
        )
        if "refused" in r:
            print(f"        no basic state: {r['refused']}")


def cmd_calibrate(args) -> int:
    from ..analysis import calibrate as cal

    calib = cal.load_calibration(args.calibration)
    train = parse_runs(args.train)
    for n in train:
        calib.run(n)
    if len(train) >= len(calib.runs):
        raise CaseError("--train: leave at least one run out to predict")
    res = cal.calibrate(calib, train)
    if args.json:
        print_json(res, indent=1)
        return 0
    where = "the training runs" if res["celerity_at"] == "train" else "every run's conditions"
    print(f"calibration {res['calibration']} (base case {res['base_case']}, predictor {res['predictor']}, objective {res['objective']}, "
          f"celerity/v0 >= {res['celerity_min']:g} at {where})")
    for key, val in res["params"].items():
        f = res["free"][key]
        print(f"  {key} = {val:.6g}   (free in [{f['min']:g}, {f['max']:g}], {f['scale']})")
    ok = "satisfied" if res["constraint_satisfied"] else "VIOLATED"
    print(f"  loss {res['loss']:.6g} after {res['evaluations']} evaluations; constraint {ok}")
    what = "the fastest linear mode" if res["predictor"] == "temporal" else "the open tube's selected linear wave"
    _table(f"training runs {','.join(map(str, train))} (lambda/D of {what}):", res["train_fit"])
    _table("held-out runs:", res["predictions"])
    cp = res["constant_predictor"]
    print(
        f"held out: {res['within_sigma']} of {res['n_heldout']} within sigma, mean |error| {res['mean_abs_error_D']:.3f} D; "
        f"constant predictor ({cp['lambda_over_D']:.3f} D): {cp['within_sigma']} of {res['n_heldout']}, "
        f"{cp['mean_abs_error_D']:.3f} D"
    )
    bc = res["best_constant"]
    print(f"the best any constant can do on these held-out runs: {bc['within_sigma']} of {res['n_heldout']} within sigma; "
          f"mean |error| {bc['mean_abs_error_D']:.3f} D (c = {bc['mean_abs_error_at'][0]:g}-{bc['mean_abs_error_at'][1]:g} D); "
          f"with the most within sigma {bc['mean_abs_error_at_max_within_D']:.3f} D")
    rp = res["repeats"]
    if rp["dof"]:
        print(f"repeat runs (same d and W) {', '.join('/'.join(map(str, g)) for g in rp['groups'])}: one run's scatter about its "
              f"condition's mean {rp['scatter_D']:.2f} D ({rp['dof']} degrees of freedom); a model exact on every condition's "
              f"mean would still miss by {rp['mean_abs_error_D']:.2f} D on average (normal scatter)")
    ce = res["condition_effect"]
    if not math.isnan(ce["F"]):
        print(f"does lambda/D depend on the conditions beyond the repeats' scatter? one-way ANOVA F = {ce['F']:.2f} "
              f"({ce['dof'][0]}, {ce['dof'][1]} dof), p = {ce['p_value']:.3f}")
    em = res["exact_model"]
    if em and em["odds"]:
        t, o, u = em["targets"], em["odds"], em["odds_upper95"]
        print(f"a model exact on every condition's mean meets the targets ({t['within_sigma']} of {res['n_heldout']} within "
              f"sigma, < {t['mean_abs_error_D']:g} D) with probability {o['p_both']:.2f} at that scatter "
              f"(count {o['p_within']:.2f}, error {o['p_error']:.2f}), {u['p_both']:.2f} at its upper 95 % bound "
              f"{em['scatter_upper95_D']:.2f} D")
    print(f"celerity >= 0 at every run: {'yes' if res['celerity_nonnegative_all'] else 'no'}")
    return 0


def add_parser(sub):
    p = sub.add_parser("calibrate", help="fit the plug-train constants to measured lambda/D; predict the other runs")
    p.add_argument("calibration", help="calibration TOML (cases/calibration/)")
    p.add_argument("--train", required=True, metavar="RUNS", help="training runs, e.g. 1,3,6,8")
    add_json_argument(p, "print one JSON object (a held-out run with no growing mode: lambda_over_D null)")
    p.set_defaults(func=cmd_calibrate)

