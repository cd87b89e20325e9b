"""Plug trains in the experiments' own geometry (issue 15, session 6): the Table 1 conditions in a 1 m open tube.

The runs: ``cases/open_tube_table1.toml`` (run 1's conditions; 1 m = 333 D of 3 mm tube, both ends at
P_atm, fed at the top with band-limited inlet noise, the 1,3,6,8 fit's constants of
``benchmarks/results/calibration_fit_1368.json``, beta = 2, free exit) and the sweep
``cases/sweeps/open_tube_table1.toml`` over the seven distinct Table 1 conditions.

Usage::

    python benchmarks/open_tube_table1.py linear [-o JSON]            # open-tube predictor, temporal fastest mode
    python benchmarks/open_tube_table1.py measure RUN.nc [RUN.nc ...] [--stations 0.25 0.5 0.75] [--t-from T]
        [--t-to T] [--window W] [--observe S] [--at-saturation] [--plateau Z0 Z1] [-o JSON]                          # stations: spacing, celerity, lengths, shares
    python benchmarks/open_tube_table1.py table RESULTS.json [--linear JSON] [--periodic DIR]   # the comparison
    python benchmarks/open_tube_table1.py resolution RESULTS.json [MORE.json ...]  # two grids at one condition
    python benchmarks/open_tube_table1.py heldout RESULTS.json [--train 1,3,6,8] [--points N] [--length L] [--json]
    python benchmarks/open_tube_table1.py grids RESULTS.json [MORE.json ...] [--label "saturation + 20 D"]  # one station, every grid

``measure``, at each station z_s (m) over the stored times t >= t_from:

- *spatial*: the profiles in the window [z_s - W/2, z_s + W/2] (W in D, default 40 D); a plug is a run of
  cells above the profile's (min + max)/2 (as ``granpde plugs``), kept only if it lies wholly inside the
  window; spacing = the distance between consecutive plug centres, plug length = the run's length, bubble
  length = the gap between consecutive plugs (each pooled over times: mean and standard deviation);
- *temporal*: the compactness at z_s against time; a passage is a run of times above the series'
  (min + max)/2, its centre the c-weighted mean time; the period T = the time between consecutive
  passages; the celerity = the summed shifts of the cross-correlation between consecutive window
  profiles (each searched within half the mean spacing) over the time they span; lambda_t = celerity x T;
- *counts*: plugs passing z_s in each observation window of ``--observe`` s (default 6 s: 1500 images at
  250 Hz, the experiments' record) against the predictors' omega S/(2 pi);
- *weight*: over the window's cells and the times, the share of the grains' weight rho_s c g carried by
  the air (dP/dz) and by the wall (the wall stress of the closure), overall, in the plugs (c > c_0) and in
  the bubbles (c < c_0).
- *fronts*: in the window's profiles, the 10-90 % widths of the rises (c rising down the tube: the plugs'
  upper faces) and the falls of c between the plugs and bubbles wholly inside the window
  (``granpde.analysis.plugs.front_widths``; medians, cells and m), and the medians of the bubbles' minimum
  and the plugs' maximum c next to them (docs/plugs.md, *Front widths*).

``table`` prints, per condition: the open-tube predictor, the temporal fastest mode, session 5's periodic
saturated train (benchmarks/results/calibration_confirm_table1_dense_1024), each station's measurement and
Table 1's lambda/D +- sigma; and "within one plug count" under three definitions (docs/plugs.md, session 6):
over the tube (|L/lambda - L/lambda_lin| <= 1), over the periodic box of session 5 (50 D) and over the
observation window (|count - omega_lin S/2 pi| <= 1).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from granpde.jsonio import dumps_json, read_json, write_json

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASE = ROOT / "cases/open_tube_table1.toml"
FIT = ROOT / "benchmarks/results/calibration_fit_1368.json"
PERIODIC = ROOT / "benchmarks/results/calibration_confirm_table1_dense_1024"
TABLE1 = ROOT / "data/table1.csv"
#: the seven distinct Table 1 conditions: name -> (d (m), W (kg/s), Table 1 runs)
CONDITIONS = {
    "run01": (256e-6, 0.52e-3, (1, 2)),
    "run03": (256e-6, 0.55e-3, (3,)),
    "run04": (256e-6, 0.67e-3, (4,)),
    "run05": (256e-6, 0.39e-3, (5,)),
    "run06": (159e-6, 0.60e-3, (6, 7)),
    "run08": (159e-6, 0.80e-3, (8, 9)),
    "run10": (159e-6, 0.74e-3, (10,)),
}
BOX_D = 50.0  # session 5's periodic box, in D


def table1() -> dict:
    rows = {}
    for line in TABLE1.read_text().splitlines():
        if line.startswith(("#", "run")):
            continue
        f = line.split(",")
        rows[int(f[0])] = (float(f[8]), float(f[9]))
    return rows


def case_for(name: str, over: dict | None = None):
    from granpde.case import load_case

    d, W, _ = CONDITIONS[name]
    return load_case(CASE, {"physics.grain_diameter": d, "physics.mass_flow_rate": W, **(over or {})})


def condition_of(case) -> str:
    d, W = case.physics.grain_diameter, case.physics.mass_flow_rate
    for name, (dd, ww, _) in CONDITIONS.items():
        if abs(dd - d) < 1e-9 and abs(ww - W) < 1e-9:
            return name
    return f"d{d * 1e6:.0f}_W{W * 1e3:.2f}"


# --------------------------------------------------------------------------- linear
def linear_rows(names=None, over: dict | None = None) -> dict:
    """Per condition: the open-tube predictor and the temporal fastest mode at the case's basic state
    (``over``: case overrides, {"section.key": value})."""
    from granpde import linear
    from granpde.analysis import regime

    out = {}
    for name in names or CONDITIONS:
        case = case_for(name, over)
        D, v0 = case.D, case.v0
        ot = linear.open_tube_mode(case)
        fa = regime.fastest(case)
        k_t = fa["kD"] / D
        out[name] = {
            "v0": v0,
            "open_character": ot["character"],
            "open_lambda_over_D": ot["wavelength"] / D,
            "open_omega": ot["omega"],
            "open_celerity_over_v0": ot["celerity"] / v0,
            "open_spatial_growth": ot["spatial_growth"],
            "absolute_growth": float(np.imag(ot["omega0"])) if np.isfinite(ot["omega0"]) else math.nan,
            "group_velocity_over_v0": ot["group_velocity"] / v0,
            "temporal_lambda_over_D": fa["lambda_over_D"],
            "temporal_growth": fa["growth"],
            "temporal_celerity_over_v0": fa["celerity_over_v0"],
            "temporal_omega": fa["celerity"] * k_t,
        }
    return out


def cmd_linear(a) -> None:
    from granpde.parameters import parse_override

    over = {f"{sec}.{key}": value for sec, key, value in map(parse_override, a.set or [])}
    rows = linear_rows(a.conditions, over)
    print("condition | v0 (m/s) | character | open-tube: lambda/D, omega (rad/s), celerity/v0, -Im k (1/m) | absolute growth (1/s) "
          "| group velocity/v0 | temporal: lambda/D, omega (rad/s), growth (1/s), celerity/v0")
    for name, r in rows.items():
        print(f"{name} | {r['v0']:.4f} | {r['open_character']} | {r['open_lambda_over_D']:.3f}, {r['open_omega']:.2f}, "
              f"{r['open_celerity_over_v0']:.3f}, {r['open_spatial_growth']:.2f} | {r['absolute_growth']:.4f} | "
              f"{r['group_velocity_over_v0']:.3f} | {r['temporal_lambda_over_D']:.3f}, {r['temporal_omega']:.2f}, "
              f"{r['temporal_growth']:.3f}, {r['temporal_celerity_over_v0']:.3f}")
    if a.output:
        write_json(a.output, rows)


# --------------------------------------------------------------------------- measure
def _runs_above(x: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the runs of True in x (not periodic), stop exclusive."""
    e = np.diff(np.concatenate(([0], x.astype(np.int8), [0])))
    return list(zip(np.nonzero(e == 1)[0], np.nonzero(e == -1)[0]))


def window_plugs(profile: np.ndarray, dz: float) -> dict:
    """Plugs wholly inside a (non-periodic) window profile: centres, lengths, bubble lengths (m)."""
    x = np.asarray(profile, dtype=float)
    thr = 0.5 * (x.min() + x.max())
    runs = [(s, e) for s, e in _runs_above(x > thr) if s > 0 and e < x.size]
    centres, lengths = [], []
    for s, e in runs:
        w = x[s:e] - thr
        centres.append(((np.arange(s, e) + 0.5) * w).sum() / w.sum() * dz)
        lengths.append((e - s) * dz)
    bubbles = [(runs[i + 1][0] - runs[i][1]) * dz for i in range(len(runs) - 1)]
    return {"centres": np.array(centres), "lengths": np.array(lengths), "bubbles": np.array(bubbles)}


def passages(t: np.ndarray, series: np.ndarray, threshold: float | None = None) -> np.ndarray:
    """Centre times of the plugs passing a station: runs of times above ``threshold`` (default: the series'
    (min + max)/2); a run cut by either end of the series is left out."""
    x = np.asarray(series, dtype=float)
    thr = 0.5 * (x.min() + x.max()) if threshold is None else threshold
    out = []
    for s, e in _runs_above(x > thr):
        if s == 0 or e == x.size:
            continue
        w = x[s:e] - thr
        out.append((t[s:e] * w).sum() / w.sum())
    return np.array(out)


def shift(a: np.ndarray, b: np.ndarray, max_shift: int) -> float:
    """Shift s (samples, sub-sample by a parabola) with b_j ~ a_(j - s), |s| <= max_shift: the maximum over s of the
    mean of a_j b_(j+s) over the overlap (not periodic)."""
    a = a - a.mean()
    b = b - b.mean()
    lags = np.arange(-max_shift, max_shift + 1)
    corr = np.array([np.dot(a[max(0, -k):a.size - max(0, k)], b[max(0, k):b.size - max(0, -k)]) / (a.size - abs(k))
                     for k in lags])
    j = int(np.argmax(corr))
    frac = 0.0
    if 0 < j < lags.size - 1:
        y0, y1, y2 = corr[j - 1], corr[j], corr[j + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den != 0 else 0.0
    return float(lags[j] + frac)


def window_celerity(t: np.ndarray, profiles: np.ndarray, dz: float, max_shift: int) -> float:
    """Pattern speed in a window (m/s, + down).  A first estimate from the shifts between consecutive window
    profiles (each within ``max_shift`` cells, about half a spacing); then the mean of the shifts between
    profiles K outputs apart, K chosen so that the pattern moves about 0.3 of a spacing (0.6 max_shift) in
    between (fewer sub-cell errors per distance)."""
    n = len(profiles)
    first = sum(shift(profiles[i], profiles[i + 1], max_shift) for i in range(n - 1)) / (n - 1)
    K = int(min(n - 1, max(1, 0.6 * max_shift / max(abs(first), 1e-12))))
    dt = t[1] - t[0]
    shifts = [shift(profiles[i], profiles[i + K], max_shift) for i in range(0, n - K, max(1, K // 4))]
    return float(np.mean(shifts) * dz / (K * dt))


def window_fronts(profiles: np.ndarray, dz: float) -> dict:
    """The fronts of the window's profiles (:func:`granpde.analysis.plugs.front_widths`, not periodic: only those
    whose plug and bubble lie wholly inside, with the threshold (min + max)/2 of each profile, as
    :func:`window_plugs`), pooled over the profiles: per kind (``rise``: c rising down the tube, a plug's upper
    face; ``fall``) the median 10-90 % width in cells and m and the count; ``front_width[_cells]``: the sharper
    kind's; ``bubble_min_c``, ``plug_max_c``: the medians over the fronts of their bubble's minimum and their
    plug's maximum c."""
    from granpde.analysis.plugs import pooled_fronts

    out = pooled_fronts(profiles, dz, periodic=False)
    out["bubble_min_c"] = out.pop("front_low")
    out["plug_max_c"] = out.pop("front_high")
    return out


def station(ds, case, z_s: float, t_from: float, window_D: float = 40.0, observe: float = 6.0) -> dict:
    """Every statistic of one station (module docstring), over the stored times from ``t_from`` on."""
    from granpde.analysis.plugs import weight_shares

    D = case.D
    z = np.asarray(ds["z"].values, dtype=float)
    dz = float(z[1] - z[0])
    t_all = np.asarray(ds["time"].values, dtype=float)
    it = np.nonzero(t_all >= t_from - 1e-9)[0]
    t = t_all[it]
    c = np.asarray(ds["c"].values, dtype=float)[it]
    # spatial, in the window
    jw = np.nonzero(np.abs(z - z_s) <= 0.5 * window_D * D)[0]
    spacing, plug_len, bubble_len = [], [], []
    for prof in c[:, jw]:
        wp = window_plugs(prof, dz)
        spacing.extend(np.diff(wp["centres"]))
        plug_len.extend(wp["lengths"])
        bubble_len.extend(wp["bubbles"])
    # temporal, at the station
    js = int(np.argmin(np.abs(z - z_s)))
    # the passages over the stored series from 1 s before t_from (a plug under way at t_from is counted), with
    # the threshold of the measuring times; kept from t_from on
    ie = np.nonzero(t_all >= t_from - 1.0 - 1e-9)[0]
    series = np.asarray(ds["c"].values[:, js], dtype=float)
    thr = 0.5 * (c[:, js].min() + c[:, js].max())
    times = passages(t_all[ie], series[ie], thr)
    times = times[times >= t[0]]
    periods = np.diff(times)
    T = float(np.mean(periods)) if periods.size else math.nan
    half = 0.5 * (float(np.mean(spacing)) if spacing else 5 * D)
    cel = window_celerity(t, c[:, jw], dz, max(1, int(half / dz)))
    # counts in observation windows
    counts = []
    t0 = t[0]
    while t0 + observe <= t[-1] + 1e-9:
        counts.append(int(((times >= t0) & (times < t0 + observe)).sum()))
        t0 += observe
    # weight shares over the window (the closure's own pressure-gradient and wall-stress terms)
    shares = {part: {"air": x["air"], "wall": x["wall"]} for part, x in weight_shares(ds, case, it, jw).items()}
    arr = lambda a: np.asarray(a, dtype=float) / D  # noqa: E731
    sp, pl, bl = arr(spacing), arr(plug_len), arr(bubble_len)
    nan = math.nan
    return {
        "z": float(z[js]),
        "t_from": float(t[0]),
        "t_to": float(t[-1]),
        "profiles": int(t.size),
        "spacing_over_D": float(sp.mean()) if sp.size else nan,
        "spacing_std_over_D": float(sp.std()) if sp.size else nan,
        "spacing_samples": int(sp.size),
        "plug_length_over_D": float(pl.mean()) if pl.size else nan,
        "plug_length_std_over_D": float(pl.std()) if pl.size else nan,
        "bubble_length_over_D": float(bl.mean()) if bl.size else nan,
        "bubble_length_std_over_D": float(bl.std()) if bl.size else nan,
        "passages": int(times.size),
        "period": T,
        "period_std": float(np.std(periods)) if periods.size else nan,
        "frequency_omega": 2 * math.pi / T if np.isfinite(T) else nan,
        "celerity_over_v0": cel / case.v0,
        "lambda_t_over_D": cel * T / D,
        "observe": observe,
        "counts": counts,
        "c_min": float(c[:, js].min()),
        "c_max": float(c[:, js].max()),
        "rms_c": float(c[:, js].std()),
        "shares": shares,
        **window_fronts(c[:, jw], dz),
    }


def case_of(ds):
    """The case a run file was made with (its ``case_json``)."""
    from granpde.case import Case

    return Case(json.loads(ds.attrs["case_json"]), text=ds.attrs.get("case_text", ""), name=ds.attrs.get("case_name", "case"))


def measure_file(path, stations, t_from, window_D, observe, t_to=None, at_saturation=False, plateau=None) -> dict:
    from granpde.io import open_run

    ds = open_run(path)
    if t_to is not None:
        ds = ds.sel(time=slice(None, t_to + 1e-9))
    out = measure(ds, stations, t_from, window_D, observe, at_saturation, plateau)
    out["file"] = str(path)
    return out


def measure(ds, stations, t_from, window_D=40.0, observe=6.0, at_saturation=False, plateau=None) -> dict:
    """The station statistics of one run Dataset (stations as fractions of the length; ``at_saturation``: one
    more, 20 D below the first z where the rms of c reaches 0.9 of its plateau; ``plateau``: the z range (m) whose
    median rms is the plateau, default the lower half of the tube)."""
    case = case_of(ds)
    L = case.length
    t_end = float(ds["time"].values[-1])
    # rms of c along the tube over the measuring times: where the train saturates
    c = np.asarray(ds["c"].values, dtype=float)
    t = np.asarray(ds["time"].values, dtype=float)
    sel = t >= t_from
    z = np.asarray(ds["z"].values, dtype=float)
    if not sel.any():  # the run stopped (c_max, a stall) before the window: nothing to measure, no station
        return {"condition": condition_of(case), "W": case.physics.mass_flow_rate, "points": int(case.domain.points),
                "length": float(L), "dz_over_D": float((z[1] - z[0]) / case.D), "t_end": t_end,
                "complete": bool(abs(t_end - case.output.t_end) < 1e-6), "v0": case.v0, "window_empty": True,
                "saturation_found": False, "stations": []}
    rms = c[sel].std(axis=0)
    prof = {f"{zz:.2f}": float(rms[int(np.argmin(np.abs(z - zz)))]) for zz in np.arange(0.05, L, 0.05)}
    # where the train saturates: the first z at which the rms of c reaches 0.9 of its plateau (the median over the
    # lower half of the tube); the "saturation" station is 20 D below it (its 40 D window starts there)
    zp = (0.5 * L, L) if plateau is None else (float(plateau[0]), float(plateau[1]))
    lower = (z >= zp[0]) & (z <= zp[1])
    plateau = float(np.median(rms[lower]))
    z_sat = float(z[int(np.argmax(rms >= 0.9 * plateau))])
    # a train that grows from the inlet to a saturated amplitude has a plateau: an rms over the lower half that is
    # nearly uniform and well above the inlet's.  A standing or unfilled pattern has none, and "saturation + 20 D"
    # is then not a station past a saturated train's growth.
    inlet = float(np.median(rms[z <= 0.1 * L]))
    lo, hi = np.percentile(rms[lower], [10, 90])
    spread = float((hi - lo) / plateau) if plateau > 0 else math.inf
    found = bool(plateau > 2.0 * inlet and spread < 0.5)
    labels = [f"z = {x:g} L" for x in stations] + (["saturation + 20 D"] if at_saturation else [])
    stations = [*stations, (z_sat + 20 * case.D) / L] if at_saturation else list(stations)
    feed = {}
    for key in ("grain_flux_in", "grain_flux_out"):
        if key in ds:  # kg/s
            feed[key] = float(np.asarray(ds[key].values, dtype=float)[sel].mean())
    if "P_outlet" in ds:  # the mean pressure gradient over the tube and the air's share of the weight
        grad = float((np.asarray(ds["P_outlet"].values, dtype=float)[sel] - case.physics.p_atm).mean() / L)
        feed["air_share_tube"] = grad / (case.physics.grain_density * case.physics.gravity * float(c[sel].mean()))
    feed["c_exit"] = float(c[sel][:, z >= L - 0.05].mean())
    return {
        "condition": condition_of(case),
        "W": case.physics.mass_flow_rate,
        **feed,
        "points": int(case.domain.points),
        "length": float(L),
        "dz_over_D": float((z[1] - z[0]) / case.D),
        "t_end": t_end,
        "complete": bool(abs(t_end - case.output.t_end) < 1e-6),
        "v0": case.v0,
        "rms_c_along_tube": prof,
        "rms_plateau": plateau,
        "plateau_z": list(zp),
        "rms_inlet": inlet,
        "rms_plateau_spread": spread,
        "saturation_found": found,
        "z_saturation": z_sat,
        "stations": [{"label": lab, **station(ds, case, x * L, t_from, window_D, observe)} for lab, x in zip(labels, stations)],
    }


def key_of(r: dict) -> str:
    """A results key: condition and points, and the length when it is not the 1 m tube."""
    return f"{r['condition']}_{r['points']}" + ("" if abs(r["length"] - 1.0) < 1e-12 else f"_L{r['length']:g}")


def cmd_measure(a) -> None:
    res = {}
    for path in a.runs:
        r = measure_file(path, a.stations, a.t_from, a.window, a.observe, a.t_to, a.at_saturation, a.plateau)
        res[key_of(r)] = r
        print(f"{path}: {r['condition']}, {r['length']:g} m, {r['points']} points (dz = D/{1 / r['dz_over_D']:.1f}), t_end {r['t_end']:g} s, "
              f"complete {r['complete']}")
        if r.get("window_empty"):
            print(f"  WARNING: the run stops at t = {r['t_end']:g} s, before t_from = {a.t_from:g} s: no station")
            continue
        print(f"  feed {r.get('grain_flux_in', math.nan) * 1e3:.4f} g/s in, {r.get('grain_flux_out', math.nan) * 1e3:.4f} out "
              f"(W = {r['W'] * 1e3:.2f}); mean c over the last 5 cm {r['c_exit']:.4f}; air share over the tube "
              f"{r.get('air_share_tube', math.nan):+.2e}")
        print(f"  the train saturates (rms of c at 0.9 of its plateau {r['rms_plateau']:.4f}) at z = {r['z_saturation']:.3f} m")
        if not r["saturation_found"]:
            print(f"  WARNING: no plateau of the rms (lower half {r['rms_plateau']:.4f}, its 10-90 % spread "
                  f"{r['rms_plateau_spread']:.2f} of it; inlet {r['rms_inlet']:.4f}): the 'saturation' station is not "
                  "past a saturated train's growth")
        print("  rms of c along the tube (t >= t_from): " + ", ".join(f"{k} m {v:.4f}" for k, v in r["rms_c_along_tube"].items()))
        for s in r["stations"]:
            sh = s["shares"]
            print(f"  z = {s['z']:.3f} m: spacing {s['spacing_over_D']:.2f} +- {s['spacing_std_over_D']:.2f} D "
                  f"({s['spacing_samples']} gaps); plugs {s['plug_length_over_D']:.2f} +- {s['plug_length_std_over_D']:.2f} D, "
                  f"bubbles {s['bubble_length_over_D']:.2f} +- {s['bubble_length_std_over_D']:.2f} D; "
                  f"{s['passages']} passages, T {s['period']:.3f} +- {s['period_std']:.3f} s (omega {s['frequency_omega']:.2f} rad/s), "
                  f"celerity {s['celerity_over_v0']:.3f} v0, lambda_t {s['lambda_t_over_D']:.2f} D; "
                  f"counts per {s['observe']:g} s {s['counts']}; c {s['c_min']:.3f}-{s['c_max']:.3f} (rms {s['rms_c']:.4f}); "
                  f"air/wall: all {sh['all']['air']:+.4f}/{sh['all']['wall']:.4f}, plugs {sh['plugs']['air']:+.4f}/"
                  f"{sh['plugs']['wall']:.4f}, bubbles {sh['bubbles']['air']:+.4f}/{sh['bubbles']['wall']:.4f}; "
                  f"fronts: rises {s['front_width_rise_cells']:.2f} cells = {s['front_width_rise'] * 1e6:.0f} um "
                  f"({s['n_fronts_rise']}), falls {s['front_width_fall_cells']:.1f} cells = {s['front_width_fall'] * 1e3:.2f} mm "
                  f"({s['n_fronts_fall']}); bubbles' min c {s['bubble_min_c']:.4f}, plugs' max c {s['plug_max_c']:.4f} (medians)")
    if a.output:
        old = read_json(a.output) if Path(a.output).exists() and a.append else {}
        old.update(res)
        write_json(a.output, old)


# --------------------------------------------------------------------------- table
def periodic_rows(directory=PERIODIC) -> dict:
    """Session 5's saturated periodic trains (beta = 2, 1024 points on 50 D, 30 s), by condition."""
    out = {}
    for name in CONDITIONS:
        f = Path(directory) / f"t1_{name}.json"
        if f.exists():
            out[name] = read_json(f)
    return out


def within(lam, lam_lin, length_D) -> bool:
    """|length/lam - length/lam_lin| <= 1: within one plug count over a length (in D)."""
    return bool(abs(length_D / lam - length_D / lam_lin) <= 1.0 + 1e-9)


def comparison(res: dict, lin: dict, periodic: dict, points: int | None = None) -> list[dict]:
    meas = table1()
    rows = []
    for key, r in res.items():
        name = r["condition"]
        if name not in CONDITIONS or (points is not None and r["points"] != points) or abs(r["length"] - 1.0) > 1e-12:
            continue
        li = lin[name]
        L_D = r["points"] * r["dz_over_D"]
        pr = periodic.get(name, {})
        for s in r["stations"]:
            lam = s["spacing_over_D"]
            row = {"key": key, "condition": name, "z": s["z"], "label": s.get("label", f"z = {s['z']:.3f} m"), "lambda": lam, "lambda_std": s["spacing_std_over_D"],
                   "lambda_t": s["lambda_t_over_D"], "celerity": s["celerity_over_v0"], "omega": s["frequency_omega"],
                   "plug": s["plug_length_over_D"], "bubble": s["bubble_length_over_D"], "counts": s["counts"],
                   "observe": s["observe"], "wall": s["shares"]["all"]["wall"], "air": s["shares"]["all"]["air"],
                   "open": li["open_lambda_over_D"], "open_omega": li["open_omega"], "temporal": li["temporal_lambda_over_D"],
                   "temporal_omega": li["temporal_omega"], "periodic": pr.get("wavelength_spacing_over_D"),
                   "periodic_spectrum": pr.get("wavelength_over_D"), "periodic_celerity": pr.get("celerity_over_v0"),
                   "measured": [meas[i] for i in CONDITIONS[name][2]], "tube_D": L_D}
            for pred in ("open", "temporal"):
                lp = row[pred]
                row[f"within_tube_{pred}"] = within(lam, lp, L_D)
                row[f"within_box_{pred}"] = within(lam, lp, BOX_D)
                n_lin = row[f"{pred}_omega"] * s["observe"] / (2 * math.pi)
                row[f"count_{pred}"] = n_lin
                row[f"within_count_{pred}"] = bool(s["counts"]) and all(abs(n - n_lin) <= 1.0 + 1e-9 for n in s["counts"])
                row[f"within_count_mean_{pred}"] = bool(s["counts"]) and abs(float(np.mean(s["counts"])) - n_lin) <= 1.0 + 1e-9
            row["within_sigma"] = [abs(lam - m) <= sg for m, sg in row["measured"]]
            rows.append(row)
    return rows


def _f(x, digits=2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def cmd_table(a) -> None:
    res = read_json(a.results)
    lin = read_json(a.linear) if a.linear else linear_rows()
    rows = comparison(res, lin, periodic_rows(a.periodic), a.points)
    print("condition | z (m) | lambda/D spacing (std) | lambda_t/D | celerity/v0 | omega (rad/s) | plug / bubble (D) | wall, air "
          "| open-tube lambda/D, omega | temporal lambda/D, omega | periodic (s5): spacing (spectrum), celerity/v0 | Table 1 lambda/D +- sigma (within) "
          "| within one: tube (open/temp), 50 D box (open/temp), count per observe (open/temp: every window; mean)")
    for r in rows:
        m = ", ".join(f"{x:.1f} +- {s:.1f} ({'yes' if w else 'no'})" for (x, s), w in zip(r["measured"], r["within_sigma"]))
        yn = lambda b: "yes" if b else "no"  # noqa: E731
        print(f"{r['condition']} | {r['z']:.3f} | {r['lambda']:.2f} ({r['lambda_std']:.2f}) | {r['lambda_t']:.2f} | "
              f"{r['celerity']:.3f} | {r['omega']:.2f} | {r['plug']:.2f} / {r['bubble']:.2f} | {r['wall']:.3f}, {r['air']:+.4f} | "
              f"{r['open']:.2f}, {r['open_omega']:.2f} | {r['temporal']:.2f}, {r['temporal_omega']:.2f} | "
              f"{_f(r['periodic'])} ({_f(r['periodic_spectrum'])}), {_f(r['periodic_celerity'], 3)} | {m} | "
              f"{yn(r['within_tube_open'])}/{yn(r['within_tube_temporal'])}, {yn(r['within_box_open'])}/{yn(r['within_box_temporal'])}, "
              f"counts {r['counts']} vs {r['count_open']:.1f}/{r['count_temporal']:.1f}: "
              f"{yn(r['within_count_open'])}/{yn(r['within_count_temporal'])}; mean {yn(r['within_count_mean_open'])}/"
              f"{yn(r['within_count_mean_temporal'])}")
    for lab in dict.fromkeys(r["label"] for r in rows):
        sel = [r for r in rows if r["label"] == lab]
        tot = len(sel)
        print(f"{lab}, {tot} conditions: within one over the tube open {sum(r['within_tube_open'] for r in sel)}, "
              f"temporal {sum(r['within_tube_temporal'] for r in sel)}; over 50 D open {sum(r['within_box_open'] for r in sel)}, "
              f"temporal {sum(r['within_box_temporal'] for r in sel)}; count in every window open "
              f"{sum(r['within_count_open'] for r in sel)}, temporal {sum(r['within_count_temporal'] for r in sel)}; "
              f"mean count open {sum(r['within_count_mean_open'] for r in sel)}, temporal "
              f"{sum(r['within_count_mean_temporal'] for r in sel)}; lambda/D {min(r['lambda'] for r in sel):.2f}-"
              f"{max(r['lambda'] for r in sel):.2f}, lambda/open {min(r['lambda'] / r['open'] for r in sel):.2f}-"
              f"{max(r['lambda'] / r['open'] for r in sel):.2f}; Table 1 within sigma "
              f"{sum(sum(r['within_sigma']) for r in sel)} of {sum(len(r['within_sigma']) for r in sel)} runs")


def cmd_resolution(a) -> None:
    res = {}
    for f in a.results:  # several files: the grids of one condition may be in different ones
        res.update({f"{f}:{k}": v for k, v in read_json(f).items()})
    by = {}
    for r in res.values():
        by.setdefault(f"{r['condition']}, {r['length']:g} m", []).append(r)
    for name, rs in by.items():
        if len(rs) < 2:
            continue
        rs.sort(key=lambda r: r["points"])
        for s in rs[0]["stations"]:
            # stations paired by their label (z = 0.25 m, sat + 20 D, ...), not by their place in the list
            key = lambda q: q.get("label") or f"z = {q['z']:.4f} m"  # noqa: E731
            qs = [next((q for q in r["stations"] if key(q) == key(s)), None) for r in rs]
            if any(q is None for q in qs):
                continue
            parts = []
            for r, q in zip(rs, qs):
                parts.append(f"{r['points']} points (z {q['z']:.3f} m, t {q['t_from']:.2f}-{q['t_to']:.2f} s): spacing {q['spacing_over_D']:.2f} +- {q['spacing_std_over_D']:.2f} D, "
                             f"plugs {q['plug_length_over_D']:.2f}, bubbles {q['bubble_length_over_D']:.2f} D, "
                             f"celerity {q['celerity_over_v0']:.3f} v0, omega {q['frequency_omega']:.2f}, c {q['c_min']:.3f}-{q['c_max']:.3f}")
            same = len({(round(q["t_from"], 6), round(q["t_to"], 6)) for q in qs}) == 1
            print(f"{name} z = {s['z']:.3f} m: " + " | ".join(parts)
                  + ("" if same else " [windows differ: not a grid comparison]"))

# --------------------------------------------------------------------------- heldout
TRAIN = (1, 3, 6, 8)  # the calibration's training runs (benchmarks/results/calibration_fit_1368.json)


def run_condition(run: int) -> str | None:
    """The condition (CONDITIONS key) a Table 1 run was made at."""
    return next((name for name, (_, _, runs) in CONDITIONS.items() if run in runs), None)


def pick_results(res: dict, points: int | None = None, length: float = 1.0) -> dict:
    """One result per condition in the tube of ``length`` (m): the one on ``points`` cells, else the finest grid."""
    out = {}
    for r in res.values():
        name = r["condition"]
        if name not in CONDITIONS or abs(r["length"] - length) > 1e-12 or (points is not None and r["points"] != points):
            continue
        if name not in out or r["points"] > out[name]["points"]:
            out[name] = r
    return out


def score(pred: dict, meas: dict, runs) -> dict:
    """Predictions (run -> lambda/D) against Table 1 (run -> (lambda/D, sigma)) over ``runs``: per run the error
    pred - measured (D) and whether |error| <= sigma (the measured standard deviation of that run); the count
    within and the mean |error|.  Runs without a prediction are listed as missing and left out of both."""
    rows, missing = [], []
    for run in runs:
        if pred.get(run) is None or not math.isfinite(pred[run]):
            missing.append(run)
            continue
        m, sg = meas[run]
        err = pred[run] - m
        rows.append({"run": run, "predicted": pred[run], "measured": m, "sigma": sg, "error": err,
                     "within_sigma": bool(abs(err) <= sg + 1e-9)})
    p, m = np.array([r["predicted"] for r in rows]), np.array([r["measured"] for r in rows])
    # the trend: Pearson r of predicted against measured (nan for fewer than 3 runs or a constant predictor)
    corr = float(np.corrcoef(p, m)[0, 1]) if len(rows) > 2 and np.ptp(p) > 0 and np.ptp(m) > 0 else math.nan
    return {"rows": rows, "missing": missing, "n": len(rows), "of": len(rows) + len(missing),
            "within_sigma": sum(r["within_sigma"] for r in rows),
            "mean_abs_error": float(np.mean([abs(r["error"]) for r in rows])) if rows else math.nan, "correlation": corr}


SAT = "saturation + 20 D"


def no_prediction(r: dict, label: str, t_to: float | None = None) -> str | None:
    """Why the result ``r`` gives no prediction at station ``label`` (None: it gives one): the run stops before
    ``t_to`` (c_max or a stall inside the declared window), or the station is "saturation + 20 D" and the rms of c
    has no plateau (``saturation_found`` false: the station is not past a saturated train's growth)."""
    if r.get("window_empty"):
        return f"stops at t = {r['t_end']:g} s, before the measuring window"
    if t_to is not None and r.get("t_end", math.inf) < t_to - 1e-6:
        return f"stops at t = {r['t_end']:g} s, before the window's end {t_to:g} s"
    if label == SAT and r.get("saturation_found") is False:
        return "no plateau of the rms of c (saturation_found false)"
    return None


def constant_bounds(measured, sigma) -> dict:
    """:func:`granpde.analysis.calibrate.constant_bounds` (imported late: the table commands need no numba)."""
    from granpde.analysis.calibrate import constant_bounds as bounds

    return bounds(measured, sigma)


def heldout(res: dict, meas: dict, train=TRAIN, points: int | None = None, length: float = 1.0,
            t_to: float | None = None) -> dict:
    """The held-out score of the nonlinear open-tube predictor at every station (label): the model's mean plug
    spacing at the station of the run's condition, over the Table 1 runs not in ``train``; against the constant
    predictor (the mean measured lambda/D of the training runs) and against two constants at the model's own level
    (the mean of its predictions over the held-out runs, and over the training runs): a model that beats the
    second but not the first has only its level right, not the trend across conditions.  ``length``: the tube's
    (m; session 8's D/40 runs are in a 0.6 m tube).  A condition whose run stops before ``t_to`` (s), or without a
    plateau at "saturation + 20 D", gives no prediction there (``no_prediction``; listed under ``excluded``): its
    runs are missing, and ``of`` counts them, so ``within_sigma`` of ``of`` reads them as misses."""
    chosen = pick_results(res, points, length)
    train = tuple(sorted(train))
    held = [run for run in sorted(meas) if run not in train]
    const = float(np.mean([meas[run][0] for run in train]))
    # the score's station is always scored when there are results (a split whose every run stops before the window
    # has no station anywhere: it scores 0 of its held-out runs, not nothing)
    labels = list(dict.fromkeys([*(s["label"] for r in chosen.values() for s in r["stations"]), *([SAT] if chosen else [])]))
    out = {"train": list(train), "heldout": held, "constant": const, "length": float(length), "t_to": t_to,
           "grids": {name: {"points": r["points"], "dz_over_D": r["dz_over_D"]} for name, r in sorted(chosen.items())},
           "constant_score": score(dict.fromkeys(held, const), meas, held), "stations": {}}
    for lab in labels:
        pred, where, excluded = {}, {}, {}
        for run in meas:
            r = chosen.get(run_condition(run))
            why = no_prediction(r, lab, t_to) if r else None
            if why:
                excluded[r["condition"]] = why
                continue
            s = next((s for s in r["stations"] if s["label"] == lab), None) if r else None
            if s is not None and not math.isfinite(s["spacing_over_D"]):
                excluded[r["condition"]] = ("no plug spacing at the station (no two plugs in any profile of its "
                                            f"{s.get('profiles', 0)} within its window)")
                continue
            if s is not None:
                pred[run] = s["spacing_over_D"]
                where[run] = {"z": s["z"], "t_from": s["t_from"], "t_to": s["t_to"], "points": r["points"]}
        model = score(pred, meas, held)
        have = [r["run"] for r in model["rows"]]  # the constants are scored on the same runs as the model
        level_held = float(np.mean([pred[run] for run in have])) if have else math.nan
        tr = [pred[run] for run in train if run in pred]
        level_train = float(np.mean(tr)) if tr else math.nan
        out["stations"][lab] = {
            "model": model, "where": where, "excluded": excluded, "constant_score": score(dict.fromkeys(have, const), meas, have),
            "level_heldout": level_held, "level_heldout_score": score(dict.fromkeys(have, level_held), meas, have),
            "level_train": level_train, "level_train_score": score(dict.fromkeys(have, level_train), meas, have),
            "train_score": score(pred, meas, train),
            # the best any constant does on the same runs: a model without the measured trend does no better
            "best_constant": constant_bounds([meas[run][0] for run in have], [meas[run][1] for run in have]) if have else None}
    return out


def _r(corr: float) -> str:
    """A correlation as printed: signed, or "n/a" (fewer than three runs, or a constant)."""
    return f"{corr:+.2f}" if math.isfinite(corr) else "n/a"


def cmd_heldout(a) -> None:
    res = read_json(a.results)
    train = tuple(int(x) for x in a.train.split(","))
    out = heldout(res, table1(), train, a.points, a.length, a.t_to)
    if a.json:
        print(dumps_json(out))
        return
    print(f"train {','.join(map(str, out['train']))}; held out {','.join(map(str, out['heldout']))}; "
          f"{out['length']:g} m tube; grids: "
          + ", ".join(f"{k} {g['points']} (D/{1 / g['dz_over_D']:.0f})" for k, g in out["grids"].items()))
    cs = out["constant_score"]
    print(f"constant predictor (the training mean, {out['constant']:.2f} D): {cs['within_sigma']} of {cs['n']} within "
          f"+-sigma, mean |error| {cs['mean_abs_error']:.2f} D")
    for lab, st in out["stations"].items():
        m = st["model"]
        if m["n"] == 0:
            print(f"{lab}: no prediction at any held-out run; 0 of {m['of']} within +-sigma")
            for name, why in st["excluded"].items():
                print(f"  no prediction from {name}: {why}")
            continue
        print(f"{lab}: " + "; ".join(f"run {r['run']} {r['predicted']:.2f} vs {r['measured']:.1f} +- {r['sigma']:.1f} "
                                     f"({r['error']:+.2f} D, {'yes' if r['within_sigma'] else 'no'})" for r in m["rows"])
              + (f"; missing {m['missing']}" if m["missing"] else ""))
        for name, why in st["excluded"].items():
            print(f"  no prediction from {name}: {why}")
        w = sorted({(v["t_from"], v["t_to"]) for v in st["where"].values()})
        c = st["constant_score"]
        if m["missing"]:
            print(f"  counting the {len(m['missing'])} missing runs as misses: {m['within_sigma']} of {m['of']} within +-sigma; "
                  f"mean |error| over the {m['n']} with a prediction")
        print(f"  model: {m['within_sigma']} of {m['n']} within +-sigma, mean |error| {m['mean_abs_error']:.2f} D, "
              f"correlation with the measured {_r(m['correlation'])}; "
              f"constant {out['constant']:.2f} D on the same runs: {c['within_sigma']} of {c['n']}, {c['mean_abs_error']:.2f} D; "
              f"at the model's level over the held-out runs ({st['level_heldout']:.2f} D): "
              f"{st['level_heldout_score']['within_sigma']} of {st['level_heldout_score']['n']}, "
              f"{st['level_heldout_score']['mean_abs_error']:.2f} D; "
              + (f"at its level over the training runs ({st['level_train']:.2f} D): "
                 f"{st['level_train_score']['within_sigma']} of {st['level_train_score']['n']}, "
                 f"{st['level_train_score']['mean_abs_error']:.2f} D; training runs {st['train_score']['within_sigma']} of "
                 f"{st['train_score']['n']}, {st['train_score']['mean_abs_error']:.2f} D; "
                 if st["train_score"]["n"] else "no training run measured; ")
              + "windows (s) "
              + ", ".join(f"{t0:.2f}-{t1:.2f}" for t0, t1 in w))
        bc = st["best_constant"]
        print(f"  the best any constant does on these {bc['n']} runs: {bc['within_sigma']} within +-sigma (c in "
              + ", ".join(f"{lo:.2f}-{hi:.2f}" for lo, hi in bc["within_sigma_at"])
              + f" D), mean |error| {bc['mean_abs_error_D']:.2f} D (c in {bc['mean_abs_error_at'][0]:.2f}-"
              f"{bc['mean_abs_error_at'][1]:.2f} D), {bc['mean_abs_error_at_max_within_D']:.2f} D with the most within")


# --------------------------------------------------------------------------- grids
def grids(res: dict, label: str = "saturation + 20 D") -> dict:
    """Per condition, one station (``label``) on every grid and tube of ``res``, coarsest first: the grid (cells
    per D), the tube's length, the station's z, the window and the spacing.  Unlike ``resolution`` it puts
    different tubes and windows side by side (each row says which), so what is comparable has to be read off."""
    out = {}
    for r in res.values():
        s = next((s for s in r["stations"] if s["label"] == label), None)
        if s is None or r["condition"] not in CONDITIONS:
            continue
        out.setdefault(r["condition"], []).append(
            {"per_D": round(1.0 / r["dz_over_D"]), "points": r["points"], "length": r["length"], "z": s["z"],
             "t_from": s["t_from"], "t_to": s["t_to"], "spacing_over_D": s["spacing_over_D"],
             "z_saturation": r.get("z_saturation"), "plateau_z": _plateau_if_not_default(r),
             # the resolution at the station (results measured before the fronts were: None)
             **{k: s.get(k) for k in ("front_width_cells", "front_width", "front_sharper", "bubble_min_c", "plug_max_c")}})
    for rows in out.values():
        rows.sort(key=lambda q: (q["per_D"], q["length"], q["t_from"]))
    return {name: out[name] for name in CONDITIONS if name in out}


def refinement(values, ratio: float = 2.0, min_order: float = 0.5) -> dict:
    """Observed order and Richardson estimate of a quantity on grids refined by ``ratio`` each (coarsest first).

    Parameters
    ----------
    values : sequence of float, length >= 2
        The quantity on successive grids, dz / ratio apart.

    Returns
    -------
    dict
        ``differences`` (len - 1: v_{i+1} - v_i); from the last three grids ``order`` p = ln(d_1/d_2)/ln ratio
        (nan with fewer than three grids or where the two differences change sign), ``converging`` (p >=
        ``min_order``: the differences shrink by ratio^min_order or more per refinement) and ``extrapolated``
        v_3 + d_2/(ratio^p - 1) (nan unless converging: at p near 0 the formula puts the limit arbitrarily
        far, beyond anything the grids show; run 4's +0.508, +0.502 D give p = 0.017 and would add 42 D).

    Notes
    -----
    v_h = v_0 + C h^p gives d_1/d_2 = ratio^p exactly; the estimate assumes the three grids are in that
    asymptotic range, which two differences cannot show (a fourth grid would test it).
    """
    v = np.asarray(values, dtype=float)
    d = np.diff(v)
    out = {"differences": [float(x) for x in d], "order": math.nan, "converging": False, "extrapolated": math.nan}
    if d.size >= 2 and d[-2] * d[-1] > 0:
        p = math.log(d[-2] / d[-1]) / math.log(ratio)
        out["order"] = p
        if p >= min_order:
            out["converging"] = True
            out["extrapolated"] = float(v[-1] + d[-1] / (ratio**p - 1.0))
    return out


def _plateau_if_not_default(r: dict) -> list[float] | None:
    """The z range (m) of the result's plateau when ``measure --plateau`` moved it from the lower half of the tube."""
    zp = r.get("plateau_z")
    if zp is None or (abs(zp[0] - 0.5 * r["length"]) < 1e-9 and abs(zp[1] - r["length"]) < 1e-9):
        return None
    return [float(zp[0]), float(zp[1])]


def cmd_grids(a) -> None:
    res = {}
    for f in a.results:
        res.update({f"{f}:{k}": v for k, v in read_json(f).items()})
    for name, rows in grids(res, a.label).items():
        print(f"{name} ({a.label}): " + " | ".join(
            f"D/{q['per_D']} {q['length']:g} m, t {q['t_from']:g}-{q['t_to']:g} s"
            + (f", plateau {q['plateau_z'][0]:g}-{q['plateau_z'][1]:g} m" if q["plateau_z"] else "")
            + f": z {q['z']:.3f} m, {q['spacing_over_D']:.2f} D"
            + (f", {q['front_sharper']}s {q['front_width_cells']:.2f} cells = {q['front_width'] * 1e6:.0f} um, "
               f"c {q['bubble_min_c']:.3f}-{q['plug_max_c']:.3f}" if q["front_width_cells"] is not None else "")
            for q in rows))
        # the refinement of one tube and window over grids twice as fine each (the rows comparable as they stand)
        same: dict = {}
        for q in rows:
            same.setdefault((q["length"], q["t_from"], q["t_to"], q["plateau_z"] and tuple(q["plateau_z"])), []).append(q)
        for (length, t0, t1, _), qs in same.items():
            if len(qs) < 2 or any(b["per_D"] != 2 * a["per_D"] for a, b in zip(qs, qs[1:])):
                continue
            for key, unit in (("spacing_over_D", "D"), ("z", "m")):
                if key == "z" and np.ptp([q["z"] for q in qs]) < qs[0]["length"] / qs[0]["points"]:
                    continue  # a fixed station (its z the nearest cell centre of each grid)
                ref = refinement([q[key] for q in qs])
                print(f"  {length:g} m, t {t0:g}-{t1:g} s, {key} D/{qs[0]['per_D']}..D/{qs[-1]['per_D']}: per halving of dz "
                      + ", ".join(f"{x:+.3f}" for x in ref["differences"]) + f" {unit}"
                      + (f"; observed order {ref['order']:.2f}" if math.isfinite(ref["order"]) else "")
                      + (f", extrapolated {ref['extrapolated']:.3f} {unit}" if ref["converging"] else
                         ("; not converging" if math.isfinite(ref["order"]) else "")))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    li = sub.add_parser("linear")
    li.add_argument("--conditions", nargs="+", choices=list(CONDITIONS))
    li.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key of the case (repeatable)")
    li.add_argument("-o", "--output")
    me = sub.add_parser("measure")
    me.add_argument("runs", nargs="+")
    me.add_argument("--stations", type=float, nargs="+", default=[0.25, 0.5, 0.75],
                    help="stations as fractions of the tube's length")
    me.add_argument("--t-from", type=float, default=30.0, help="start of the measuring times, s")
    me.add_argument("--t-to", type=float, help="end of the measuring times, s (default: the run's end)")
    me.add_argument("--window", type=float, default=40.0, help="spatial window around each station, in D")
    me.add_argument("--observe", type=float, default=6.0, help="observation window for plug counts, s")
    me.add_argument("-o", "--output")
    me.add_argument("--append", action="store_true", help="add to an existing JSON")
    me.add_argument("--at-saturation", action="store_true",
                    help="one more station, 20 D below where the rms of c reaches 0.9 of its plateau")
    me.add_argument("--plateau", type=float, nargs=2, metavar=("Z0", "Z1"),
                    help="the z range (m) whose median rms is the plateau (default: the lower half of the tube)")
    ta = sub.add_parser("table")
    ta.add_argument("results")
    ta.add_argument("--linear")
    ta.add_argument("--periodic", default=str(PERIODIC))
    ta.add_argument("--points", type=int)
    re_ = sub.add_parser("resolution")
    re_.add_argument("results", nargs="+")
    ho = sub.add_parser("heldout")
    ho.add_argument("results")
    ho.add_argument("--train", default=",".join(map(str, TRAIN)), help="training runs (the fit's), comma-separated")
    ho.add_argument("--points", type=int, help="use the results on this grid (default: the finest per condition)")
    ho.add_argument("--length", type=float, default=1.0, help="the tube's length, m (default 1: the experiments')")
    ho.add_argument("--t-to", type=float, help="the declared window's end, s: a run that stops before it gives no "
                    "prediction (c_max or a stall inside the window); missing runs are also counted as misses")
    ho.add_argument("--json", action="store_true")
    gr = sub.add_parser("grids")
    gr.add_argument("results", nargs="+")
    gr.add_argument("--label", default="saturation + 20 D", help="the station (its label in the results)")
    a = ap.parse_args(argv)
    {"linear": cmd_linear, "measure": cmd_measure, "table": cmd_table, "resolution": cmd_resolution,
     "heldout": cmd_heldout, "grids": cmd_grids}[a.cmd](a)


if __name__ == "__main__":
    main()
