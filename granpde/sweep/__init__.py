"""Parameter sweeps on dask.distributed (``granpde sweep``, docs/sweeps.md).

The Python API::

    from granpde.sweep import load_sweep, run_sweep, linear_sweep
    spec = load_sweep("cases/sweeps/table1.toml")     # validated; CaseError names the key
    res = run_sweep(spec, "table1_sweep")             # LocalCluster; or scheduler="tcp://127.0.0.1:8786"
    res.dataset["wavelength_over_D"]                  # also in table1_sweep/sweep.nc
    lin = linear_sweep(spec)                          # linear theory only, no compile

Modules: :mod:`.spec` (sweep files, points, run ids), :mod:`.engine` (dask
execution, run records, resume), :mod:`.results` (the Dataset),
:mod:`.linear_mode` (``--linear``).
"""

from .engine import DONE, SweepRun, open_client, read_records, run_sweep, run_task
from .linear_mode import linear_point, linear_sweep
from .results import DIAGNOSTICS, LINEAR_DIAGNOSTICS, open_sweep, sweep_dataset, write_dataset
from .spec import Dimension, Point, SweepSpec, load_sweep, parse_sweep, run_hash

__all__ = [
    "load_sweep", "parse_sweep", "SweepSpec", "Dimension", "Point", "run_hash",
    "run_sweep", "run_task", "open_client", "read_records", "SweepRun", "DONE",
    "linear_sweep", "linear_point", "open_sweep", "sweep_dataset", "write_dataset", "DIAGNOSTICS", "LINEAR_DIAGNOSTICS",
]
