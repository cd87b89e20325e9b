"""Long plug-train runs behind docs/plugs.md: grid refinement, lambda/D against eta and a,
the dilute scene c_0 = 0.35, and the Table 1 conditions.

Each job runs one case with overrides, writes its netCDF to ``--dir`` and its
``granpde.analysis.plugs.summary`` (plus the fastest linear mode of the case) to
``--dir/NAME.json``.  Jobs are independent: run several processes at once.

Usage::

    python benchmarks/plug_train_scans.py --list
    python benchmarks/plug_train_scans.py JOB [JOB ...] --dir /tmp/plugscan
    python benchmarks/plug_train_scans.py --table --dir /tmp/plugscan   # collect the JSON
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from granpde.jsonio import read_json, write_json

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "cases" / "plug_train.toml"
# ETDRK4 at twice its default step on 256 points (the linear part is exact; at 4x
# the default the state after 10 s differed by 0.7 % of the amplitude)
ETD = {"solver.name": "etdrk4", "solver.dt": 2.5e-4}
#: the step of the refinement runs: the 256-point default, kept on the finer grids
ETD_REF = {"solver.name": "etdrk4", "solver.dt": 1.2748e-4}
#: the solver these jobs took from the case file when their numbers in docs/plugs.md
#: were measured (the case now ships rodas4)
BDF = {"solver.name": "scipy-bdf", "solver.rtol": 1e-5, "solver.atol": 1e-8}

def _modes(n_max: int = 24, amplitude: float = 3e-4, seed: int = 7) -> list[dict]:
    """The same initial perturbation on every grid: modes n = 1..n_max of c with fixed
    pseudo-random phases (grid noise would be a different field on each grid)."""
    rng = np.random.default_rng(seed)
    return [{"field": "c", "n": n, "amplitude": amplitude, "phase": float(rng.uniform(0, 2 * np.pi))}
            for n in range(1, n_max + 1)]


#: refinement runs: identical initial data, same step, 45 s
REF = {"initial.noise_amplitude": 0.0, "initial.modes": _modes(), "output.t_end": 45.0}

JOBS: dict[str, tuple[Path, dict]] = {
    "ref256": (BASE, {**REF, **ETD_REF}),
    "ref512": (BASE, {"domain.points": 512, **REF, **ETD_REF}),
    "ref1024": (BASE, {"domain.points": 1024, **REF, **ETD_REF}),
    # BDF for a = 0.5 D: with eta = 0 nothing damps the grid scale and ETDRK4 at 2.5e-4 s blew up
    "a0.5D_bdf": (BASE, {"physics.grain_viscosity": 0.0, "closure.plug_length": "spectral", "closure.filter_grain_stress": False,
                         "physics.plug_length_a": 5e-3, **BDF}),
    # grid refinement of the shipped case (50 D)
    "N256": (BASE, {**BDF}),
    "N256_etd": (BASE, {**ETD_REF}),
    "N512": (BASE, {"domain.points": 512, **ETD_REF}),
    "N1024": (BASE, {"domain.points": 1024, **ETD_REF}),
    # the prototype's long domain: 512 points on 100 D, from noise
    "L100": (BASE, {"domain.points": 512, "domain.length_over_D": 100.0, **ETD_REF}),
    # lambda/D against the grain viscosity (50 D, 256 points)
    "eta50": (BASE, {"physics.grain_viscosity": 50.0, **ETD}),
    "eta200": (BASE, {"physics.grain_viscosity": 200.0, **ETD}),
    "eta400": (BASE, {"physics.grain_viscosity": 400.0, **ETD}),
    # lambda/D against the plug-length constant a: exp(-a|k|) on the wall stress only, eta = 0
    "a0.5D": (BASE, {"physics.grain_viscosity": 0.0, "closure.plug_length": "spectral", "closure.filter_grain_stress": False,
                     "physics.plug_length_a": 5e-3, **ETD}),
    "a1D": (BASE, {"physics.grain_viscosity": 0.0, "closure.plug_length": "spectral", "closure.filter_grain_stress": False,
                   "physics.plug_length_a": 1e-2, **ETD}),
    # dilute scene: real plugs and bubbles
    # (scipy BDF: the Darcy diffusivity varies ~10x between plugs and bubbles)
    "c0.35": (BASE, {"physics.compactness": 0.35, **BDF}),
    # the same with the shipped solver: it stops at t = 3.36 s with c -> c_max
    "c0.35_rodas4": (BASE, {"physics.compactness": 0.35}),
}
for run in (1, 3, 4, 5, 6, 8, 10):  # runs 2, 7, 9 repeat the conditions of 1, 6, 8
    JOBS[f"table1_run{run:02d}"] = (ROOT / "cases" / "table1" / f"run{run:02d}.toml", {})


def fastest_linear(case) -> dict:
    from granpde import linear
    from granpde.model import GranularFlowPDE

    model = GranularFlowPDE(case)
    kD = np.linspace(0.005, 8.0, 4000)
    omega, _ = linear.dispersion(model, kD / case.D)
    g = omega[0].imag
    i = int(np.argmax(g))
    band = kD[g > 0]
    return {
        "linear_fastest_kD": float(kD[i]),
        "linear_fastest_lambda_over_D": float(2 * np.pi / kD[i]),
        "linear_growth": float(g[i]),
        "linear_phase_speed": float(omega[0].real[i] / (kD[i] / case.D)),
        "linear_band_kD": [float(band.min()), float(band.max())] if band.size else None,
    }


def run_job(name: str, out: Path) -> dict:
    from granpde import load_case
    from granpde.analysis import plugs as diagnostics
    from granpde.run import RunStopped, simulate

    path, over = JOBS[name]
    case = load_case(path, over)
    nc = out / f"{name}.nc"
    start = time.perf_counter()
    try:
        ds = simulate(case, output=nc, overwrite=True)
        status = "complete"
    except RunStopped as err:
        ds, status = err.dataset, str(err)
    wall = time.perf_counter() - start
    result = {"job": name, "case": str(path.relative_to(ROOT)), "overrides": over, "status": status, "wall_s": wall}
    result.update(fastest_linear(case))
    if ds is not None and ds.sizes["time"] >= 3:
        result.update(diagnostics.summary(ds))
    write_json(out / f"{name}.json", result)
    return result


def table(out: Path) -> str:
    keys = ("wavelength_over_D", "wavelength_spacing_over_D", "linear_fastest_lambda_over_D", "celerity",
            "linear_phase_speed", "saturated", "amplitude", "n_plugs", "indicator_min", "indicator_max", "flux_drift", "wall_s")
    lines = ["| job | " + " | ".join(keys) + " |", "|" + "---|" * (len(keys) + 1)]
    for name in JOBS:
        f = out / f"{name}.json"
        if not f.exists():
            continue
        r = read_json(f)
        cells = []
        for k in keys:
            v = r.get(k)
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("jobs", nargs="*")
    p.add_argument("--dir", default="plugscan")
    p.add_argument("--list", action="store_true")
    p.add_argument("--table", action="store_true")
    args = p.parse_args(argv)
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    if args.list:
        for name, (path, over) in JOBS.items():
            print(name, path.relative_to(ROOT), over)
        return
    if args.table:
        print(table(out))
        return
    for name in args.jobs:
        r = run_job(name, out)
        print(json.dumps({k: r.get(k) for k in ("job", "status", "wavelength_over_D", "celerity", "saturated", "wall_s")}))


if __name__ == "__main__":
    main()
