"""Measured growth rates on the theory and the fits of verify reports (thin wrapper of ``granpde plot R1.nc ...``).

Usage::

    python postprocess/plot_verify.py growth.nc stable.nc -o docs/figures/verification.png
"""

import sys

from granpde.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["plot", *sys.argv[1:]]))
