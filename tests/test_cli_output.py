"""The command line and the netCDF it writes."""

import numpy as np
import pytest
import xarray as xr

import granpde
from granpde import load_case

from .conftest import CASES, RUNNERS

TINY = ["--set", "domain.points=32", "--set", "output.t_end=0.004", "--set", "output.interval=0.002"]


def test_run_writes_cf_netcdf_that_reopens(granpde_cli, tmp_path):
    out = tmp_path / "run.nc"
    r = granpde_cli("run", CASES / "default.toml", "-o", out, "-q", *TINY)
    assert r.returncode == 0, r.stderr
    ds = xr.open_dataset(out, decode_times=False)
    assert ds.attrs["Conventions"] == "CF-1.8"
    assert "[physics]" in ds.attrs["case_text"] and "domain.points" in ds.attrs["case_text"]
    for key in ("granpde_version", "py_pde_version", "date_created", "numpy_version", "solver_name", "solver_dt", "history"):
        assert key in ds.attrs, key
    assert ds.attrs["status"] == "complete"
    assert ds.attrs["solver_name"] == "rk4"
    assert ds["pressure"].attrs["units"] == "Pa" and ds["v"].attrs["units"] == "m s-1"
    assert ds["z"].attrs["units"] == "m" and ds["time"].attrs["units"].startswith("seconds since ")
    assert ds.sizes == {"time": 3, "z": 32}
    np.testing.assert_allclose(ds.time.values, [0, 0.002, 0.004], rtol=0, atol=1e-15)
    np.testing.assert_allclose(ds.pressure.values, ds.attrs["P0"] * (1 + ds.p.values), rtol=1e-15)
    # the same run through the Python API gives the same numbers
    case = load_case(CASES / "default.toml", {"domain.points": 32, "output.t_end": 0.004, "output.interval": 0.002})
    mem = granpde.simulate(case)
    np.testing.assert_array_equal(mem.v.values, ds.v.values)
    np.testing.assert_array_equal(mem.p.values, ds.p.values)
    assert not (tmp_path / "run.nc.part").exists()


@pytest.mark.parametrize("runner", RUNNERS)
def test_existing_output_is_not_overwritten(request, runner, tmp_path):
    granpde_cli = request.getfixturevalue(runner)
    out = tmp_path / "run.nc"
    out.write_text("precious")
    r = granpde_cli("run", CASES / "default.toml", "-o", out, "-q", *TINY)
    assert r.returncode == 2
    assert "--overwrite" in r.stderr
    assert out.read_text() == "precious"
    r = granpde_cli("run", CASES / "default.toml", "-o", out, "-q", "--overwrite", *TINY)
    assert r.returncode == 0, r.stderr
    assert xr.open_dataset(out).sizes["time"] == 3


@pytest.mark.parametrize("args,key", [
    (["--set", "physics.compactness=1.5"], "physics.compactness"),
    (["--set", "physics.nonsense=1"], "physics.nonsense"),
    (["--set", "domain.points=3"], "domain.points"),
    (["--set", "physics.tube_diameter=0"], "physics.tube_diameter"),
])
@pytest.mark.parametrize("runner", RUNNERS)
def test_bad_input_exits_2_without_traceback(request, runner, tmp_path, args, key):
    r = request.getfixturevalue(runner)("run", CASES / "default.toml", "-o", tmp_path / "x.nc", *args)
    assert r.returncode == 2
    assert key in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.nc").exists() and not (tmp_path / "x.nc.part").exists()


def test_unknown_key_in_file(granpde_cli, tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[physics]\ngrain_diameter = 1e-4\ntube_diametre = 0.01\n")
    r = granpde_cli("run", f)
    assert r.returncode == 2 and "physics.tube_diametre: unknown key" in r.stderr


@pytest.mark.parametrize("runner", RUNNERS)
def test_info_prints_derived_quantities(request, runner):
    granpde_cli = request.getfixturevalue(runner)
    r = granpde_cli("info", CASES / "default.toml", "--json")
    assert r.returncode == 0, r.stderr
    import json

    d = json.loads(r.stdout)
    assert d["v0"] == pytest.approx(0.04244, rel=1e-3)
    assert d["dt_limit_diffusion"] == pytest.approx(d["dz"] ** 2 / (2 * d["B1"]))
    # the eigenvalue-based Euler limit is the diffusion limit up to the (weak) coupling
    assert d["dt_limit_euler"] == pytest.approx(d["dt_limit_diffusion"], rel=0.02)
    assert d["body_force"] == pytest.approx(d["wall_stress_at_v0"], rel=1e-12)
    r = granpde_cli("info", "--keys")
    assert "grain_diameter" in r.stdout and r.returncode == 0
    from granpde.solvers import SOLVERS

    r = granpde_cli("info", "--solvers")
    assert r.returncode == 0 and all(name in r.stdout for name in SOLVERS)


def test_python_m_granpde_version(granpde_cli):
    r = granpde_cli("--version")
    assert r.returncode == 0 and r.stdout.strip()



def test_entry_ends_quietly_on_a_closed_pipe(monkeypatch):
    """In-process: standard output is a pipe whose reader is gone; entry() returns 141, raises nothing."""
    import os
    import sys

    from granpde.cli import EXIT_BROKEN_PIPE, entry

    r, w = os.pipe()
    os.close(r)
    out = os.fdopen(w, "w")
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.setattr(sys, "argv", ["granpde", "info", "default"])
    try:
        assert entry() == EXIT_BROKEN_PIPE == 141
    finally:
        monkeypatch.undo()
        try:
            out.close()
        except OSError:  # the buffer still holds text for the closed pipe
            pass


@pytest.mark.slow
def test_a_closed_pipe_ends_quietly(tmp_path):
    """``granpde info CASE | head`` as a user runs it: the reader is gone before the first write (no race), the command
    ends with 141 (128 + SIGPIPE) and no BrokenPipeError traceback; with the reader there, exit 0."""
    import subprocess
    import sys

    from granpde.cli import EXIT_BROKEN_PIPE

    cmd = [sys.executable, "-m", "granpde", "info", "default"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the only read end: every write of the child now fails with EPIPE
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert proc.wait(timeout=300) == EXIT_BROKEN_PIPE == 141, err
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    full = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert full.returncode == 0 and "basic grain speed v_0" in full.stdout, full.stderr


def test_the_run_command_does_not_import_xarray():
    """``granpde run`` writes its file with netCDF4: the command line and the run layer load no xarray
    (nor pandas, nor dask through it: 0.25-0.35 s of start-up; the analysis commands import it when run)."""
    import subprocess
    import sys

    code = ("import sys; import granpde.cli, granpde.run; "
            "print(sorted(m for m in ('xarray', 'pandas', 'dask') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


@pytest.mark.parametrize("before", [True, False])
@pytest.mark.parametrize("fails", [False, True])
def test_importing_the_command_line_leaves_the_garbage_collector_as_it_was(before, fails):
    """granpde.cli imports with the cyclic collector off (start-up), freezes what the imports made, then
    restores the collector as it found it, also when a sub-command's import fails (then no freeze)."""
    import subprocess
    import sys

    code = (f"import gc, sys; (gc.enable() if {before} else gc.disable())\n"
            + ("sys.modules['granpde.cli.warmup'] = None\n" if fails else "")
            + "try:\n    import granpde.cli\nexcept ImportError:\n    print('failed', end=' ')\n"
            "print(gc.isenabled(), gc.get_freeze_count() > 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == (["failed", str(before), "False"] if fails else [str(before), "True"]), out
