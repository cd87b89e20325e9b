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

    python benchmarks/verify_amplitude.py [--amplitudes 1e-8,1e-7,1e-6,1e-5] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from granpde import load_case
from granpde.analysis.verify import measure
from granpde.case import parse_overrides

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--amplitudes", default="1e-8,1e-7,1e-6,1e-5", help="seeded amplitudes (default 1e-8,1e-7,1e-6,1e-5)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="overrides of the case")
    args = ap.parse_args(argv)
    case = load_case(ROOT / "cases" / "growth_check.toml", parse_overrides(args.set) or None)
    print("| amplitude | one run, whole run | triad-free groups, whole run | triad-free groups, linear window (default) |")
    print("|---|---|---|---|")
    for amp in (float(a) for a in args.amplitudes.split(",")):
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
