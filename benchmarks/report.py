"""Markdown tables of a work_precision.py result (for docs/benchmarks.md).

Usage::

    python benchmarks/report.py benchmarks/results/work_precision.json
"""

from __future__ import annotations

import json
import sys


def fmt(x, spec=".3g"):
    return "-" if x is None else format(x, spec)


def scene_table(res: dict) -> str:
    lines = [f"**{res['title']}**", ""]
    ref = res["reference"]
    if "rtol" in ref:  # an adaptive reference (the saturated plug train)
        bdf = ref.get("bdf_difference")
        lines.append(
            f"Reference: {ref['method']} at rtol = {ref['rtol']:.0e} ({ref.get('steps')} steps); at rtol ten times larger "
            f"it differs by {ref['self_convergence']:.1e}; scipy BDF at rtol = {ref['bdf_rtol']:.0e} differs by "
            + ("-" if bdf is None else f"{bdf:.1e}") + "."
        )
    else:
        lines.append(
            f"Reference: {ref['method']} at dt = {ref['dt']:.3g} s; halving its step changes the result by "
            f"{ref['self_convergence']:.1e}" + (f"; RK4 at dt = {ref['rk4_dt']:.3g} s differs by {ref['rk4_difference']:.1e}"
                                                if "rk4_difference" in ref else "") + "."
        )
    lines += ["", "| solver | setting | wall (s) | stepping (s) | steps | error |", "|---|---|---|---|---|---|"]
    for r in res["runs"]:
        setting = ", ".join(f"{k} = {v:.3g}" for k, v in r.items() if k in ("dt", "rtol") and v is not None)
        if r.get("ok"):
            lines.append(f"| {r['solver']} | {setting} | {r['wall']:.3g} | {fmt(r.get('solver_s'))} | {r.get('steps', '-')} | {r['error']:.2e} |")
        else:
            lines.append(f"| {r['solver']} | {setting} | {r['wall']:.3g} | - | - | failed: {str(r.get('failure'))[:80]} |")
    lines += ["", "| solver | wall time at error 1e-6 (s) | stepping only (s) |", "|---|---|---|"]
    for name, t in res["time_at_target"].items():
        lines.append(f"| {name} | {fmt(t)} | {fmt(res['stepping_time_at_target'].get(name))} |")
    return "\n".join(lines)


def main(path):
    r = json.loads(open(path).read())
    out = ["Machine: " + ", ".join(f"{k} {v}" for k, v in r["machine"].items()), ""]
    out.append("Headline (growth scene): " + ", ".join(
        f"{k} = {fmt(r.get(k))}" for k in ("speedup_vs_pypde_rk", "speedup_vs_scipy_bdf", "speedup_vs_dedalus", "cost_per_step_over_floor")))
    out.append("Stepping only: " + ", ".join(f"{k} = {fmt(v)}" for k, v in r.get("stepping_only", {}).items()))
    for key in ("growth", "growth_spectral", "growth_spectral_dedalus", "plug_train", "plug_train_saturated"):
        if r.get(key):
            r[key].setdefault("title", key)
            r[key].setdefault("stepping_time_at_target", {})
            out += ["", scene_table(r[key])]
            ded = r[key].get("dedalus")
            if ded and ded.get("runs"):
                ref = ded["reference"]
                out += ["", f"Dedalus peer (against its own reference: {ref['method']}, {ref['steps']} steps, "
                        f"self-convergence {ref['self_convergence']:.1e} against {ref['halved_from_steps']} steps; "
                        f"its difference to granpde's rodas4 at rtol = {ref['granpde']['rtol']:.0e}: "
                        f"{ref['difference_to_granpde']:.2e}, the window changes the state by {ref['window_change']:.2f}):", "",
                        "| solver | setting | wall (s) | stepping (s) | steps | error |", "|---|---|---|---|---|---|"]
                for d in ded["runs"]:
                    if d.get("ok"):
                        out.append(f"| {d['solver']} | dt = {d['dt']:.3g} | {d['wall']:.3g} | {fmt(d.get('solver_s'))} | {d['steps']} | {d['error']:.2e} |")
                    else:
                        out.append(f"| {d['solver']} | dt = {d['dt']:.3g} | - | - | {d['steps']} | failed: {str(d.get('failure'))[:80]} |")
            elif ded and ded.get("failure"):
                out += ["", f"Dedalus peer failed: {ded['failure']}"]
            if "speedups" in r[key]:
                out.append("")
                out.append("Speedups: " + ", ".join(f"{k} = {fmt(v)}" for k, v in r[key]["speedups"].items()))
    out += ["", "| N | ETDRK4 (us/step) | RK4 (us/step) | rhs (us) | floor (us, FFTs) | ETDRK4/floor |", "|---|---|---|---|---|---|"]
    for row in r["cost_per_step"]:
        out.append(f"| {row['N']} | {row['etdrk4_s'] * 1e6:.1f} | {row['rk4_s'] * 1e6:.1f} | {row['rhs_s'] * 1e6:.1f} | "
                   f"{row['floor_s'] * 1e6:.1f} ({row['floor_ffts']}) | {row['etdrk4_over_floor']:.2f} |")
    if r.get("rodas4_cost_per_step"):
        out += ["", "| N | RODAS4 (us/step) | floor (us) | rhs (us) | Jacobian (us, colours) | LU (us) | solve (us) | RODAS4/floor |",
                "|---|---|---|---|---|---|---|---|"]
        for row in r["rodas4_cost_per_step"]:
            out.append(f"| {row['N']} | {row['rodas4_s'] * 1e6:.1f} | {row['floor_s'] * 1e6:.1f} | {row['rhs_s'] * 1e6:.1f} | "
                       f"{row['jacobian_s'] * 1e6:.1f} ({row['colours']}) | {row['lu_s'] * 1e6:.1f} | {row['solve_s'] * 1e6:.1f} | "
                       f"{row['rodas4_over_floor']:.2f} |")
    su = r.get("startup", {})
    out += ["", "| solver | cache | import (s) | model (s) | solver + first step (s) | before first step (s) | process (s) |",
            "|---|---|---|---|---|---|---|"]
    for name, res in su.items():
        if name == "cli_one_interval_warm":
            continue
        for label, v in res.items():
            if "error" in v:
                out.append(f"| {name} | {label} | error | | | | |")
                continue
            out.append(f"| {name} | {label} | {v['import_s']:.2f} | {v['model_s']:.2f} | {v['first_step_s']:.2f} | "
                       f"{v['before_first_step_s']:.2f} | {v['process_s']:.2f} |")
    if "cli_one_interval_warm" in su:
        out.append("")
        out.append("`granpde run` for one output interval, warm caches (whole process): " + ", ".join(
            f"{k} {v['wall_s']:.2f} s" for k, v in su["cli_one_interval_warm"].items()))
    if r.get("pypde_rk4_compile_s"):
        out.append("")
        out.append("py-pde RK4 stepper compilation on consecutive solves in one process (its profiler): " +
                   ", ".join(f"{x:.1f} s" for x in r["pypde_rk4_compile_s"]))
    if r.get("pypde_implicit"):
        imp = r["pypde_implicit"]
        out += ["", f"py-pde implicit solvers, 20 steps; dz^2/(2 B_1) = {imp['diffusion_limit']:.3g} s, explicit Euler limit "
                f"{imp['euler_limit']:.3g} s, RK4 limit {imp['rk4_limit']:.3g} s:", "",
                "| solver | dt / (dz^2/(2 B_1)) | result |", "|---|---|---|"]
        for row in imp["runs"]:
            out.append(f"| {row['solver']} | {row['dt_over_diffusion_limit']:g} | {'ok' if row['ok'] else 'failed: ' + str(row['failure'])[:100]} |")
    out.append("")
    out.append(f"Benchmark wall time: {r['benchmark_wall_s']:.0f} s")
    print("\n".join(out))


if __name__ == "__main__":
    main(sys.argv[1])
