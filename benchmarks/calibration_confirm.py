"""Nonlinear confirmation of a calibration: saturated runs with the fitted constants.

Jobs: the seven distinct conditions of Table 1 (runs 2, 7, 9 repeat 1, 6, 8) and
six flow rates at d = 125 um, D = 3 mm, each the base case of the calibration
file at those conditions with the fitted constants (``granpde calibrate
--json`` output, key ``params``).  Each run starts from 0.1 % noise on
``--length`` D with ``--points`` cells (rodas4) and is summarised with
``granpde.analysis.plugs.summary``; next to it: the fastest linear mode, the
plug count it implies on that domain (L/lambda), and the share of the grains'
weight carried by the wall stress in the last third of the run,
<tau_w>/(rho_s <c> g) (on the periodic domain the air's mean pressure gradient
carries exactly the case's ``air_weight_share`` of it, given or from ``physics.air_lag``: <p_z> = 0).
A job whose conditions have no basic state with the fitted constants (``physics.air_lag``: the air
would lift the grains) is recorded as refused, with the reason.

Usage::

    granpde calibrate cases/calibration/table1.toml --train 1,3,6,8 --json > fit.json
    python benchmarks/calibration_confirm.py fit.json --dir DIR [--jobs t1_run01 ...]
    python benchmarks/calibration_confirm.py --table DIR
    granpde sweep cases/sweeps/confirm_1368.toml -o SWEEP --workers 2     # the same 13 jobs on dask, 2048 points
    python benchmarks/calibration_confirm.py fit.json --from-sweep SWEEP --dir DIR
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from granpde.jsonio import read_json, write_json

ROOT = Path(__file__).resolve().parents[1]
W_125 = (0.5e-3, 1.0e-3, 1.5e-3, 2.5e-3, 3.5e-3, 5.0e-3)


def jobs(calib) -> dict:
    """name -> (grain diameter m, mass flow rate kg/s, runs of Table 1 at these conditions)."""
    out = {}
    for r in calib.runs:
        same = [s.run for s in calib.runs if (s.grain_diameter, s.mass_flow_rate) == (r.grain_diameter, r.mass_flow_rate)]
        if r.run == same[0]:
            out[f"t1_run{r.run:02d}"] = (r.grain_diameter, r.mass_flow_rate, same)
    for W in W_125:
        out[f"d125_W{W * 1e3:g}"] = (125e-6, W, [])
    return out


def wall_share(ds, case, last: float = 1 / 3) -> float:
    """<tau_w>/(rho_s <c> g) over the last part of the run (the closure's own wall stress:
    :func:`granpde.analysis.plugs.weight_shares`)."""
    from granpde.analysis.plugs import weight_shares

    n = ds.sizes["time"]
    return weight_shares(ds, case, slice(n - max(2, int(round(last * n))), n))["all"]["wall"]


def mode_history(ds, fraction: float = 0.5) -> dict:
    """The dominant Fourier mode m(t) of c - <c> (plugs on the domain) and its rms amplitude A(t).

    ``onset``: the first stored time at which A reaches ``fraction`` of its largest value, i.e. where
    the linear growth gives way to saturation, and the plug count m there: the count the linear
    selection predicts, before the train coarsens (the saturated count is the spectrum's over the last
    third, ``plugs.summary``).
    """
    c = ds["c"].values
    t = ds["time"].values
    dc = c - c.mean(axis=1, keepdims=True)
    amp = np.sqrt((dc**2).mean(axis=1))
    spec = np.abs(np.fft.rfft(dc, axis=1))
    m = spec[:, 1:].argmax(axis=1) + 1
    i = int(np.argmax(amp >= fraction * amp.max()))
    every = max(1, len(t) // 12)
    return {"onset_time": float(t[i]), "onset_plug_count": int(m[i]), "final_mode": int(m[-1]),
            "mode_history": [[float(t[j]), int(m[j]), float(amp[j])] for j in range(0, len(t), every)]}


def run_job(calib, params: dict, name: str, spec, out: Path, length: float, points: int, t_end: float) -> dict:
    from granpde.run import RunStopped, simulate

    d, W, runs = spec
    over = {
        "physics.grain_diameter": d, "physics.mass_flow_rate": W, **params,
        "domain.length_over_D": length, "domain.points": points,
        "solver.name": "rodas4", "solver.rtol": 1e-5, "solver.atol": 1e-8,
        "output.t_end": t_end, "output.interval": t_end / 200, "initial.noise_amplitude": 1e-3,
    }
    from granpde.case import NoBasicState

    try:
        case = calib.base.with_overrides(over)
    except NoBasicState as err:
        res = {"job": name, "grain_diameter": d, "mass_flow_rate": W, "table1_runs": runs, "status": f"refused: {err}"}
        write_json(out / f"{name}.json", res)
        print(json.dumps(res), flush=True)
        return res
    nc = out / f"{name}.nc"
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        ds = simulate(case, output=nc, overwrite=True)
        status = "complete"
    except RunStopped as err:
        ds, status = err.dataset, str(err)
    return record(case, ds, status, name, spec, out, time.perf_counter() - t0, time.process_time() - c0)


def record(case, ds, status: str, name: str, spec, out: Path, wall_s: float, cpu_s: float) -> dict:
    """The job's result (linear mode, plug summary, wall share) written to ``out/name.json`` and printed."""
    from granpde.analysis import plugs, regime

    d, W, runs = spec
    lin = regime.fastest(case)
    length, points = case.domain.length_over_D, case.domain.points
    res = {
        "job": name, "grain_diameter": d, "mass_flow_rate": W, "table1_runs": runs, "status": status,
        "wall_s": wall_s, "cpu_s": cpu_s,
        "linear_lambda_over_D": lin["lambda_over_D"], "linear_celerity_over_v0": lin["celerity_over_v0"],
        "linear_growth": lin["growth"], "linear_plug_count": length / lin["lambda_over_D"],
        "length_over_D": length, "points": points, "dense_viscosity_exponent": case.physics.dense_viscosity_exponent,
    }
    if ds is not None and ds.sizes["time"] >= 6:
        s = plugs.summary(ds)
        res.update({k: s[k] for k in ("wavelength_over_D", "wavelength_spacing_over_D", "celerity_over_v0", "saturated",
                                       "n_plugs", "plug_length_over_D", "bubble_length_over_D", "indicator_min",
                                       "indicator_max", "t_final")})
        count = length / s["wavelength_over_D"] if s["wavelength_over_D"] else math.nan
        res["plug_count"] = count
        res["within_one_plug"] = bool(abs(count - res["linear_plug_count"]) <= 1.0)
        hist = mode_history(ds)
        res.update(hist)
        res["onset_within_one_plug"] = bool(abs(hist["onset_plug_count"] - res["linear_plug_count"]) <= 1.0)
        res["same_celerity_sign"] = bool(np.sign(s["celerity_over_v0"]) == np.sign(lin["celerity_over_v0"]))
        res["wall_share"] = wall_share(ds, case) if status == "complete" else None
        res["air_share"] = case.air_weight_share
    write_json(out / f"{name}.json", res, default=float)
    print(json.dumps({k: res.get(k) for k in ("job", "status", "linear_lambda_over_D", "wavelength_over_D",
                                              "linear_celerity_over_v0", "celerity_over_v0", "saturated", "cpu_s")}), flush=True)
    return res


def from_sweep(all_jobs: dict, sweep_dir: Path, out: Path) -> None:
    """Summarise the kept runs of a ``granpde sweep`` (``keep.runs = true``) of these jobs' conditions.

    Each ``DIR/runs/ID.nc`` is matched to its job by (d, W); the status and message are the sweep
    record's (``DIR/runs/ID.json``), the times its ``timing`` (wall seconds of the run in its worker:
    ``cpu_s`` is left NaN, the workers' CPU is the sweep process tree's).
    """
    from granpde.case import Case
    from granpde.io import open_run

    by_cond = {(round(d * 1e9), round(W * 1e9)): (name, spec) for name, spec in all_jobs.items() for d, W in [spec[:2]]}
    for rec_path in sorted((sweep_dir / "runs").glob("*.json")):
        rec = read_json(rec_path)
        nc = rec_path.with_suffix(".nc")
        if not nc.exists():
            print(f"{rec_path.name}: no run file ({rec.get('status')})")
            continue
        ds = open_run(nc)
        case = Case(json.loads(ds.attrs["case_json"]), text=ds.attrs.get("case_text", ""), name=ds.attrs.get("case_name", "case"))
        key = (round(case.physics.grain_diameter * 1e9), round(case.physics.mass_flow_rate * 1e9))
        if key not in by_cond:
            print(f"{nc.name}: d = {case.physics.grain_diameter:g} m, W = {case.physics.mass_flow_rate:g} kg/s is not a job")
            continue
        name, spec = by_cond[key]
        status = "complete" if rec.get("status") == "complete" else f"{rec.get('status')}: {rec.get('message', '')}"
        timing = rec.get("timing", {})
        record(case, ds, status, name, spec, out, float(timing.get("run_s", math.nan)), math.nan)


def table(out: Path) -> str:
    cols = ("job", "status", "table1_runs", "linear_lambda_over_D", "wavelength_over_D", "linear_plug_count", "plug_count",
            "within_one_plug", "onset_time", "onset_plug_count", "onset_within_one_plug", "linear_celerity_over_v0", "celerity_over_v0", "same_celerity_sign", "saturated",
            "plug_length_over_D", "bubble_length_over_D", "indicator_min", "indicator_max", "wall_share", "cpu_s", "wall_s")
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for f in sorted(out.glob("*.json")):
        r = read_json(f)
        cells = []
        for c in cols:
            v = r.get(c, "")
            if c == "wall_share" and r.get("status") != "complete":
                v = "(stopped)"  # the last third holds the blow-up of the stopped run
            if c == "status" and not v.startswith("refused"):
                v = "complete" if v == "complete" else "stopped at t = " + f"{r.get('t_final', float('nan')):.2f} s"
            cells.append(f"{v:.3g}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fit", nargs="?", help="JSON of granpde calibrate --json")
    ap.add_argument("--dir", default="calibration_confirm")
    ap.add_argument("--jobs", nargs="*", help="job names (default: all; --list to see them)")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--length", type=float, default=50.0, help="domain length / D")
    ap.add_argument("--points", type=int, default=256)
    ap.add_argument("--t-end", type=float, default=4.0, help="s")
    ap.add_argument("--table", metavar="DIR")
    ap.add_argument("--from-sweep", metavar="SWEEP_DIR", help="summarise a granpde sweep's kept runs (cases/sweeps/confirm_1368.toml) into --dir")
    args = ap.parse_args()
    if args.table:
        print(table(Path(args.table)))
        return
    from granpde.analysis import calibrate as cal

    fit = json.loads(Path(args.fit).read_text())
    calib = cal.load_calibration(ROOT / fit["calibration"] if not Path(fit["calibration"]).is_absolute() else fit["calibration"])
    all_jobs = jobs(calib)
    if args.list:
        print("\n".join(all_jobs))
        return
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    if args.from_sweep:
        from_sweep(all_jobs, Path(args.from_sweep), out)
        return
    for name in args.jobs or list(all_jobs):
        run_job(calib, fit["params"], name, all_jobs[name], out, args.length, args.points, args.t_end)


if __name__ == "__main__":
    main()
