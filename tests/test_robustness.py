"""Nothing lost: interruption, resume, blow-up diagnosis."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

from granpde import load_case
from granpde import run as runmod
from granpde.run import RunStopped, resume, simulate

from .conftest import CASES, RUNNERS

OVR = {"domain.points": 64, "output.t_end": 0.02, "output.interval": 0.002}


@pytest.mark.parametrize("solver", ["rk4", "euler"])
def test_sigterm_then_resume_is_bit_identical(tmp_path, monkeypatch, solver):
    case = load_case(CASES / "default.toml", {**OVR, "solver.name": solver})
    reference = simulate(case)
    out = tmp_path / "run.nc"
    store = runmod.StateRecorder.store

    def store_then_signal(self, t, data):
        store(self, t, data)
        if len(self.times) == 4:
            os.kill(os.getpid(), signal.SIGTERM)  # handled by simulate(): the run stops cleanly

    monkeypatch.setattr(runmod.StateRecorder, "store", store_then_signal)
    with pytest.raises(RunStopped, match="interrupted"):
        simulate(case, output=out)
    monkeypatch.undo()
    assert not out.exists()  # an interrupted run keeps its unfinished name
    part = xr.open_dataset(out.with_name(out.name + ".part"), decode_times=False)
    assert part.attrs["status"] == "interrupted"
    assert part.sizes["time"] == 4
    np.testing.assert_array_equal(part.v.values, reference.v.values[:4])
    part.close()
    resume(out)  # finds run.nc.part
    assert not out.with_name(out.name + ".part").exists()
    full = xr.open_dataset(out, decode_times=False)
    assert full.attrs["status"] == "complete"
    assert "resumed at" in full.attrs["history"]
    np.testing.assert_allclose(full.time.values, reference.time.values, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(full.v.values, reference.v.values)  # bit-identical
    np.testing.assert_array_equal(full.p.values, reference.p.values)


@pytest.mark.parametrize("runner", RUNNERS)
def test_resume_refuses_a_complete_run(tmp_path, request, runner):
    granpde_cli = request.getfixturevalue(runner)
    out = tmp_path / "done.nc"
    simulate(load_case(CASES / "default.toml", {**OVR, "output.t_end": 0.004}), output=out)
    r = granpde_cli("run", "--resume", out)
    assert r.returncode == 2 and "already complete" in r.stderr
    r = granpde_cli("run", CASES / "default.toml", "--resume", out)
    assert r.returncode == 2 and "--resume" in r.stderr


@pytest.mark.slow  # a process of its own, signalled: ~6 s of CPU
def test_external_sigterm_leaves_a_valid_file(tmp_path):
    out = tmp_path / "long.nc"
    args = [sys.executable, "-m", "granpde", "run", str(CASES / "default.toml"), "-o", str(out), "-q",
            "--set", "domain.points=64", "--set", "output.t_end=1000.0", "--set", "output.interval=0.01"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = out.with_name(out.name + ".part")
    deadline = time.time() + 120
    while not part.exists() and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "interrupted by SIGTERM" in err and "Traceback" not in err
    ds = xr.open_dataset(part, decode_times=False)
    assert ds.attrs["status"] == "interrupted"
    assert ds.attrs["t_final"] < 1000.0
    assert np.all(np.diff(ds.time.values) > 0)
    assert np.isfinite(ds.v.values).all()


def test_blow_up_stops_with_diagnosis_and_keeps_the_last_good_state(tmp_path, granpde_cli):
    """Hyperbolic limit (no Darcy diffusion), large amplitude: a shock drives P below 0."""
    out = tmp_path / "blow.nc"
    r = granpde_cli("run", CASES / "default.toml", "-o", out, "-q",
                    "--set", "terms.pressure_diffusion=false", "--set", "domain.points=64",
                    "--set", 'initial.modes=[{field="p", n=1, amplitude=0.6}, {field="v", n=1, amplitude=3.0}]',
                    "--set", "output.t_end=0.2", "--set", "output.interval=0.005")
    assert r.returncode == 1
    assert "pressure P" in r.stderr and "<= 0 at t =" in r.stderr and "z =" in r.stderr
    ds = xr.open_dataset(out, decode_times=False)
    assert ds.attrs["status"] == "stopped"
    assert "pressure P" in ds.attrs["stop_reason"]
    last = ds.isel(time=-1)
    assert np.isfinite(last.p).all() and (last.pressure > 0).all()
    t_bad = float(ds.attrs["stop_reason"].split("t = ")[1].split(" s")[0])
    assert 0 < t_bad - float(last.time) < 2 * ds.attrs["solver_dt"]  # one step before the problem


# rk4 and etdrk4 need ~4000 small steps to reach c_max (tens of seconds): slow set
@pytest.mark.parametrize("solver", [pytest.param("rk4", marks=pytest.mark.slow), pytest.param("etdrk4", marks=pytest.mark.slow),
                                    pytest.param("rodas4", marks=pytest.mark.slow)])
def test_compactness_past_c_max_stops_the_run(solver):
    """No granular pressure to hold the packing, c_max just above c_0: the first overshoot stops the run."""
    case = load_case(CASES / "plug_train.toml", {
        "domain.points": 64, "physics.max_compactness": 0.60003, "physics.granular_pressure": 0.0, "solver.name": solver,
        "initial.noise_amplitude": 0.0, "initial.modes": [{"field": "v", "n": 2, "amplitude": 0.1}],
        "output.t_end": 0.05, "output.interval": 0.01})
    with pytest.raises(RunStopped) as err:
        simulate(case)
    msg = str(err.value)
    assert "outside [0, c_max = 0.60003)" in msg and "t =" in msg and "z =" in msg
    ds = err.value.dataset
    assert ds.sizes["time"] >= 2  # it ran for a while: the overshoot happened during the run
    last = ds.c.values[-1]
    assert last.max() < 0.60003 and last.min() >= 0
