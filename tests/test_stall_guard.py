"""The stall guard (solver.stall_rate, solver.stall_window): a run that simulates too little per CPU second stops
with status "stopped", its last state kept and the reason naming the rate, the time and the sharpest front; a
resume under another guard (or none) goes on from there."""

import netCDF4
import numpy as np
import pytest

from granpde import load_case
from granpde.parameters import CaseError
from granpde.run import RunStopped, resume, simulate
from granpde.solvers import control
from granpde.solvers.checks import front_summary

from .conftest import CASES


class CPU:
    """A process_time the test advances by hand."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _advance(ctl, cpu, t, dcpu, dt, n):
    """n polls, each after dcpu of CPU and dt of simulated time; returns t."""
    for _ in range(n):
        cpu.now += dcpu
        t += dt
        ctl.poll(t)
    return t


def test_the_guard_fires_one_window_after_the_rate_fell_and_not_before():
    cpu = CPU()
    ctl = control.RunControl(stall_rate=0.1, stall_window=10.0, clock=cpu)
    ctl.poll(0.0)
    # 0.2 simulated s per CPU s for 100 CPU s: above the guard's 0.1, never fires
    t = _advance(ctl, cpu, 0.0, 0.5, 0.1, 200)
    assert t == pytest.approx(20.0)
    # the rate falls to 0.01 s per CPU s (0.1 * 10 = 1 s needed per window): a window reaching back before the
    # fall still holds enough progress, so the guard fires only once the window's gain drops below 1 s
    fired_at = None
    for k in range(1, 100):
        cpu.now += 0.5
        t += 0.005
        try:
            ctl.poll(t)
        except control.Stalled as err:
            fired_at = k * 0.5
            assert err.advanced < 0.1 * err.span and err.span >= 10.0 and err.t == pytest.approx(t)
            assert err.rate == 0.1 and err.window == 10.0
            assert "solver.stall_rate = 0.1" in str(err) and f"at t = {t:.6g} s" in str(err)
            break
    assert fired_at is not None
    # the window's gain: 0.1 s per 0.5 CPU s before the fall, 0.005 after; below 1 s once fewer than
    # (1 - 20 * 0.005) / (0.1 - 0.005) = 9.47 of the window's 20 samples are from before: after 11 slow polls,
    # at most one sample of slack (samples are kept every window / 32 of CPU)
    assert 5.0 <= fired_at <= 6.5


def test_no_guard_without_a_rate_and_no_verdict_before_a_whole_window():
    cpu = CPU()
    off = control.RunControl(clock=cpu)  # stall_rate 0: off
    _advance(off, cpu, 0.0, 100.0, 0.0, 10)
    on = control.RunControl(stall_rate=1.0, stall_window=10.0, clock=cpu)
    on.poll(0.0)
    _advance(on, cpu, 0.0, 0.1, 0.0, 99)  # 9.9 CPU s without progress: not yet a whole window
    with pytest.raises(control.Stalled):
        _advance(on, cpu, 0.0, 0.1, 0.0, 2)


def test_front_summary_names_the_largest_one_cell_jump():
    case = load_case(CASES / "plug_train.toml", {"domain.points": 64})
    from granpde.model import GranularFlowPDE

    model = GranularFlowPDE(case)
    u = model.initial_data()
    u[2, :] = 0.6
    u[2, 40:] = 0.63  # one front, 0.03 high, between cells 39 and 40
    u[2, 50:] = 0.62
    text = front_summary(model, u)
    assert text == (f"c jumps 0.03 between z = {model.z[39]:.6g} and {model.z[40]:.6g} m, 100% of its range "
                    "over the tube")


def _stalled_run(tmp_path, window):
    """The shipped plug train (64 cells) under a guard no run can meet: 1e6 simulated s per CPU s."""
    case = load_case(CASES / "plug_train.toml", {"domain.points": 64, "output.t_end": 20.0, "output.interval": 20.0,
                                                "solver.stall_rate": 1e6, "solver.stall_window": window})
    out = tmp_path / "s.nc"
    with pytest.raises(RunStopped) as err:
        simulate(case, output=out)
    return case, out, err.value


def test_a_stalled_rosenbrock_run_stops_in_its_stepper_and_keeps_the_state_reached(tmp_path):
    """One output interval of 20 s: the guard fires inside rodas5p's step loop (its poll between chunks), which
    hands over the state it reached, the step size and the sharpest front."""
    case, out, err = _stalled_run(tmp_path, 1e-4)
    assert err.status == "stopped" and err.path == out and out.exists()
    msg = str(err)
    assert msg.startswith("run stopped: rodas5p: stalled: the run advanced ")
    assert "last step size " in msg and "the sharpest front: c jumps " in msg and "max c = " in msg
    with netCDF4.Dataset(out) as nc:
        assert nc.status == "stopped" and nc.stop_reason.startswith("rodas5p: stalled")
        times = np.asarray(nc["time"][:])
        assert times[0] == 0.0 and 0.0 < times[-1] < 20.0  # the state reached, stored
        assert f"at t = {times[-1]:.6g} s" in nc.stop_reason
        assert np.isfinite(nc["c"][:]).all()
    # a resume under no guard goes on from that state to t_end
    resume(out, stall={"stall_rate": 0.0})
    with netCDF4.Dataset(out) as nc:
        assert nc.status == "complete" and float(nc["time"][-1]) == pytest.approx(20.0)
        assert "solver.stall_rate = 0.0" in nc.history and '"stall_rate": 0.0' in nc.case_json


def test_resume_checks_the_guards_values(tmp_path):
    case, out, err = _stalled_run(tmp_path, 1e-4)
    before = out.read_bytes()
    with pytest.raises(CaseError, match="solver.stall_window: must be > 0"):
        resume(out, stall={"stall_window": 0.0})
    assert out.read_bytes() == before


def test_the_cli_stops_a_stalled_run_with_exit_status_1_and_resumes_it(tmp_path, granpde_inproc):
    out = tmp_path / "c.nc"
    over = ["--set", "domain.points=64", "--set", "output.t_end=20", "--set", "output.interval=20",
            "--set", "solver.stall_rate=1e6", "--set", "solver.stall_window=1e-4"]
    r = granpde_inproc("run", CASES / "plug_train.toml", "-o", out, "-q", *over)
    assert r.returncode == 1 and "stalled: the run advanced" in r.stderr and "(status = stopped)" in r.stderr
    r = granpde_inproc("run", "--resume", out, "-q", "--set", "domain.points=32")
    assert r.returncode == 2 and "domain.points: cannot be changed on --resume" in r.stderr
    r = granpde_inproc("run", "--resume", out, "-q", "--set", "solver.stall_rate=0")
    assert r.returncode == 0, r.stderr
    with netCDF4.Dataset(out) as nc:
        assert nc.status == "complete"


def test_a_fixed_step_run_is_stopped_by_the_guard_too(tmp_path):
    """rk4 on the default scene, one long output interval: the guard fires in the fixed-step loop's poll, which
    does not hand over its state; the reason says where the last stored state is."""
    case = load_case(CASES / "default.toml", {"domain.points": 64, "output.t_end": 0.05, "output.interval": 0.05,
                                             "solver.stall_rate": 1e6, "solver.stall_window": 1e-4})
    out = tmp_path / "f.nc"
    with pytest.raises(RunStopped) as err:
        simulate(case, output=out)
    assert err.value.status == "stopped"
    with netCDF4.Dataset(out) as nc:
        assert nc.status == "stopped" and nc.stop_reason.startswith("stalled: the run advanced ")
        assert nc.stop_reason.endswith("(the last stored state is at t = 0 s)") and len(nc["time"]) == 1


def test_a_solver_polled_only_at_output_times_is_stopped_by_the_recorder_with_the_state_it_stored(tmp_path):
    """scipy's RK45 has its own loop: the guard is judged when a state is stored, and the reason names that
    state's sharpest front (v's, in the paper's family)."""
    case = load_case(CASES / "default.toml", {"domain.points": 64, "output.t_end": 0.01, "output.interval": 0.001,
                                             "solver.name": "scipy-rk45", "solver.stall_rate": 1e6,
                                             "solver.stall_window": 1e-4})
    out = tmp_path / "r.nc"
    with pytest.raises(RunStopped) as err:
        simulate(case, output=out)
    assert err.value.status == "stopped"
    with netCDF4.Dataset(out) as nc:
        assert nc.stop_reason.startswith("stalled: the run advanced ") and "the sharpest front: v jumps " in nc.stop_reason
        t_last = float(nc["time"][-1])
        assert 0.0 < t_last < 0.01 and f"at t = {t_last:.6g} s" in nc.stop_reason
