"""Growth rate of every branch of dispersion files (thin wrapper of ``granpde plot D1.nc D2.nc ...``).

Usage::

    python postprocess/plot_dispersion.py published.nc resistive.nc -o docs/figures/dispersion.png
"""

import sys

from granpde.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["plot", *sys.argv[1:]]))
