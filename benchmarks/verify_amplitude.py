"""Why granpde verify seeds triad-free groups, and how small the amplitude must be.

For ``cases/growth_check.toml`` (modes n = 1..11, both branches) prints the
largest relative error of omega_i against the semi-discrete theory:

- all modes seeded in one run, fit over the whole run (no nonlinear window):
  quadratic products of the seeded waves land on seeded wavenumbers, so the
  error grows like the amplitude;
- triad-free groups (the default), fit over the whole run and over the
  window of :func:`granpde.analysis.verify.fit_window` (the default): the first
  products that reach a seeded wavenumber are cubic.

Usage::

    python benchmarks/verify_amplitude.py
"""

from __future__ import annotations

from pathlib import Path

from granpde import load_case
from granpde.analysis.verify import measure

ROOT = Path(__file__).resolve().parents[1]


def main():
    case = load_case(ROOT / "cases" / "growth_check.toml")
    print("| amplitude | one run, whole run | triad-free groups, whole run | triad-free groups, linear window (default) |")
    print("|---|---|---|---|")
    for amp in (1e-8, 1e-7, 1e-6, 1e-5):
        single = measure(case, amplitude=amp, single_run=True, nonlinear_ratio=1.0)
        whole = measure(case, amplitude=amp, nonlinear_ratio=1.0)
        window = measure(case, amplitude=amp)
        print(
            f"| {amp:g} | {single.max_rel_error_semidiscrete:.2e} | {whole.max_rel_error_semidiscrete:.2e} "
            f"| {window.max_rel_error_semidiscrete:.2e} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
