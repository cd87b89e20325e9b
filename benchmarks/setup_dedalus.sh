#!/usr/bin/env bash
# Optional peer for benchmarks/work_precision.py: Dedalus 3 in its own virtualenv
# (not a dependency of granpde; kept apart so that its pins cannot move the
# project's numpy/scipy).  Usage: bash benchmarks/setup_dedalus.sh [VENV]
# The benchmark finds it at $DEDALUS_PYTHON or at the default VENV below.
set -euo pipefail
VENV="${1:-${XDG_CACHE_HOME:-$HOME/.cache}/granpde/dedalus-venv}"
if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libfftw3-dev libfftw3-mpi-dev libopenmpi-dev openmpi-bin
fi
python3 -m venv "$VENV"
"$VENV/bin/pip" install --quiet --upgrade pip wheel setuptools
"$VENV/bin/pip" install --quiet cython numpy mpi4py
# Dedalus builds its extensions against the system FFTW and MPI (mpicc adds the MPI headers)
CC=mpicc FFTW_PATH=/usr "$VENV/bin/pip" install --quiet --no-build-isolation dedalus
"$VENV/bin/python" -c "import dedalus; print('dedalus', dedalus.__version__)"
echo "DEDALUS_PYTHON=$VENV/bin/python"
