"""Dedalus peer on the saturated plug-train scene (granpde side).

``dedalus_plug_runs(case, u_init, python, quick)`` runs
``benchmarks/dedalus_plug_train.py`` (Dedalus 3, in its own virtualenv, one
subprocess per solve) from the saturated state ``u_init`` of
``work_precision.saturated_plug_state()`` for ``case.output.t_end``, with
RK443 and SBDF2 at fixed steps, and returns::

    {"reference": {...}, "runs": [...], "time_at_target": {...}, ...}

Timing follows ``work_precision.dedalus_solve``: ``wall`` is Dedalus's
problem set-up (matrices, first step) plus the stepping, without importing
dedalus; ``solver_s`` the stepping alone; ``process_s`` the whole
subprocess.  Errors are granpde's measure (relative L2 norm of the
perturbation (p, v/v_0 - 1, c/c_0 - 1)) against **Dedalus's own reference**
(RK443 at a much smaller step, its self-convergence measured by halving),
since Dedalus discretises space spectrally and granpde by finite volumes.
The reference's difference to granpde's converged solution (rodas4,
rtol 1e-10) says how close "the same equations" are.

Modes: quick (~1.5 min): reference RK443 2000/4000 steps, RK443 at 100,
250, 500 steps (no run reaches 1e-6).  Full (~23 min on this machine, most
of it the reference): reference RK443 32000/64000 steps checked against
SBDF2 at 64000, RK443 and SBDF2 at 20/50 ... 16000 steps, the largest
stable step (``stability``) and a spatial check at N = 512 (``spatial``).

Measured (``python benchmarks/dedalus_plug.py --out /tmp/dplug_full.json``,
N = 256, 1 s window, 2-core machine shared with other jobs):

- N = 256 works: no N = 512 fallback is needed.  RK443 runs the window
  at dt <= 1/16 s; at 1/14, 1/12 and 1/10 s it fails: c leaves (0, c_max)
  in a dense plug (z = 0.44 - 0.49 m) after 0.93, 0.58 and 0.3 s.  SBDF2
  stays in (0, c_max) even at dt = 0.5 s (it is inaccurate there).
- RK443 converges at only ~1.7-2nd order (order reduction on the stiff p and
  v equations; the same without an initial layer and with a linear
  constraint).  SBDF2 is second order with a ~4x smaller error constant
  and ~4x cheaper steps.  At the 1e-6 target: SBDF2 ~16 s, RK443 ~117 s
  (8000 / 16000 steps: 3.97e-6 / 9.50e-7).
- Reference RK443 at 64000 steps: self-convergence (32000) 1.7e-7, SBDF2 at
  64000 steps 3.3e-8 from it.  Its difference to granpde's rodas4
  (rtol 1e-10) at t_end is 1.5e-2 (mostly v), while the window moves the
  state by 0.36; at N = 512 (both from the resampled state) it is 3.7e-3
  (second order), and Dedalus N = 256 vs 512 differ by 2.9e-5: the
  difference is granpde's finite-volume discretisation error.

Stand-alone::

    python benchmarks/dedalus_plug.py [--quick] [--out FILE.json]
    python benchmarks/dedalus_plug.py --probe RK443:10,16,20 [--t-end T] [--points 512]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from granpde import closures as C
from granpde.jsonio import dumps_json
from granpde.model import GranularFlowPDE

SCRIPT = HERE / "dedalus_plug_train.py"
NAMES = ("P0", "rho_s", "c0", "gamma", "kappa", "b", "g", "v0", "E_gs", "E_ws", "n_wall", "Pi0", "c_max", "eta", "K0")


def log(*args):
    print(*args, file=sys.stderr, flush=True)


# ------------------------------------------------------------------ errors
def basic(case):
    """(uniform state (3, 1), scales (3, 1)): (0, v_0, c_0) and (1, v_0, c_0), as
    ``GranularFlowPDE(case).uniform_state()`` / ``basic_state_scale()`` (without compiling a model)."""
    v0, c0 = case.v0, case.physics.compactness
    return np.array([[0.0], [v0], [c0]]), np.array([[1.0], [v0], [c0]])


def perturbation(case, u):
    """(p, v/v_0 - 1, c/c_0 - 1) of a state array (3, N), flattened (work_precision.perturbation on arrays)."""
    u0, scale = basic(case)
    return ((np.asarray(u) - u0) / scale).ravel()


def rel_error(case, u, ref):
    """Relative L2 norm of the perturbation difference (work_precision.rel_error on arrays)."""
    w, wr = perturbation(case, u), perturbation(case, ref)
    return float(np.linalg.norm(w - wr) / np.linalg.norm(wr))


def field_errors(case, u, ref):
    """The same, per field (norm of that field's difference over the whole reference perturbation)."""
    w, wr = perturbation(case, u).reshape(3, -1), perturbation(case, ref).reshape(3, -1)
    total = np.linalg.norm(wr)
    return {name: float(np.linalg.norm(w[i] - wr[i]) / total) for i, name in enumerate(("p", "v", "c"))}


# --------------------------------------------------------------- one solve
def spec_for(case, u_init, timestepper, n_steps, t_end=None, points=None, **extra):
    """The JSON spec of one solve.  ``points`` > N resamples u_init spectrally (a documented variant)."""
    prm = C.constants(case)  # the model's prm (only "force" differs, and it is not used here)
    t_end = case.output.t_end if t_end is None else t_end
    u = np.asarray(u_init, dtype=float)
    N = u.shape[1]
    if points and points != N:
        u = resample(u, points)
        N = points
    v0, c0 = case.v0, case.physics.compactness
    spec = {"constants": {k: float(prm[C.CONSTANTS.index(k)]) for k in NAMES}, "N": N, "L": case.length,
            "p0": u[0].tolist(), "w0": (u[1] - v0).tolist(), "s0": (u[2] - c0).tolist(),
            "timestepper": timestepper, "dt": t_end / n_steps, "steps": int(n_steps)}
    spec.update(extra)
    return spec


def resample(u, points):
    """Fourier interpolation of cell-centre data (z_j = (j+1/2) dz) onto ``points`` cell centres."""
    N = u.shape[1]
    uh = np.fft.rfft(u, axis=1)
    k = np.arange(uh.shape[1])
    # shift the phase reference from the first cell centre of N to that of M
    L = 1.0
    shift = 0.5 * L / N - 0.5 * L / points
    uh = uh * np.exp(-2j * np.pi * k * shift / L)
    uh[:, -1] = 0.0  # Nyquist
    out = np.fft.irfft(uh, n=points, axis=1) * (points / N)
    return out


def dedalus_plug_solve(case, u_init, timestepper, n_steps, python, t_end=None, points=None, **extra):
    """One Dedalus solve (benchmarks/dedalus_plug_train.py in a subprocess); a record like dedalus_solve's."""
    spec = spec_for(case, u_init, timestepper, n_steps, t_end=t_end, points=points, **extra)
    with tempfile.TemporaryDirectory() as tmp:
        sp, op = os.path.join(tmp, "spec.json"), os.path.join(tmp, "out.npz")
        Path(sp).write_text(json.dumps(spec))
        t = time.perf_counter()
        proc = subprocess.run([python, str(SCRIPT), sp, op], capture_output=True, text=True,
                              env={**os.environ, "OMP_NUM_THREADS": "1"})
        process_s = time.perf_counter() - t
        rec = {"solver": f"dedalus-{timestepper.lower()}", "dt": spec["dt"], "steps": int(n_steps),
               "N": spec["N"], "process_s": process_s}
        for key in ("lhs", "B_lhs", "nu_lhs", "dealias"):
            if key in extra:
                rec[key] = extra[key]
        if proc.returncode or not os.path.exists(op):
            rec.update(ok=False, wall=process_s, failure=proc.stderr[-600:])
            return rec
        d = np.load(op)
        v0, c0 = case.v0, case.physics.compactness
        rec.update(ok=bool(d["ok"]), wall=float(d["setup_s"] - d["import_s"] + d["run_s"]),
                   solver_s=float(d["run_s"]), import_s=float(d["import_s"]), t=float(d["t"]),
                   steps_done=int(d["steps_done"]), force_perturbation=float(d["F"]),
                   u=np.vstack([d["p"], d["w"] + v0, d["s"] + c0]))
        hist = np.asarray(d["history"])
        if hist.size:
            rec["history_last"] = dict(zip(("step", "t", "c_min", "c_max", "p_absmax", "v_min", "v_max",
                                            "c_top_third_energy"), [float(x) for x in hist[-1]]))
        if not rec["ok"]:
            rec["failure"] = str(d["failure"])
            rec["good_t"] = float(d["good_t"])
            if hist.size:
                rec["history"] = hist[-8:].tolist()
            rec.pop("u")
    return rec


# ------------------------------------------------------------------ scene
def _wp():
    """benchmarks/work_precision.py (the running ``__main__`` when it is the benchmark, else imported)."""
    main = sys.modules.get("__main__")
    if main is not None and str(getattr(main, "__file__", "")).endswith("work_precision.py"):
        return main
    import work_precision

    return work_precision


def granpde_converged(case, u_init):
    """granpde's own converged solution at t_end: rodas4 at rtol 1e-10, atol 1e-13 from u_init."""
    return _solve_from(case, u_init, "rodas4", rtol=1e-10, atol=1e-13)


def _solve_from(case, u_init, name, **solver):
    """``work_precision.solve`` from the state ``u_init`` (its ``initial`` argument; for an older
    ``solve`` without it, ``model.initial_state`` is patched for the one call)."""
    import inspect

    wp = _wp()
    data = np.array(u_init, dtype=float)
    if "initial" in inspect.signature(wp.solve).parameters:
        return wp.solve(case, name, initial=data, **solver)
    orig = GranularFlowPDE.initial_state

    def initial_state(self):
        return self.state_from_data(data.copy())

    GranularFlowPDE.initial_state = initial_state
    try:
        return wp.solve(case, name, **solver)
    finally:
        GranularFlowPDE.initial_state = orig


def time_at_target(runs, target=None, key="wall"):
    """``work_precision.time_at_target`` (its TARGET, 1e-6, unless given)."""
    wp = _wp()
    return wp.time_at_target(runs, target=wp.TARGET if target is None else target, key=key)


# --------------------------------------------------------------- the runs
#: RK443 steps of the reference and of its halving check.  RK443 converges at
#: only ~2nd order on this scene (stiff p and v: order reduction, measured with
#: and without an initial layer and with a linear constraint: the same), so the
#: full reference needs dt = 1/64000 s for an error well below the 1e-6 target.
REF_STEPS = {"quick": (2000, 4000), "full": (32000, 64000)}
COUNTS = {"quick": {"RK443": (100, 250, 500)},
          "full": {"RK443": (20, 100, 250, 500, 1000, 2000, 4000, 8000, 16000),
                   "SBDF2": (50, 100, 250, 500, 1000, 2000, 4000, 8000, 16000)}}
#: largest stable step: RK443 / SBDF2 at these step counts over the window (full mode)
STABILITY = {"RK443": (10, 12, 14, 16, 18, 20), "SBDF2": (2, 4, 5, 8, 10)}


def _record(case, rec, ref):
    if rec["ok"]:
        u = rec.pop("u")
        rec["error"] = rel_error(case, u, ref)
        rec["error_fields"] = field_errors(case, u, ref)
    rec.pop("u", None)
    log(f"  {rec['solver']:14s} {rec['steps']:6d} steps dt {rec['dt']:.3g}: wall {rec['wall']:.3g} s "
        f"(stepping {rec.get('solver_s', math.nan):.3g}, process {rec['process_s']:.3g} s), "
        f"error {rec.get('error', float('nan')):.2e}" + ("" if rec["ok"] else f" FAILED {rec.get('failure')}"))
    return rec


def dedalus_plug_runs(case, u_init, python, quick: bool, ref_steps=None, counts=None, granpde_ref=True,
                      extras=None):
    """Dedalus RK443 (and SBDF2 when not quick) on the saturated plug-train window.

    Returns ``{"reference": {...}, "runs": [...], "time_at_target": {...},
    "stepping_time_at_target": {...}}`` (full mode adds ``"stability"`` and
    ``"spatial"``).  ``reference`` holds the reference's step, its
    self-convergence (halving), in full mode its difference to SBDF2 at the
    same step, and its difference to granpde's converged solution (rodas4,
    rtol 1e-10, from the same state).
    """
    mode = "quick" if quick else "full"
    ref_steps = ref_steps or REF_STEPS[mode]
    counts = COUNTS[mode] if counts is None else counts
    extras = (not quick) if extras is None else extras
    t_end = case.output.t_end
    t0 = time.perf_counter()
    a = dedalus_plug_solve(case, u_init, "RK443", ref_steps[0], python)
    b = dedalus_plug_solve(case, u_init, "RK443", ref_steps[1], python)
    ref_info = {"method": "dedalus-rk443", "N": b.get("N"), "dt": t_end / ref_steps[1], "steps": ref_steps[1],
                "halved_from_steps": ref_steps[0], "ok": bool(a["ok"] and b["ok"]),
                "wall": b.get("wall"), "process_s": b.get("process_s")}
    if not ref_info["ok"]:
        ref_info["failure"] = (a if not a["ok"] else b).get("failure")
        log(f"dedalus reference FAILED: {ref_info['failure']}")
        return {"reference": ref_info, "runs": [], "time_at_target": {}, "stepping_time_at_target": {}}
    ref = b["u"]
    ref_info["self_convergence"] = rel_error(case, a["u"], ref)
    ref_info["self_convergence_fields"] = field_errors(case, a["u"], ref)
    log(f"dedalus reference RK443 {ref_steps[1]} steps: self-convergence {ref_info['self_convergence']:.2e}")
    if extras:
        x = dedalus_plug_solve(case, u_init, "SBDF2", ref_steps[1], python)
        if x["ok"]:
            ref_info["sbdf2_same_step_difference"] = rel_error(case, x["u"], ref)
            log(f"  SBDF2 at the reference step differs by {ref_info['sbdf2_same_step_difference']:.2e}")
    if granpde_ref:
        g = granpde_converged(case, u_init)
        if g.get("ok"):
            ref_info["granpde"] = {"solver": "rodas4", "rtol": 1e-10, "atol": 1e-13, "wall": g["wall"],
                                   "steps": g.get("steps")}
            ref_info["difference_to_granpde"] = rel_error(case, g["u"], ref)
            ref_info["difference_to_granpde_fields"] = field_errors(case, g["u"], ref)
            ref_info["window_change"] = rel_error(case, u_init, g["u"])
            log(f"  difference to granpde rodas4: {ref_info['difference_to_granpde']:.2e} "
                f"(the window itself changes the state by {ref_info['window_change']:.2e})")
        else:
            ref_info["granpde"] = {"failure": g.get("failure")}
    runs = []
    for ts, ns in counts.items():
        for n in ns:
            runs.append(_record(case, dedalus_plug_solve(case, u_init, ts, n, python), ref))
    by = {}
    for r in runs:
        by.setdefault(r["solver"], []).append(r)
    out = {"reference": ref_info, "runs": runs,
           "time_at_target": {k: time_at_target(v) for k, v in by.items()},
           "stepping_time_at_target": {k: time_at_target(v, key="solver_s") for k, v in by.items()}}
    if extras:
        out["stability"] = stability(case, u_init, python)
        out["spatial"] = spatial_check(case, u_init, python)
    out["driver_wall_s"] = time.perf_counter() - t0
    return out


def stability(case, u_init, python, table=STABILITY):
    """Largest step (of those tried) with which the whole window runs, per time stepper."""
    out = {}
    for ts, ns in table.items():
        rows = probe(case, u_init, python, ts, ns)
        stable = [r["dt"] for r in rows if r["ok"]]
        failed = [r["dt"] for r in rows if not r["ok"]]
        out[ts] = {"largest_stable_dt": max(stable) if stable else None,
                   "smallest_failing_dt": min(failed) if failed else None,
                   "runs": [{k: r.get(k) for k in ("steps", "dt", "ok", "t", "failure", "good_t", "history_last")}
                            for r in rows]}
    return out


def spatial_check(case, u_init, python, n_steps=16000, points=512):
    """How much of the Dedalus-granpde difference is space: both at ``points`` from the resampled state.

    Dedalus SBDF2 (``n_steps``) at N and at ``points``, and granpde rodas4 at
    ``points`` from the same (spectrally resampled) state; the differences are
    compared on the coarse grid (the fine states restricted spectrally).
    """
    fine = resample(u_init, points)
    case_f = case.with_overrides({"domain.points": points})
    d_c = dedalus_plug_solve(case, u_init, "SBDF2", n_steps, python)
    d_f = dedalus_plug_solve(case_f, fine, "SBDF2", n_steps, python)
    g_c = granpde_converged(case, u_init)
    g_f = granpde_converged(case_f, fine)
    out = {"points": points, "dedalus": f"SBDF2 {n_steps} steps", "granpde": "rodas4 rtol 1e-10"}
    if all(r.get("ok") for r in (d_c, d_f, g_c, g_f)):
        out["dedalus_N_vs_2N"] = rel_error(case_f, resample(d_c["u"], points), d_f["u"])
        out["granpde_vs_dedalus_at_N"] = rel_error(case, g_c["u"], d_c["u"])
        out["granpde_vs_dedalus_at_2N"] = rel_error(case_f, g_f["u"], d_f["u"])
        out["granpde_N_vs_2N"] = rel_error(case_f, resample(g_c["u"], points), g_f["u"])
        out["granpde_wall_2N"] = g_f["wall"]
        log("  spatial: " + ", ".join(f"{k} {v:.2e}" for k, v in out.items() if isinstance(v, float)))
    else:
        out["failure"] = [r.get("failure") for r in (d_c, d_f, g_c, g_f) if not r.get("ok")]
    return out


def probe(case, u_init, python, timestepper, counts, t_end=None, **extra):
    """Largest stable step: solves at the given step counts (shortest first is the caller's choice)."""
    rows = []
    for n in counts:
        rec = dedalus_plug_solve(case, u_init, timestepper, n, python, t_end=t_end, **extra)
        rec.pop("u", None)
        log(f"  probe {timestepper} {n} steps (dt {rec['dt']:.3g}): "
            + ("ok" if rec["ok"] else f"FAILED at t = {rec.get('t', math.nan):.4g}: {rec.get('failure')}")
            + f"  last {rec.get('history_last')}")
        rows.append(rec)
    return rows


def main(argv=None):
    wp = _wp()
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--probe", default=None, metavar="TS:N1,N2,...", help="only probe the stability at these step counts")
    ap.add_argument("--t-end", type=float, default=None, help="probe window (default: the scene's)")
    ap.add_argument("--points", type=int, default=None, help="Dedalus resolution for --probe (resampled)")
    ap.add_argument("--extra", default="{}", help="JSON of extra spec keys for --probe (lhs, B_lhs, nu_lhs)")
    args = ap.parse_args(argv)
    python = wp.dedalus_python()
    if not python:
        log("no Dedalus: run bash benchmarks/setup_dedalus.sh")
        return 1
    case, u = wp.saturated_plug_state()
    if args.probe:
        ts, counts = args.probe.split(":")
        rows = probe(case, u, python, ts, [int(x) for x in counts.split(",")], t_end=args.t_end,
                     points=args.points, **json.loads(args.extra))
        result = {"probe": rows}
    else:
        result = dedalus_plug_runs(case, u, python, args.quick)
    text = dumps_json(result, indent=1, default=float)
    if args.out:
        args.out.write_text(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
