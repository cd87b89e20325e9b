"""Work-precision benchmark: error at t_end against wall time, for every solver.

Usage::

    python benchmarks/work_precision.py --quick --json     # a few minutes; one JSON object on stdout
    python benchmarks/work_precision.py --out benchmarks/results   # everything (JSON + plots)

How the numbers are taken
-------------------------
Every solve runs in this process through the same path as ``granpde run``
(model, ``solvers.make_solver``, :class:`pde.Controller`, no trackers), timed
with ``time.perf_counter`` from building the solver to the end of the run, so
that work a user pays on every solve (py-pde compiling its stepper, the ETD
coefficients) is included; py-pde's own split (its ``profiler``) is recorded
too.  Every (solver, setting) is run once as a warm-up, then ``--repeats``
times; the median is reported.  Errors are relative L2 norms of the final
perturbation (p, v/v_0 - 1) against a reference: ETDRK4 at a much smaller
step, whose own convergence (halving its step) and agreement with RK4 at half
its stable step are recorded.  The wall time "at the target error" is read
off each solver's curve: the cheapest run reaching the target, log-log
interpolated with the next cheaper run that misses it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import pde

import granpde
from granpde import load_case
from granpde.jsonio import write_json
from granpde.model import GranularFlowPDE
from granpde.solvers import SOLVERS, explicit_dt_limit, make_solver

try:  # the Dedalus peer of the saturated plug train (benchmarks/dedalus_plug.py)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from dedalus_plug import dedalus_plug_runs
except ImportError:
    dedalus_plug_runs = None

TARGET = 1e-6
#: the plug-train scene is run to its onset only: the saturated state (t ~ 60 s)
#: takes RK4 ~10^7 steps and BDF tens of minutes per setting on this machine
PLUG_T_END = 0.1
GRANPDE_SOLVERS = ("etdrk4", "rodas4", "rodas5p", "rk4", "euler")
SCENE_KEYS = ("growth", "growth_spectral", "plug_train", "plug_train_saturated")


def log(*args):
    print(*args, file=sys.stderr, flush=True)


# ------------------------------------------------------------------ scenes
def growth_scene(scheme: str | None = None, points: int | None = None):
    """The growth check: cases/paper_fig3.toml (anti-damped long waves from 1e-6)."""
    # one output interval: fixed steps are fitted to the interval (make_solver), and
    # the benchmark keeps no intermediate states
    over = {"output.interval": 0.2}
    if scheme:
        over["numerics.scheme"] = scheme
    if points:
        over["domain.points"] = points
    return load_case(ROOT / "cases" / "paper_fig3.toml").with_overrides(over or None)


def plug_train_scene():
    """The saturated plug-train scene, if its closure and case file exist (else None)."""
    from granpde import closures

    path = ROOT / "cases" / "plug_train.toml"
    if "plug_train" not in closures.FAMILIES or not path.exists():
        return None
    return load_case(path).with_overrides({"output.t_end": PLUG_T_END, "output.interval": PLUG_T_END})


#: the saturated scene starts from the state of cases/plug_train.toml at t = 60 s
SATURATED_FILE = ROOT / "benchmarks" / "results" / "plug_train_saturated.npz"
SATURATED_T = 60.0
#: ... and runs this long (the plugs move about one wavelength)
SATURATED_WINDOW = 1.0


def saturated_plug_state(regenerate: bool = False):
    """(case, u): the saturated plug train of cases/plug_train.toml at t = 60 s.

    Computed once with ``rodas4`` at rtol = 1e-9 (about a minute) and kept in
    ``benchmarks/results/plug_train_saturated.npz`` with the case text; the
    returned case runs from that state for ``SATURATED_WINDOW`` seconds.
    """
    if plug_train_scene() is None:
        return None
    base = load_case(ROOT / "cases" / "plug_train.toml")
    if regenerate or not SATURATED_FILE.exists():
        log(f"saturated plug train: running cases/plug_train.toml to t = {SATURATED_T:g} s with rodas4 (rtol 1e-9)")
        gen = base.with_overrides({"solver.name": "rodas4", "solver.rtol": 1e-9, "solver.atol": 1e-12,
                                   "output.t_end": SATURATED_T, "output.interval": SATURATED_T})
        ds = granpde.simulate(gen)
        last = ds.isel(time=-1)
        SATURATED_FILE.parent.mkdir(parents=True, exist_ok=True)
        np.savez(SATURATED_FILE, p=last["p"].values, v=last["v"].values, c=last["c"].values,
                 t=float(last["time"]), case=gen.text)
    data = np.load(SATURATED_FILE)
    u = np.array([data["p"], data["v"], data["c"]])
    case = base.with_overrides({"output.t_end": SATURATED_WINDOW, "output.interval": SATURATED_WINDOW})
    return case, u


# ------------------------------------------------------------------ errors
def perturbation(case, u):
    """(p, v/v_0 - 1[, c/c_0 - 1]) flattened: the quantity the error is measured on."""
    model = GranularFlowPDE(case)
    u0 = model.uniform_state()
    return ((u - u0) / model.basic_state_scale()[:, None]).ravel()


def rel_error(case, u, ref):
    w, wr = perturbation(case, u), perturbation(case, ref)
    return float(np.linalg.norm(w - wr) / np.linalg.norm(wr))


# --------------------------------------------------------------- one solve
def solve(case, name, initial=None, **solver):
    """Run ``case`` with solver ``name`` (overrides ``solver.*``) from ``initial``
    (n_fields, N; default: the case's own initial state); returns a record."""
    over = {"solver.name": name, **{f"solver.{k}": v for k, v in solver.items()}}
    case = case.with_overrides(over)
    model = GranularFlowPDE(case)
    state = model.initial_state() if initial is None else model.state_from_data(np.array(initial, dtype=float))
    t0 = time.perf_counter()
    rec = {"solver": name, **solver}
    try:
        sol, dt = make_solver(model, case, state.data)
        ctrl = pde.Controller(sol, t_range=(0.0, case.output.t_end), tracker=None)
        out = ctrl.run(state, dt=dt)
        wall = time.perf_counter() - t0
        ok = bool(ctrl.info.get("successful", False))
        prof = ctrl.info.get("profiler", {})
        rec.update(
            wall=wall,
            ok=ok and bool(np.all(np.isfinite(out.data))),
            dt=dt,
            steps=int(sol.info.get("steps", 0)),
            compile_s=float(prof.get("compilation", math.nan)),
            solver_s=float(prof.get("solver", math.nan)),
            u=np.array(out.data),
        )
        if not ok:
            rec["failure"] = str(ctrl.info.get("stop_reason"))
    except Exception as err:  # a solver that fails is a result, not a crash
        rec.update(wall=time.perf_counter() - t0, ok=False, failure=f"{type(err).__name__}: {err}"[:300])
    return rec


def timed(case, name, repeats=1, warmup=True, initial=None, **solver):
    """Median wall time over ``repeats`` after one warm-up solve."""
    runs = []
    if warmup:
        first = solve(case, name, initial=initial, **solver)
        if not first["ok"]:
            return first
        if first["wall"] > 5.0:  # slow settings: the warm-up plus one timed solve
            repeats = 1
    for _ in range(repeats):
        runs.append(solve(case, name, initial=initial, **solver))
    runs.sort(key=lambda r: r["wall"])
    rec = runs[len(runs) // 2]
    rec["walls"] = [r["wall"] for r in runs]
    return rec


# --------------------------------------------------------------- reference
def reference(case, n_steps: int, kind: str = "growth", initial=None):
    """The reference final state and how well it is converged.

    ETDRK4 with t_end/n_steps and half of it, plus RK4 at half its default
    step as an independent check.  On the plug-train onset ETDRK4 converges
    only at first order (the compactness-dependent diffusion is in its
    explicit part), so there the reference is RK4 at 1/8 of its stable
    step, checked against twice that step.  On the saturated plug train
    (``kind = "saturated"``, from ``initial``) RK4 would need ~10^6 steps:
    the reference is RODAS4 at rtol = 1e-11 (central-difference Jacobian), checked against rtol = 1e-10
    and, independently, against scipy's BDF at rtol = 1e-11.
    """
    t_end = case.output.t_end
    if kind == "saturated_quick":
        a = solve(case, "rodas4", initial=initial, rtol=1e-9, atol=1e-12, jacobian="central")
        b = solve(case, "rodas4", initial=initial, rtol=1e-10, atol=1e-13, jacobian="central")
        return b["u"], {"method": "rodas4", "rtol": 1e-10, "self_convergence": rel_error(case, a["u"], b["u"]),
                        "steps": b.get("steps"), "wall": b.get("wall")}
    if kind == "saturated":
        a = solve(case, "rodas4", initial=initial, rtol=1e-10, atol=1e-13, jacobian="central")
        b = solve(case, "rodas4", initial=initial, rtol=1e-11, atol=1e-14, jacobian="central")
        c = solve(case, "scipy-bdf", initial=initial, rtol=1e-11, atol=1e-14)
        info = {"method": "rodas4", "rtol": 1e-11, "self_convergence": rel_error(case, a["u"], b["u"]),
                "bdf_rtol": 1e-11, "bdf_difference": rel_error(case, c["u"], b["u"]) if c.get("ok") else None,
                "steps": b.get("steps"), "wall": b.get("wall"), "bdf_wall": c.get("wall")}
        return b["u"], info
    model = GranularFlowPDE(case.with_overrides({"solver.name": "rk4"}))
    lim = explicit_dt_limit(model, SOLVERS["rk4"].stability)
    if kind == "plug":
        a = solve(case, "rk4", dt=0.25 * lim)
        b = solve(case, "rk4", dt=0.125 * lim)
        return b["u"], {"method": "rk4", "dt": 0.125 * lim, "self_convergence": rel_error(case, a["u"], b["u"])}
    a = solve(case, "etdrk4", dt=t_end / n_steps)
    b = solve(case, "etdrk4", dt=t_end / (2 * n_steps))
    dt_rk4 = 0.5 * case.solver.dt_safety * explicit_dt_limit(model, SOLVERS["rk4"].stability)
    c = solve(case, "rk4", dt=dt_rk4)
    info = {
        "method": "etdrk4",
        "dt": t_end / (2 * n_steps),
        "self_convergence": rel_error(case, a["u"], b["u"]),
        "rk4_dt": dt_rk4,
        "rk4_difference": rel_error(case, c["u"], b["u"]),
    }
    return b["u"], info


# --------------------------------------------------------------- sweeps
def sweeps(case, quick: bool, kind: str = "growth", initial=None):
    """(solver, settings) lists for the work-precision curves of one scene.

    ``growth``: every solver on the case's own scheme (upwind2, banded BDF
    Jacobian); ``spectral``: the same scene pseudo-spectrally (BDF's Jacobian
    is then dense: fewer settings); ``plug``: the plug-train onset, where
    py-pde's explicit solvers would need ~10^5 steps of tens of ms each.
    """
    t_end = case.output.t_end
    model = GranularFlowPDE(case.with_overrides({"solver.name": "rk4"}))
    # explicit limits at the basic state and, for the saturated scene, at its initial state
    lim_rk4 = explicit_dt_limit(model, SOLVERS["rk4"].stability, initial)
    lim_euler = explicit_dt_limit(model, SOLVERS["euler"].stability, initial)
    out = []
    if kind == "plug":
        out += [("etdrk4", {"dt": t_end / n}) for n in (100, 200, 400, 800, 1600)]
        out += [("rodas4", {"rtol": r, "atol": r * 1e-3}) for r in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9)]
        out += [("rk4", {"dt": 0.9 * lim_rk4})]
        out += [("scipy-bdf", {"rtol": r, "atol": r * 1e-3}) for r in (1e-5, 1e-7, 1e-9)]
        return out
    if kind == "saturated_quick":
        # the headline ratios only: around 1e-6 for rodas4/rodas5p and scipy's BDF, py-pde's RK45 once (since
        # the held flux is kept exactly, issue 17 session 4, rtol 1e-6 is well below the target error: looser
        # settings too, so that the curve crosses it)
        out += [(name, {"rtol": r, "atol": r * 1e-3}) for name in ("rodas4", "rodas5p") for r in (3e-5, 1e-5, 3e-6, 1e-6)]
        out += [("scipy-bdf", {"rtol": r, "atol": r * 1e-3}) for r in (1e-6, 1e-8)]
        out += [("pypde-rk45", {"rtol": 1e-8})]
        return out
    if kind == "saturated":
        # py-pde's RK45 and granpde's RK4 are held at their stability limit
        # (~10^5 steps for this window): one setting each
        out += [("rodas4", {"rtol": r, "atol": r * 1e-3}) for r in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)]
        out += [("rodas5p", {"rtol": r, "atol": r * 1e-3}) for r in (1e-5, 3e-6, 1e-6, 1e-7, 1e-8, 1e-9)]
        out += [("etdrk4", {"dt": t_end / n}) for n in (1000, 2000, 4000, 8000)]
        out += [("rk4", {"dt": 0.9 * lim_rk4})]
        out += [("scipy-bdf", {"rtol": r, "atol": r * 1e-3}) for r in (1e-6, 1e-8, 1e-9, 1e-10)]
        out += [("pypde-rk45", {"rtol": 1e-8})]
        return out
    out += [("rodas4", {"rtol": r, "atol": r * 1e-3}) for r in ((1e-8, 1e-10) if quick else (1e-7, 1e-8, 1e-9, 1e-10, 1e-11))]
    etd_n = (5, 10, 20, 40) if quick else (2, 5, 10, 20, 40, 80, 160)
    out += [("etdrk4", {"dt": t_end / n}) for n in etd_n]
    rk_f = (0.9,) if quick else (0.9, 0.45)
    out += [("rk4", {"dt": f * lim_rk4}) for f in rk_f]
    if kind == "spectral":
        out += [("pypde-rk45", {"rtol": r}) for r in (1e-9, 1e-10)]
        out += [("scipy-bdf", {"rtol": r, "atol": r * 1e-3}) for r in (1e-10, 1e-12)]
        return out
    if not quick:
        # explicit Euler's stability region misses the imaginary axis: its limit is
        # set by the acoustic/advective modes and is tiny (one setting only)
        out += [("euler", {"dt": 0.9 * lim_euler})]
    rk45 = (1e-10,) if quick else (1e-6, 1e-8, 1e-9, 1e-10, 1e-11)
    out += [("pypde-rk45", {"rtol": r}) for r in rk45]
    bdf = (1e-10, 1e-12) if quick else (1e-8, 1e-10, 1e-11, 1e-12, 1e-13)
    out += [("scipy-bdf", {"rtol": r, "atol": r * 1e-3}) for r in bdf]
    if not quick:
        out += [("scipy-lsoda", {"rtol": r, "atol": r * 1e-3}) for r in (1e-10, 1e-12)]
        out += [("pypde-rk4", {"dt": 0.9 * lim_rk4})]
    return out


def time_at_target(runs, target=TARGET, key="wall"):
    """Time (``key``) at which a solver's curve reaches ``target`` (log-log interpolation)."""
    pts = sorted((r[key], r["error"]) for r in runs if r.get("ok") and np.isfinite(r.get("error", np.nan)))
    passing = [p for p in pts if p[1] <= target]
    if not passing:
        return None
    tp, ep = passing[0]
    cheaper = [p for p in pts if p[0] < tp and p[1] > target]
    if not cheaper:
        return tp
    tf, ef = cheaper[-1]
    s = (math.log(target) - math.log(ef)) / (math.log(ep) - math.log(ef))
    return float(math.exp(math.log(tf) + s * (math.log(tp) - math.log(tf))))


def work_precision(case, quick: bool, repeats: int, ref_steps: int, kind: str = "growth", initial=None):
    log(f"reference ({kind})")
    ref, ref_info = reference(case, ref_steps, kind, initial=initial)
    log(f"  self-convergence {ref_info['self_convergence']:.2e}, rk4 difference {ref_info.get('rk4_difference', math.nan):.2e}")
    runs = []
    for name, settings in sweeps(case, quick, kind, initial):
        # granpde solvers: warm-up + median of repeats.  py-pde compiles its stepper
        # on every solve (tens of seconds here), so a warm-up buys nothing there:
        # one solve each; scipy solvers take seconds, one solve each too.
        mine = name in GRANPDE_SOLVERS
        rec = timed(case, name, repeats=repeats if mine else 1, warmup=mine, initial=initial, **settings)
        if rec.get("ok"):
            rec["error"] = rel_error(case, rec.pop("u"), ref)
        rec.pop("u", None)
        log(f"  {name:22s} {json.dumps(dict(settings))}: wall {rec['wall']:.3g} s, "
            f"error {rec.get('error', float('nan')):.2e}" + ("" if rec.get("ok") else f"  FAILED {rec.get('failure')}"))
        runs.append(rec)
    return {"reference": ref_info, "runs": runs, **targets(runs)}


def by_solver(runs) -> dict:
    """Runs grouped by solver name, in their order."""
    by = {}
    for r in runs:
        by.setdefault(r["solver"], []).append(r)
    return by


def targets(runs) -> dict:
    """Time at the target error per solver: wall, and stepping only (the Controller's "solver"
    profile, without py-pde's compilation; runs that have it)."""
    by = by_solver(runs)
    return {
        "time_at_target": {name: time_at_target(rs) for name, rs in by.items()},
        "stepping_time_at_target": {name: time_at_target([r for r in rs if "solver_s" in r], key="solver_s")
                                    for name, rs in by.items()},
    }


def speedups(at):
    best = [at[n] for n in GRANPDE_SOLVERS if at.get(n)]
    fastest = min(best) if best else None

    def ratio(name):
        return None if (fastest is None or not at.get(name)) else at[name] / fastest

    return fastest, {"speedup_vs_pypde_rk": ratio("pypde-rk45"), "speedup_vs_scipy_bdf": ratio("scipy-bdf"),
                     "speedup_vs_dedalus": ratio("dedalus-rk443")}


# ------------------------------------------------------- cost per step vs N
def _floor_module():
    import etd_floor

    return etd_floor


def _best_of(fn, repeats=5, min_time=0.2):
    """Seconds per call: best of ``repeats`` batches of at least ``min_time`` s."""
    fn()
    n = 1
    while True:
        t = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t
        if dt > min_time:
            break
        n *= 2
    best = dt / n
    for _ in range(repeats - 1):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def cost_per_step(points=(128, 256, 512, 1024, 2048, 4096, 8192), steps=20):
    """Seconds per step of ETDRK4 and RK4 on the spectral growth scene, and the floor."""
    from granpde.solvers import etdrk4 as etd

    floor = _floor_module()
    rows = []
    for n in points:
        case = growth_scene("spectral", n)
        model = GranularFlowPDE(case)
        mod = etd.compile_etd(model)
        solver = etd.ETDRK4Solver(model)
        A, cf = solver.coefficients(1e-3)
        u = model.initial_data()
        u0 = model.family.basic_state(case)
        wh = mod.to_fourier(u, u0)
        args = (cf["E"], cf["E2"], cf["Q"], cf["f1"], cf["f2"], cf["f3"], A, u0, model.prm, model.mult, model.dz)
        rk = model.kernels.advance_rk4
        nf = len(model.fields)
        # derivatives the enabled terms read, spectrally distinct: d1 and du coincide
        derivs = {(("d2" if a == "d2" else "d1"), row) for t in model.family.terms for a, row in t.needs}
        n_inv, n_fwd = nf + len(derivs), nf
        whc = wh.copy()
        fns = {
            "etd": lambda: mod.advance_etdrk4(wh, u, steps, *args),
            "rk4": lambda: rk(u, 1e-9, steps, model.prm, model.mult, model.dz),
            "rhs": lambda: model.kernels.rhs(u, model.prm, model.mult, model.dz),
            "floor": lambda: [floor.floor_step(whc, cf["E2"], cf["Q"], n_inv, n_fwd) for _ in range(steps)],
        }
        # interleaved rounds, best of each: the machine is shared, so the
        # minimum over rounds is the least disturbed estimate of each
        best = dict.fromkeys(fns, math.inf)
        for _ in range(5):
            for k, fn in fns.items():
                best[k] = min(best[k], _best_of(fn, repeats=1, min_time=0.05))
        t_etd, t_rk4, t_rhs, t_floor = best["etd"] / steps, best["rk4"] / steps, best["rhs"], best["floor"] / steps
        rows.append({"N": n, "etdrk4_s": t_etd, "rk4_s": t_rk4, "rhs_s": t_rhs, "floor_s": t_floor,
                     "floor_ffts": 4 * (n_inv + n_fwd), "etdrk4_over_floor": t_etd / t_floor})
        log(f"  N = {n:5d}: etdrk4 {t_etd * 1e6:8.1f} us/step, rk4 {t_rk4 * 1e6:8.1f} us/step, "
            f"floor {t_floor * 1e6:8.1f} us ({4 * (n_inv + n_fwd)} FFTs), ratio {t_etd / t_floor:.2f}")
    return rows


def rosenbrock_cost_per_step(points=(256, 512, 1024, 2048, 4096, 8192), steps=10):
    """Seconds per Rosenbrock step on the plug-train scene, against the floor of its kernels.

    The method is the shipped case's (``cases/plug_train.toml``: rodas4 or
    rodas5p; rodas4 when it names another solver), s its stages (6 or 8).
    Set-up (colouring, band layout: once per solve) is excluded.  The floor is
    what one step cannot avoid, each part timed alone: s evaluations of
    the right-hand side (one per stage), the Jacobian as the solver computes
    it (``solver.jacobian``: analytic, or one ``rhs_local`` per colour plus
    one), the forcing's rank-one row, one banded LU of
    ``I/(h gamma) - J`` at the stencil's bandwidth with its bordered block
    (the periodic corners) and s + 1 solves (s stages and the
    Sherman-Morrison vector).  Above the floor is the Python glue of the
    step.  (The keys keep the name ``rodas4_*``.)
    """
    from granpde.solvers.rodas4 import TABLEAUS, RosenbrockSolver
    from granpde.solvers.sparsity import SparseJacobian

    rows = []
    for n in points:
        case = load_case(ROOT / "cases" / "plug_train.toml").with_overrides({"domain.points": n})
        method = case.solver.name if case.solver.name in TABLEAUS else "rodas4"
        stages = len(TABLEAUS[method]["M"])
        model = GranularFlowPDE(case)
        u = model.initial_data()
        jac = SparseJacobian(model, method=case.solver.jacobian)  # as the solver computes it
        jac.evaluate(u)
        g = jac.forcing_row(u)
        lu_solve = jac.factor(4e3)
        b = np.random.default_rng(0).standard_normal(u.size)
        kern, prm, mult, dz = model.kernels, model.prm, model.mult, model.dz
        dt = 1e-3
        solver = RosenbrockSolver(model, adaptive=False, method=method, error_norm=case.solver.error_norm)
        stepper = solver.make_stepper(model.state_from_data(u), dt)  # set-up (colouring, layout) excluded

        def steps_fn():
            stepper(model.state_from_data(u), 0.0, steps * dt)

        fns = {
            "step": steps_fn,
            "rhs": lambda: kern.rhs(u, prm, mult, dz),
            "jacobian": lambda: jac.evaluate(u),
            "forcing_row": lambda: jac.forcing_row(u),
            "lu": lambda: jac.factor(4e3),
            "solve": lambda: lu_solve(b),
        }
        best = dict.fromkeys(fns, math.inf)
        for _ in range(3):
            for k, fn in fns.items():
                best[k] = min(best[k], _best_of(fn, repeats=1, min_time=0.05))
        t_step = best["step"] / steps
        floor = stages * best["rhs"] + best["jacobian"] + best["forcing_row"] + best["lu"] + (stages + 1) * best["solve"]
        rows.append({"N": n, "rodas4_s": t_step, "floor_s": floor, "rhs_s": best["rhs"], "jacobian_s": best["jacobian"],
                     "forcing_row_s": best["forcing_row"], "lu_s": best["lu"], "solve_s": best["solve"],
                     "colours": jac.n_colours, "jacobian_method": jac.method, "linear_solver": "banded" if jac.banded is not None else "superlu",
                     "bandwidth": getattr(jac.banded, "kl", None), "border": getattr(jac.banded, "rank", None),
                     "rodas4_over_floor": t_step / floor, "forcing": g is not None, "method": method})
        log(f"  N = {n:5d}: {method} {t_step * 1e6:8.1f} us/step, floor {floor * 1e6:8.1f} us "
            f"(rhs {best['rhs'] * 1e6:.1f}, jacobian {best['jacobian'] * 1e6:.1f}, lu {best['lu'] * 1e6:.1f}, "
            f"solve {best['solve'] * 1e6:.1f}), ratio {t_step / floor:.2f}")
    return rows


def shipped_run_s(case_path, reference=None):
    """Wall time of ``granpde run CASE`` as shipped (a subprocess, warm caches), and its final state's error.

    The caches are warmed by a run of one output interval.  ``reference``:
    (case, u) of a reference final state; the error is :func:`rel_error`.
    """
    case = load_case(case_path)
    with tempfile.TemporaryDirectory() as run_dir:
        out = os.path.join(run_dir, "run.nc")
        base = [sys.executable, "-m", "granpde", "run", str(case_path), "-q", "-o", out, "--overwrite"]
        subprocess.run(base + ["--set", f"output.t_end={case.output.interval}"], capture_output=True)
        t = time.perf_counter()
        p = subprocess.run(base, capture_output=True, text=True)
        rec = {"case": str(Path(case_path).relative_to(ROOT)), "wall_s": time.perf_counter() - t,
               "returncode": p.returncode, "load_after": os.getloadavg()[0]}
        if p.returncode:
            rec["stderr"] = p.stderr[-500:]
        elif reference is not None:
            import xarray as xr

            with xr.open_dataset(out) as ds:
                last = ds.isel(time=-1)
                u = np.array([last[f].values for f in GranularFlowPDE(case).fields])
                rec["error"] = rel_error(case, u, reference)
    log(f"  granpde run {rec['case']}: {rec['wall_s']:.2f} s" + (f", error {rec['error']:.2e}" if "error" in rec else ""))
    return rec


# --------------------------------------------------------------- start-up
STARTUP_SNIPPET = r'''
import json, sys, time
t0 = time.perf_counter()
from granpde import load_case
from granpde.model import GranularFlowPDE
from granpde.solvers import make_solver
case = load_case(sys.argv[1]).with_overrides({"solver.name": sys.argv[2]})
t1 = time.perf_counter()
model = GranularFlowPDE(case)
t2 = time.perf_counter()
solver, dt = make_solver(model, case)
state = model.initial_state()
stepper = solver.make_stepper(state, dt)
stepper(state, 0.0, dt)
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "model_s": t2 - t1, "first_step_s": t3 - t2, "before_first_step_s": t3 - t0}))
'''


def startup(case_path, solvers=("etdrk4", "rk4"), cold=True):
    """Seconds from interpreter start to the end of the first step, cold and warm caches."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ)
        for name in solvers:
            if cold:  # empty caches of their own for each solver
                env["GRANPDE_CACHE_DIR"] = os.path.join(tmp, name, "granpde")
                env["NUMBA_CACHE_DIR"] = os.path.join(tmp, name, "numba")
            res = {}
            if not cold:  # prime the caches (a source change since the last run recompiles)
                subprocess.run([sys.executable, "-c", STARTUP_SNIPPET, str(case_path), name], capture_output=True, env=env)
            for label in (("cold", "warm") if cold else ("warm",)):
                t = time.perf_counter()
                p = subprocess.run([sys.executable, "-c", STARTUP_SNIPPET, str(case_path), name],
                                   capture_output=True, text=True, env=env)
                wall = time.perf_counter() - t
                if p.returncode:
                    res[label] = {"error": p.stderr[-500:]}
                    continue
                res[label] = json.loads(p.stdout.strip().splitlines()[-1]) | {"process_s": wall}
            out[name] = res
            log(f"  start-up {name}: " + ", ".join(f"{k} {v.get('before_first_step_s', math.nan):.2f} s" for k, v in res.items()))
        # the whole CLI, warm: `granpde run` of the case for one output interval
        cli = {}
        for name in solvers:
            with tempfile.TemporaryDirectory() as run_dir:
                case = load_case(case_path)
                args = [sys.executable, "-m", "granpde", "run", str(case_path), "-q", "-o", os.path.join(run_dir, "x.nc"),
                        "--set", f"solver.name={name}", "--set", f"output.t_end={case.output.interval}"]
                subprocess.run(args, capture_output=True, env=env)  # warm the caches
                t = time.perf_counter()
                p = subprocess.run(args + ["--overwrite"], capture_output=True, text=True, env=env)
                cli[name] = {"wall_s": time.perf_counter() - t, "returncode": p.returncode}
        out["cli_one_interval_warm"] = cli
    return out


MEMORY_SNIPPET = r'''
import json, resource, sys


def hwm_kib():
    # VmHWM of this process's own memory map: Linux carries ru_maxrss over
    # from the parent through fork + exec, so a child spawned by a big
    # benchmark process would report the parent's peak
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return float(line.split()[1])
    except OSError:
        pass
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


sys.path.insert(0, sys.argv[1])
import work_precision as wp
base = hwm_kib()
case = wp.growth_scene(sys.argv[3] if len(sys.argv) > 3 else None)
settings = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
rec = wp.solve(case, sys.argv[2], **settings)
peak = hwm_kib()
print(json.dumps({"ok": rec["ok"], "peak_rss_MiB": peak / 1024, "rss_before_solve_MiB": base / 1024}))
'''


def peak_memory(settings=None):
    """Peak resident memory of one growth-scene solve per solver, each in a fresh process (MiB)."""
    settings = settings or {"etdrk4": ("upwind2", {"dt": 0.01}), "rk4": ("upwind2", {}), "rodas4": ("upwind2", {"rtol": 1e-10}),
                            "scipy-bdf": ("upwind2", {"rtol": 1e-11, "atol": 1e-14}),
                            "pypde-rk45": ("upwind2", {"rtol": 1e-9})}
    out = {}
    for name, (scheme, kw) in settings.items():
        p = subprocess.run([sys.executable, "-c", MEMORY_SNIPPET, str(ROOT / "benchmarks"), name, scheme, json.dumps(kw)],
                           capture_output=True, text=True)
        try:
            out[name] = json.loads(p.stdout.strip().splitlines()[-1]) | {"settings": kw}
        except (IndexError, ValueError):
            out[name] = {"error": p.stderr[-300:]}
        log(f"  peak memory {name}: {out[name].get('peak_rss_MiB', math.nan):.0f} MiB "
            f"(before the solve {out[name].get('rss_before_solve_MiB', math.nan):.0f} MiB)")
    return out


def pypde_compile_per_solve(case, repeats=2):
    """py-pde's stepper compilation on repeated solves in one process (its profiler)."""
    rows = []
    for _ in range(repeats):
        rec = solve(case, "pypde-rk4", dt=1e-5)
        rows.append(rec.get("compile_s"))
    return rows


# --------------------------------------------------- py-pde implicit solvers
def implicit_limits(case, factors=(0.5, 1.0, 2.0, 10.0)):
    """py-pde implicit / Crank-Nicolson at multiples of the diffusive limit dz^2/(2 B_1).

    20 steps each; py-pde iterates each step to a fixed point (``maxiter``
    100, ``maxerror`` = solver.rtol), no Newton.
    """
    from granpde.solvers import simple_limits

    model = GranularFlowPDE(case.with_overrides({"solver.name": "rk4"}))
    lim = simple_limits(case)["diffusion"]
    rows = []
    for name in ("pypde-implicit", "pypde-crank-nicolson"):
        for f in factors:
            # dt must divide t_end for a fixed step: a run of 20 steps
            c = case.with_overrides({"output.t_end": 20 * f * lim, "output.interval": 20 * f * lim})
            rec = solve(c, name, dt=f * lim)
            rows.append({"solver": name, "dt_over_diffusion_limit": f, "dt": f * lim, "ok": rec["ok"],
                         "failure": rec.get("failure"), "wall": rec["wall"]})
            log(f"  {name} at {f} x dz^2/(2 B_1): {'ok' if rec['ok'] else 'FAILED ' + str(rec.get('failure'))[:120]}")
    return {"diffusion_limit": lim, "euler_limit": explicit_dt_limit(model, SOLVERS["euler"].stability),
            "rk4_limit": explicit_dt_limit(model, SOLVERS["rk4"].stability), "runs": rows}


# ------------------------------------------------------------ Dedalus peer
def dedalus_python():
    """The Dedalus virtualenv's interpreter ($DEDALUS_PYTHON or the setup script's default), or None."""
    path = os.environ.get("DEDALUS_PYTHON") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "granpde", "dedalus-venv", "bin", "python")
    return path if os.path.exists(path) else None


def dedalus_solve(case, timestepper: str, n_steps: int, python: str):
    """One Dedalus solve of the scene (benchmarks/dedalus_growth.py in a subprocess)."""
    from granpde import closures as C

    model = GranularFlowPDE(case)
    u = model.initial_data()
    prm = model.prm
    names = ("P0", "rho_s", "c0", "gamma", "B1", "kappa", "b", "mu_s", "R", "v0", "wall", "E_gs", "E_ws")
    spec = {"constants": {k: float(prm[C.CONSTANTS.index(k)]) for k in names}, "N": case.domain.points,
            "L": case.length, "p0": u[0].tolist(), "w0": (u[1] - case.v0).tolist(), "timestepper": timestepper,
            "dt": case.output.t_end / n_steps, "steps": n_steps}
    with tempfile.TemporaryDirectory() as tmp:
        sp, op = os.path.join(tmp, "spec.json"), os.path.join(tmp, "out.npz")
        Path(sp).write_text(json.dumps(spec))
        t = time.perf_counter()
        proc = subprocess.run([python, str(ROOT / "benchmarks" / "dedalus_growth.py"), sp, op],
                              capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
        process_s = time.perf_counter() - t
        rec = {"solver": f"dedalus-{timestepper.lower()}", "dt": spec["dt"], "steps": n_steps, "process_s": process_s}
        if proc.returncode or not os.path.exists(op):
            rec.update(ok=False, wall=process_s, failure=proc.stderr[-300:])
            return rec
        d = np.load(op)
        # wall: problem set-up (matrices) + stepping, without importing dedalus
        rec.update(ok=bool(d["ok"]), wall=float(d["setup_s"] - d["import_s"] + d["run_s"]),
                   solver_s=float(d["run_s"]), import_s=float(d["import_s"]),
                   u=np.vstack([d["p"], d["w"] + case.v0]))
    return rec


def dedalus_runs(case, ref, python, quick):
    """Dedalus RK443 and SBDF2 at several steps on the spectral growth scene."""
    runs = []
    # RK443 is third order, SBDF2 second (measured: RK443 errors fall 60-64x per
    # 4x steps towards granpde's reference, 3.6e-9 at 5120 steps)
    counts = {"RK443": (80, 320, 1280) if quick else (20, 80, 320, 1280, 2560),
              "SBDF2": () if quick else (160, 640, 2560, 10240)}
    for ts, ns in counts.items():
        for n in ns:
            rec = dedalus_solve(case, ts, n, python)
            if rec["ok"]:
                rec["error"] = rel_error(case, rec.pop("u"), ref)
            rec.pop("u", None)
            log(f"  {rec['solver']:22s} dt {rec['dt']:.3g}: wall {rec['wall']:.3g} s (process {rec['process_s']:.3g} s), "
                f"error {rec.get('error', float('nan')):.2e}" + ("" if rec["ok"] else f" FAILED {rec.get('failure')}"))
            runs.append(rec)
    return runs


# ------------------------------------------------------------------ output
def machine():
    import numba
    import scipy

    info = {"python": sys.version.split()[0], "platform": platform.platform(), "processor": platform.processor(),
            "cpus": os.cpu_count(), "granpde": granpde.__version__, "py-pde": pde.__version__,
            "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__}
    try:
        info["load_average"] = os.getloadavg()
    except OSError:
        pass
    ded = dedalus_python()
    info["dedalus"] = None
    if ded:  # Dedalus lives in its own virtualenv (benchmarks/setup_dedalus.sh)
        p = subprocess.run([ded, "-c", "import dedalus; print(dedalus.__version__)"], capture_output=True, text=True)
        info["dedalus"] = p.stdout.strip().splitlines()[-1] if p.returncode == 0 and p.stdout.strip() else None
    return info


def plot(result, path):
    """Log-log error vs time per solve (left: wall, right: stepping only), points in setting order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    # (a Dedalus peer's errors are against its own reference: see docs/benchmarks.md)
    by = by_solver([r for r in result["runs"] + (result.get("dedalus") or {}).get("runs", [])
                    if r.get("ok") and r.get("error") is not None])
    for ax, key, label in zip(axes, ("wall", "solver_s"), ("wall time per solve (s)", "stepping time per solve (s), py-pde compilation excluded")):
        for name, runs in sorted(by.items()):
            ax.loglog([r[key] for r in runs], [max(r["error"], 1e-16) for r in runs], "o-", label=name)
        ax.axhline(TARGET, color="k", lw=0.8, ls=":")
        ax.set_xlabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("relative L2 error of the perturbation at t_end")
    axes[0].legend(fontsize=8)
    fig.suptitle(result.get("title", ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def scene_growth(quick, repeats) -> dict:
    """The growth scene (upwind2): work-precision runs and the headline speed-ups."""
    log("growth scene (cases/paper_fig3.toml, numerics.scheme = upwind2)")
    growth = growth_scene()
    wp = work_precision(growth, quick, repeats, ref_steps=640)
    wp["title"] = "growth check (paper_fig3), upwind2, N = %d" % growth.domain.points
    fastest, ratios = speedups(wp["time_at_target"])
    run_only = speedups(wp["stepping_time_at_target"])[1]
    return {"growth": wp, **ratios, "fastest_granpde_s": fastest,
            "stepping_only": {k + "_stepping_only": v for k, v in run_only.items()}}


def scene_growth_spectral(quick, repeats, ded) -> dict:
    """The spectral growth scene with the Dedalus peer (quick: ETDRK4 at four steps only)."""
    log("growth scene, spectral" + (" (Dedalus peer)" if quick else ""))
    spec = growth_scene("spectral")
    out = {}
    if quick:
        ref, ref_info = reference(spec, 640)
        runs = []
        for n in (5, 10, 20, 40):
            rec = timed(spec, "etdrk4", repeats=repeats, dt=spec.output.t_end / n)
            rec["error"] = rel_error(spec, rec.pop("u"), ref)
            runs.append(rec)
        runs += dedalus_runs(spec, ref, ded, quick=True)
        wp = {"reference": ref_info, "runs": runs, **targets(runs)}
        out["growth_spectral_dedalus"] = wp
        granpde_best = wp["time_at_target"].get("etdrk4")
    else:
        wp = work_precision(spec, False, repeats, ref_steps=640, kind="spectral")
        if ded:
            ref, _ = reference(spec, 640)
            wp["runs"] += dedalus_runs(spec, ref, ded, quick=False)
            wp.update(targets(wp["runs"]))
        wp["title"] = "growth check (paper_fig3), spectral, N = %d" % spec.domain.points
        wp["speedups"] = speedups(wp["time_at_target"])[1]
        out["growth_spectral"] = wp
        granpde_best = min((t for n, t in wp["time_at_target"].items() if n in GRANPDE_SOLVERS and t), default=None)
    if wp["time_at_target"].get("dedalus-rk443") and granpde_best:
        out["speedup_vs_dedalus"] = wp["time_at_target"]["dedalus-rk443"] / granpde_best
    return out


def scene_plug_onset(repeats) -> dict:
    """The plug-train onset from white noise (cases/plug_train.toml to PLUG_T_END)."""
    plug = plug_train_scene()
    if plug is None:
        return {"plug_train": None}
    log("plug-train onset (cases/plug_train.toml to t = %g s)" % PLUG_T_END)
    wp = work_precision(plug, False, repeats, ref_steps=0, kind="plug")
    wp["title"] = "plug-train onset (plug_train.toml, t_end = %g s), upwind2, N = %d" % (PLUG_T_END, plug.domain.points)
    wp["speedups"] = speedups(wp["time_at_target"])[1]
    return {"plug_train": wp}


def scene_saturated(quick, repeats, ded, with_dedalus) -> dict:
    """The saturated plug train (the state of cases/plug_train.toml at SATURATED_T), with its Dedalus peer."""
    sat = saturated_plug_state()
    if sat is None:
        return {"plug_train_saturated": None}
    sat_case, sat_u = sat
    log("saturated plug train (cases/plug_train.toml from its state at t = %g s, %g s window)" % (SATURATED_T, SATURATED_WINDOW))
    # quick: the headline ratios only (fewer settings, a cheaper reference, no Dedalus)
    wp = work_precision(sat_case, quick, repeats, ref_steps=0, kind="saturated_quick" if quick else "saturated",
                        initial=sat_u)
    if not quick and ded and dedalus_plug_runs is not None and with_dedalus:
        try:
            # RK443 and SBDF2 at four step counts each against the 64000-step
            # RK443 reference (the stability and N = 512 probes of
            # dedalus_plug.py are left to its own command)
            extra = dedalus_plug_runs(sat_case, sat_u, ded, quick=False, extras=False,
                                      counts={"RK443": (1000, 4000, 8000, 16000), "SBDF2": (1000, 4000, 8000, 16000)})
        except Exception as err:  # the peer failing is a result, not a crash of the benchmark
            extra = {"failure": f"{type(err).__name__}: {err}"[:300]}
        wp["dedalus"] = extra
        wp["time_at_target"].update(extra.get("time_at_target", {}))
    wp["title"] = "saturated plug train (plug_train.toml from t = %g s, %g s), upwind2, N = %d" % (
        SATURATED_T, SATURATED_WINDOW, sat_case.domain.points)
    wp["speedups"] = speedups(wp["time_at_target"])[1]
    return {"plug_train_saturated": wp}


def costs(quick) -> dict:
    """Cost per step against the floor: ETDRK4 (spectral growth scene) and RODAS4 (plug train)."""
    log("cost per step (spectral growth scene)")
    rows = cost_per_step((128, 1024, 8192) if quick else (128, 256, 512, 1024, 2048, 4096, 8192))
    log("cost per step of rodas4 (plug-train scene)")
    rrows = rosenbrock_cost_per_step((256, 2048, 8192) if quick else (256, 512, 1024, 2048, 4096, 8192))
    return {"cost_per_step": rows, "cost_per_step_over_floor": max(r["etdrk4_over_floor"] for r in rows),
            "rodas4_cost_per_step": rrows, "rodas4_cost_per_step_over_floor": max(r["rodas4_over_floor"] for r in rrows)}


def shipped_runs() -> dict:
    """``granpde run`` of the shipped default and plug-train cases (wall time, warm caches)."""
    log("shipped cases as a user runs them")
    sat = saturated_plug_state()
    out = {"default_run": shipped_run_s(ROOT / "cases" / "default.toml"),
           "plug_train_run": shipped_run_s(ROOT / "cases" / "plug_train.toml", reference=sat[1] if sat else None)}
    out["default_run_s"] = out["default_run"]["wall_s"]
    out["plug_train_run_s"] = out["plug_train_run"]["wall_s"]
    return out


def extras() -> dict:
    """Full run only: peak memory, py-pde's per-solve compilation, its implicit solvers near the limit."""
    growth = growth_scene()
    log("peak memory")
    out = {"peak_memory": peak_memory()}
    log("py-pde per-solve compilation")
    out["pypde_rk4_compile_s"] = pypde_compile_per_solve(growth)
    log("py-pde implicit solvers near the explicit limit")
    out["pypde_implicit"] = implicit_limits(growth)
    return out


def summary_of(result) -> dict:
    """The headline keys (``--json``)."""
    summary = {k: result.get(k) for k in ("speedup_vs_pypde_rk", "speedup_vs_scipy_bdf", "speedup_vs_dedalus",
                                          "cost_per_step_over_floor", "rodas4_cost_per_step_over_floor",
                                          "fastest_granpde_s", "target_error", "default_run_s", "plug_train_run_s")}
    summary["time_at_target_s"] = result["growth"]["time_at_target"]
    summary.update(result["stepping_only"])
    for key in ("plug_train", "plug_train_saturated"):
        if result.get(key):
            summary[key] = {**result[key]["speedups"], "speedups": result[key]["speedups"],
                            "time_at_target_s": result[key]["time_at_target"]}
    if result.get("plug_train_run"):
        summary["plug_train_run_error"] = result["plug_train_run"].get("error")
    summary["load_average"] = [result["machine"].get("load_start"), os.getloadavg()[0]]
    summary["benchmark_wall_s"] = result["benchmark_wall_s"]
    return summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer settings, one scene (a few minutes)")
    ap.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")
    ap.add_argument("--out", type=Path, default=None, help="directory for the full JSON and plots")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats per granpde setting (median)")
    ap.add_argument("--plot-only", type=Path, default=None, metavar="JSON", help="redraw the plots of a result file into its directory")
    ap.add_argument("--memory", action="store_true", help="only the peak-memory measurement (JSON on stdout)")
    ap.add_argument("--no-dedalus-plug", action="store_true", help="leave out the Dedalus peer of the saturated plug train")
    args = ap.parse_args(argv)
    if args.memory:
        print(json.dumps(peak_memory()))
        return 0
    if args.plot_only:
        result = json.loads(args.plot_only.read_text())
        for key in SCENE_KEYS:
            if result.get(key):
                plot(result[key], args.plot_only.parent / f"work_precision_{key}.png")
        return 0
    quick = args.quick
    repeats = args.repeats or (3 if quick else 5)
    t_start = time.perf_counter()
    result = {"machine": machine() | {"load_start": os.getloadavg()[0]}, "target_error": TARGET, "quick": quick,
              "repeats": repeats}
    ded = dedalus_python()
    result.update(scene_growth(quick, repeats))
    if ded or not quick:
        result.update(scene_growth_spectral(quick, repeats, ded))
    if not quick:
        result.update(scene_plug_onset(repeats))
    result.update(scene_saturated(quick, repeats, ded, with_dedalus=not args.no_dedalus_plug))
    result.update(costs(quick))
    result.update(shipped_runs())
    log("start-up")
    result["startup"] = startup(ROOT / "cases" / "default.toml", cold=not quick)
    if not quick:
        result.update(extras())
    result["benchmark_wall_s"] = time.perf_counter() - t_start

    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        write_json(args.out / ("work_precision_quick.json" if quick else "work_precision.json"), result, default=float)
        for key in SCENE_KEYS:
            if result.get(key):
                plot(result[key], args.out / f"work_precision_{key}{'_quick' if quick else ''}.png")
    summary = summary_of(result)
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        log(json.dumps(summary, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
