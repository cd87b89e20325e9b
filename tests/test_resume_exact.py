"""``granpde run --resume`` continues a run bit for bit, adaptive solvers included.

An uninterrupted run against the same run stopped at an output time (its ``t_end``, then ``--resume --set
output.t_end=...``; SIGTERM; the stall guard, mid-interval) and resumed: every variable of the file
``np.array_equal``.  What makes it exact: the resumed run's output times are the uninterrupted run's lattice
(from the file's first time, not from the resume time), the adaptive solvers' proposed next step is stored
at every output time (``solver_step``) and handed back, and granpde's euler/rk4 count their steps from the
file's first time.  A file without ``solver_step`` (before issue 17 session 10) still resumes, from the
controller's initial guess: close, not bit-identical.
"""

import dataclasses
import os
import signal

import netCDF4
import numpy as np
import pytest

from granpde import load_case
from granpde import run as runmod
from granpde.run import RunStopped, output_times, resume, simulate
from granpde.solvers import SOLVERS
from granpde.solvers import rodas4 as ros

from .conftest import CASES, slow_except

#: (case file, overrides, stop time, end time); the stop times are lattice times whose resumed lattice
#: t_stop + k interval differs in the last bit from k' interval at some later time (0.06, 0.3)
DEFAULT = ("default.toml", {"domain.points": 32, "output.interval": 0.01}, 0.01, 0.08)
PLUGS = ("plug_train.toml", {"domain.points": 32, "domain.length_over_D": 12.5, "output.interval": 0.05}, 0.25, 0.5)
OPEN = ("open_tube.toml", {"domain.points": 40, "domain.length": 0.16, "output.interval": 0.01}, 0.02, 0.1)

#: the solvers that compile a kernel variant of their own (py-pde's steppers: 2-20 s of CPU each) or are
#: slow on the default scene, in the slow set
FAST = ("euler", "rk4", "scipy-bdf", "scipy-rk45", "rodas4", "rodas5p", "etdrk4")


def _read(path):
    with netCDF4.Dataset(path) as nc:
        return {name: np.ma.filled(nc[name][:], np.nan) for name in nc.variables}


def _assert_same_file(a, b, drop_time=None):
    """Every variable of the two run files bit-identical (NaN = NaN: ``solver_step`` before the first step);
    ``drop_time``: a time stored in ``b`` only (the stall guard's state), left out."""
    A, B = _read(a), _read(b)
    assert set(A) == set(B)
    if drop_time is not None:
        keep = B["time"] != drop_time
        assert (~keep).sum() == 1
        B = {k: (v[keep] if k != "z" else v) for k, v in B.items()}
    for name in A:
        assert A[name].shape == B[name].shape, name
        assert np.array_equal(A[name], B[name], equal_nan=True), (name, np.nanmax(np.abs(A[name] - B[name])))


def _case(spec, solver, t_end, **extra):
    path, over, _, _ = spec
    return load_case(CASES / path, {**over, "solver.name": solver, "output.t_end": t_end, **extra})


def _stopped_and_resumed(tmp_path, spec, solver):
    """(uninterrupted file, file stopped at its t_end and resumed to the later one)."""
    _, _, t_stop, t_end = spec
    a, b = tmp_path / "a.nc", tmp_path / "b.nc"
    simulate(_case(spec, solver, t_end), output=a, dataset=False)
    simulate(_case(spec, solver, t_stop), output=b, dataset=False)
    resume(b, t_end=t_end, dataset=False)
    return a, b


@pytest.mark.parametrize("solver", slow_except(list(SOLVERS), FAST))
def test_every_solver_resumes_bit_identically_on_the_default_scene(tmp_path, solver):
    a, b = _stopped_and_resumed(tmp_path, DEFAULT, solver)
    _assert_same_file(a, b)
    with netCDF4.Dataset(b) as nc:
        assert "continued to t_end" in nc.history
        # the adaptive solvers that carry a step over output intervals store it; the others nothing
        assert ("solver_step" in nc.variables) == SOLVERS[solver].carries_step


@pytest.fixture(params=["compiled loop", "python loop", "python step"])
def rosenbrock_loop(request, monkeypatch):
    """rodas4/rodas5p with the loop that the configuration selects (the plug train: the compiled one), or
    forced to the Python loop (with the compiled try; or the Python step too)."""
    if request.param != "compiled loop":
        init = ros.RosenbrockSolver.__init__

        def python_loop(self, *args, **kwargs):
            init(self, *args, **kwargs)
            self.compiled_loop = False
            self.compiled = request.param == "python loop"

        monkeypatch.setattr(ros.RosenbrockSolver, "__init__", python_loop)
    made = []
    make = ros.RosenbrockSolver.make_stepper

    def recorded(self, state, dt=None):
        made.append(self)
        return make(self, state, dt)

    monkeypatch.setattr(ros.RosenbrockSolver, "make_stepper", recorded)
    return request.param, made


@pytest.mark.parametrize("solver", ["rodas4", "rodas5p"])
def test_rosenbrock_resumes_bit_identically_on_the_plug_train(tmp_path, solver, rosenbrock_loop):
    loop, made = rosenbrock_loop
    a, b = _stopped_and_resumed(tmp_path, PLUGS, solver)
    _assert_same_file(a, b)
    assert len(made) == 3 and all(s.info["compiled_loop"] == (loop == "compiled loop") for s in made)
    assert all(s.info["compiled_step"] == (loop != "python step") for s in made)
    # the resumed solver started from the step stored at the resume time
    with netCDF4.Dataset(b) as nc:
        times, steps = np.asarray(nc["time"][:]), np.ma.filled(nc["solver_step"][:], np.nan)
    assert np.isnan(steps[0]) and np.all(np.isfinite(steps[1:])) and np.all(steps[1:] > 0)
    assert made[2].first_step == steps[times == PLUGS[2]][0]


@pytest.mark.slow
def test_rodas4_resumes_bit_identically_on_the_open_tube(tmp_path):
    """The open tube: forward-difference Jacobian, the Python loop, the inlet clock in the state's columns."""
    a, b = _stopped_and_resumed(tmp_path, OPEN, "rodas4")
    _assert_same_file(a, b)


def test_a_sigterm_stop_resumes_bit_identically(tmp_path, monkeypatch):
    """rodas5p on the plug train (the compiled loop), stopped by SIGTERM after its 4th output time."""
    _, _, _, t_end = PLUGS
    a, b = tmp_path / "a.nc", tmp_path / "b.nc"
    simulate(_case(PLUGS, "rodas5p", t_end), output=a, dataset=False)
    store = runmod.StateRecorder.store

    def store_then_signal(self, t, data):
        store(self, t, data)
        if len(self.times) == 4:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(runmod.StateRecorder, "store", store_then_signal)
    with pytest.raises(RunStopped) as err:
        simulate(_case(PLUGS, "rodas5p", t_end), output=b, dataset=False)
    monkeypatch.undo()
    assert err.value.status == "interrupted"
    with netCDF4.Dataset(err.value.path) as nc:
        assert len(nc["time"]) == 4
    resume(b, dataset=False)
    _assert_same_file(a, b)


def test_a_run_the_stall_guard_stopped_mid_interval_resumes_bit_identically(tmp_path):
    """The guard fires inside rodas5p's compiled loop, between two steps: the state, the time and the proposed
    step there are stored; resumed under no guard, the output times are the uninterrupted run's, each
    bit-identical (the stopped state is one time more)."""
    _, _, _, t_end = PLUGS
    a, b = tmp_path / "a.nc", tmp_path / "b.nc"
    simulate(_case(PLUGS, "rodas5p", t_end), output=a, dataset=False)
    with pytest.raises(RunStopped) as err:
        simulate(_case(PLUGS, "rodas5p", t_end, **{"solver.stall_rate": 1e6, "solver.stall_window": 1e-4}),
                 output=b, dataset=False)
    assert err.value.status == "stopped" and "stalled" in str(err.value)
    with netCDF4.Dataset(b) as nc:
        t_stop = float(nc["time"][-1])
        assert 0.0 < t_stop < PLUGS[1]["output.interval"]  # inside the first interval
        assert np.isfinite(nc["solver_step"][-1])
    resume(b, stall={"stall_rate": 0.0}, dataset=False)
    _assert_same_file(a, b, drop_time=t_stop)


def test_a_file_without_the_step_still_resumes(tmp_path, monkeypatch):
    """A run file written before ``solver_step`` existed: the resume starts from the controller's initial
    guess (as before: within the tolerances, not bit-identical) and stores the step from then on."""
    _, _, t_stop, t_end = PLUGS
    a, b = tmp_path / "a.nc", tmp_path / "b.nc"
    simulate(_case(PLUGS, "rodas5p", t_end), output=a, dataset=False)
    old = dataclasses.replace(SOLVERS["rodas5p"], carries_step=False)
    monkeypatch.setitem(SOLVERS, "rodas5p", old)
    simulate(_case(PLUGS, "rodas5p", t_stop), output=b, dataset=False)
    monkeypatch.undo()
    with netCDF4.Dataset(b) as nc:
        assert "solver_step" not in nc.variables
    resume(b, t_end=t_end, dataset=False)
    A, B = _read(a), _read(b)
    assert np.array_equal(A["time"], B["time"])
    i = int(np.flatnonzero(B["time"] == t_stop)[0])
    assert np.isnan(B["solver_step"][: i + 1]).all() and np.isfinite(B["solver_step"][i + 1 :]).all()
    for name in ("p", "v", "c"):
        assert np.array_equal(A[name][: i + 1], B[name][: i + 1])
        np.testing.assert_allclose(B[name], A[name], rtol=0, atol=1e-5 * np.abs(A[name]).max())
    assert not np.array_equal(A["c"], B["c"])  # the step sequence restarted: what the stored step avoids
    # the resumed file has the step from then on: resumed again part-way, it continues the first resume exactly
    c = tmp_path / "c.nc"
    monkeypatch.setitem(SOLVERS, "rodas5p", old)
    simulate(_case(PLUGS, "rodas5p", t_stop), output=c, dataset=False)
    monkeypatch.undo()
    resume(c, t_end=0.4, dataset=False)
    resume(c, t_end=t_end, dataset=False)
    _assert_same_file(b, c)


def test_the_resumed_output_times_are_the_uninterrupted_runs():
    for interval, t_end in ((0.002, 0.02), (0.05, 2.0), (0.2, 60.0), (0.01, 0.1), (0.015625, 3.0)):
        full = output_times(0.0, t_end, interval)
        for k in range(len(full) - 1):
            np.testing.assert_array_equal(output_times(0.0, t_end, interval, after=full[k]), full[k + 1 :])
            # a time a few ulps or py-pde's dt_min past the lattice counts as reached
            np.testing.assert_array_equal(output_times(0.0, t_end, interval, after=full[k] + 1e-10), full[k + 1 :])
        # a stop between two lattice times (the stall guard): the lattice goes on from the next one
        np.testing.assert_array_equal(output_times(0.0, t_end, interval, after=0.5 * interval), full[1:])


def test_a_run_stopped_at_a_t_end_off_the_lattice_resumes_bit_identically(tmp_path):
    """output.t_end = 0.35 with interval 0.05: the lattice time there is 7 * 0.05 = 0.35000000000000003, which
    the run to 0.5 stores; the run to 0.35 ends there too (not at 0.35), so the resume continues the same state."""
    a, b = _stopped_and_resumed(tmp_path, (*PLUGS[:2], 0.35, PLUGS[3]), "rodas5p")
    _assert_same_file(a, b)
    with netCDF4.Dataset(a) as nc:
        assert 0.35 not in np.asarray(nc["time"][:]) and 7 * 0.05 in np.asarray(nc["time"][:])


def test_the_cli_resume_with_a_later_t_end_is_bit_identical(tmp_path, granpde_inproc):
    """``granpde run CASE --set output.t_end=0.25``, then ``granpde run --resume --set output.t_end=0.5``."""
    path, over, t_stop, t_end = PLUGS
    a, b = tmp_path / "a.nc", tmp_path / "b.nc"
    simulate(_case(PLUGS, "rodas5p", t_end), output=a, dataset=False)
    sets = [arg for key, value in {**over, "output.t_end": t_stop}.items() for arg in ("--set", f"{key}={value}")]
    r = granpde_inproc("run", CASES / path, "-o", b, "-q", *sets)
    assert r.returncode == 0, r.stderr
    r = granpde_inproc("run", "--resume", b, "-q", "--set", f"output.t_end={t_end}")
    assert r.returncode == 0, r.stderr
    _assert_same_file(a, b)


@pytest.mark.slow
def test_a_threaded_rosenbrock_run_resumes_bit_identically(tmp_path):
    """solver.threads = 2 (the banded system in two parts, the parallel kernels; 128 cells): a rerun and a
    resumed run are the first run to the bit (the parallel loops give each entry the same additions in the
    same order, templates/rodas4.py, granpde/solvers/banded.py)."""
    spec = ("plug_train.toml", {"domain.points": 128, "domain.length_over_D": 50, "output.interval": 0.05,
                                "solver.threads": 2}, 0.25, 0.5)
    a, b = _stopped_and_resumed(tmp_path, spec, "rodas5p")
    _assert_same_file(a, b)
    again = tmp_path / "again.nc"
    simulate(_case(spec, "rodas5p", spec[3]), output=again, dataset=False)
    _assert_same_file(a, again)


@pytest.mark.parametrize("solver", slow_except(["pypde-rk45", "rodas5p", "scipy-rk45"], ("rodas5p", "scipy-rk45")))
def test_an_interval_shorter_than_half_the_step_resumes_without_a_repeated_time(tmp_path, solver):
    """py-pde's first call fires an interrupt up to half its step early: with 4e-4 s intervals (py-pde's adaptive
    steppers start at 1e-3 s) a resumed run stored its resume time twice and lost the next output time."""
    spec = ("default.toml", {"domain.points": 32, "output.interval": 4e-4}, 3 * 4e-4, 10 * 4e-4)
    a, b = _stopped_and_resumed(tmp_path, spec, solver)
    with netCDF4.Dataset(b) as nc:
        assert np.all(np.diff(nc["time"][:]) > 0)
    _assert_same_file(a, b)
