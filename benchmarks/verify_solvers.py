"""granpde verify with every registered solver on a small growth-check scene.

Prints a Markdown table: solver, step, tolerances, wall time of the runs, and
the largest relative error of omega_i against the semi-discrete theory.  The
scene is ``cases/growth_check.toml`` on 70 points (dz = 4 D) for 0.05 s,
modes n = 1, 2, 3, 8 (two triad-free runs).  Adaptive solvers are run at
their default tolerances and at rtol = 1e-11, atol = 1e-15 (the perturbation
is 1e-6 of the state they control).

Usage::

    python benchmarks/verify_solvers.py [SOLVER ...]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from granpde import load_case
from granpde.analysis.verify import measure
from granpde.solvers import SOLVERS

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"domain.points": 70, "output.t_end": 0.05}
MODES = [1, 2, 3, 8]


def main(names):
    base = load_case(ROOT / "cases" / "growth_check.toml", SMALL)
    print("| solver | dt (s) | rtol, atol | wall time of the runs (s) | max rel. error of omega_i vs semi-discrete |")
    print("|---|---|---|---|---|")
    for name in names:
        spec = SOLVERS[name]
        settings = [{}] if spec.fixed_step else [{}, {"solver.rtol": 1e-11, "solver.atol": 1e-15}]
        for extra in settings:
            case = base.with_overrides({"solver.name": name, **extra})
            tol = "-" if spec.fixed_step else f"{case.solver.rtol:g}, {case.solver.atol:g}"
            start = time.perf_counter()
            try:
                m = measure(case, modes=MODES)
                err = f"{m.max_rel_error_semidiscrete:.2e}"
                dt = f"{m.dt:.3g}" if m.dt is not None else "adaptive"
            except Exception as exc:  # report and go on
                err, dt = f"failed: {type(exc).__name__}: {exc}", "?"
            print(f"| {name} | {dt} | {tol} | {time.perf_counter() - start:.1f} | {err} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or list(SOLVERS))
