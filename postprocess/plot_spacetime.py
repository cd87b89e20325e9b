"""Space-time diagram of a run (thin wrapper of ``granpde plot RUN.nc``, kept for the figures in docs/).

Usage::

    python postprocess/plot_spacetime.py RUN.nc -o docs/figures/plug_train_spacetime.png [--field c] [granpde plot options]
"""

import sys

from granpde.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["plot", *sys.argv[1:]]))
