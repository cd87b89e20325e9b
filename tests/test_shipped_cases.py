"""Every shipped case loads and runs on a tiny size (hard cases have their own tests)."""

import pytest

from granpde import load_case
from granpde.run import simulate

from .conftest import CASES

# cases/calibration holds calibration files and regime-map axes, cases/sweeps sweep files: not cases
SHIPPED = sorted(p for p in CASES.rglob("*.toml") if not {"hard", "calibration", "sweeps"} & set(p.parts))


# the ten Table 1 scenes share their kernels: one runs in the default suite, the rest in the slow set;
# open_tube_table1.toml (an open tube with the dense-limit viscosity and the free exit) compiles a kernel
# variant no other default test compiles: slow
SLOW = {"open_tube_table1.toml"}
PARAMS = [pytest.param(p, marks=pytest.mark.slow)
          if (p.parent.name == "table1" and p.name != "run01.toml") or p.name in SLOW else p
          for p in SHIPPED]


@pytest.mark.parametrize("path", PARAMS, ids=[str(p.relative_to(CASES)) for p in SHIPPED])
def test_case_runs_tiny(path):
    case = load_case(path)
    points = min(case.domain.points, 64)
    t_end = min(case.output.t_end, 2e-3)
    tiny = case.with_overrides({"domain.points": points, "output.t_end": t_end, "output.interval": t_end})
    ds = simulate(tiny)
    assert ds.attrs["status"] == "complete"
    assert ds.sizes["time"] == 2 and ds.sizes["z"] == points
    for name in ds.data_vars:
        assert bool(ds[name].notnull().all()), name
