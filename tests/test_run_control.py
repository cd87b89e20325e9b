"""Run control: signals during compiled loops, resume safety, pre-flight refusals, progress."""

import io
import json
import os
import pty
import select
import signal
import subprocess
import sys
import time

import netCDF4
import numpy as np
import pytest

from granpde import load_case
from granpde.parameters import CaseError
from granpde.run import Progress, RunStopped, find_run, resume, simulate
from granpde.solvers import control

from .conftest import CASES

SMALL = {"domain.points": 64, "output.t_end": 0.02, "output.interval": 0.002}
GRANPDE = [sys.executable, "-m", "granpde"]


# ------------------------------------------------------------------ the control
class FakeClock:
    """perf_counter for control.chunks: each step of work costs `cost` s."""

    def __init__(self, cost):
        self.t, self.cost = 0.0, cost

    def __call__(self):
        return self.t

    def work(self, steps):
        self.t += steps * self.cost


def test_chunks_cover_the_steps_and_grow_to_the_wall_time_target(monkeypatch):
    clock = FakeClock(cost=1e-4)
    monkeypatch.setattr(control.time, "perf_counter", clock)
    ctl = control.RunControl(chunk_seconds=0.2)
    sizes = []
    for k in ctl.chunks(100_000):
        clock.work(k)
        sizes.append(k)
    assert sum(sizes) == 100_000
    assert sizes[0] == 1  # the first one may include compilation
    assert all(b <= control.CHUNK_GROWTH * a for a, b in zip(sizes, sizes[1:]))
    assert max(sizes) == 2000  # 0.2 s / 1e-4 s per step
    assert all(s * clock.cost <= 0.2 + 1e-12 for s in sizes)


def test_chunks_shrink_when_steps_get_slower(monkeypatch):
    clock = FakeClock(cost=1e-4)
    monkeypatch.setattr(control.time, "perf_counter", clock)
    ctl = control.RunControl(chunk_seconds=0.2)
    sizes = []
    for k in ctl.chunks(50_000):
        clock.work(k)
        sizes.append(k)
        if sum(sizes) > 20_000:
            clock.cost = 1e-2  # e.g. the machine got loaded
    assert sizes[-1] <= 20  # 0.2 s / 1e-2 s


def test_poll_raises_once_a_stop_is_requested():
    seen = []
    ctl = control.RunControl(progress=seen.append)
    with control.active(ctl):
        control.poll(0.5)
        ctl.request_stop("SIGTERM")
        ctl.request_stop("SIGINT")  # the first request is the one reported
        with pytest.raises(control.Interrupted, match="interrupted by SIGTERM at t = 1 s") as err:
            control.poll(1.0)
    assert err.value.signal == "SIGTERM"
    assert control.current() is not ctl  # idle again outside the block
    control.current().request_stop("SIGINT")
    control.poll(2.0)  # the idle control never stops
    assert list(control.current().chunks(7)) == [7]  # and does not chunk


@pytest.mark.parametrize("solver", ["rk4", "etdrk4"])
def test_chunking_does_not_change_the_result(solver):
    """Chunks of one step (a 0 s wall-time target) against one call per output interval: bit-identical."""
    from granpde.model import GranularFlowPDE
    from granpde.solvers import make_solver

    case = load_case(CASES / "default.toml", {**SMALL, "solver.name": solver})
    model = GranularFlowPDE(case)
    data = model.initial_data()
    results = []
    for ctl in (control.current(), control.RunControl(chunk_seconds=0.0)):
        solver_obj, dt = make_solver(model, case, data)
        state = model.state_from_data(data)
        stepper = solver_obj.make_stepper(state, dt)
        with control.active(ctl):
            stepper(state, 0.0, case.output.interval)
        results.append((solver_obj.info["steps"], state.data.copy()))
    (steps_a, a), (steps_b, b) = results
    assert steps_a == steps_b > 1
    np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------- signals
def _wait_for_file(path, proc, settle: float, timeout=300):
    """Until the run file exists (the run is stepping), then `settle` s more.

    The file cannot be read while the run holds it open for writing (HDF5's
    file lock), so its content is checked after the run ended.
    """
    deadline = time.monotonic() + timeout
    while not path.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    if not path.exists() or proc.poll() is not None:
        proc.kill()  # leave no run behind
        raise AssertionError(f"{path} did not appear ({proc.communicate()[1]!r})")
    time.sleep(settle)


def _wait_for_stepping_on_disk(path, proc, timeout=300):
    """Until the run (started without -q, stderr a text pipe) reports its progress, so that it is
    stepping, then 3 io.FLUSH_SECONDS more: the writer writes and syncs its buffered output times
    at the first output time after FLUSH_SECONDS of wall time.  (The file's size is no sign: HDF5
    writes raw chunks before the sync that records them.)"""
    from granpde.io import FLUSH_SECONDS

    deadline = time.monotonic() + timeout
    for line in proc.stderr:
        if line.startswith("granpde: t = ") or time.monotonic() > deadline:
            break
    time.sleep(3 * FLUSH_SECONDS)
    if proc.poll() is not None or not path.exists():
        proc.kill()
        raise AssertionError(f"{path}: the run ended or wrote no file before the kill ({proc.communicate()[1]!r})")


@pytest.mark.slow
def test_sigterm_during_a_long_compiled_interval_on_a_large_grid(tmp_path):
    """4096 points, rk4: one output interval is ~10^4 compiled steps; SIGTERM still stops the run promptly."""
    out = tmp_path / "big.nc"
    part = tmp_path / "big.nc.part"
    proc = subprocess.Popen(GRANPDE + ["run", str(CASES / "default.toml"), "-o", str(out), "-q",
                                       "--set", "domain.points=4096", "--set", "output.t_end=1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_file(part, proc, settle=2.0)  # inside the first interval's compiled steps
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)  # before the fix: ~20 s, then a segfault
    assert proc.returncode == 143, err
    assert "interrupted by SIGTERM" in err and "Traceback" not in err and "SystemError" not in err
    assert not out.exists()
    with netCDF4.Dataset(part) as nc:
        assert nc.status == "interrupted" and nc.stop_reason == "interrupted by SIGTERM"
        assert len(nc.dimensions["time"]) >= 1 and np.isfinite(nc["v"][:]).all()


def _pty_run(argv, after: bytes, delay: float, timeout=300):
    """Run argv in a pseudo-terminal, type Ctrl-C `delay` s after `after` appears; (exit status, output)."""
    pid, fd = pty.fork()
    if pid == 0:  # the child: the pty is its controlling terminal, its group the foreground one
        # a terminal's shell gives its job the default SIGINT; this test's runner may have
        # inherited it ignored (a background job), which the run would then rightly keep
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.execvp(argv[0], argv)
    buf, pressed, deadline = b"", None, time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            r, _, _ = select.select([fd], [], [], 0.05)
            if r:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    break
                if not data:
                    break
                buf += data
            if pressed is None and after in buf:
                pressed = time.monotonic() + delay
            if pressed is not None and time.monotonic() >= pressed:
                os.write(fd, b"\x03")
                pressed = float("inf")
    finally:
        os.close(fd)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status), buf.decode(errors="replace")


@pytest.mark.slow
def test_ctrl_c_in_a_terminal(tmp_path):
    out = tmp_path / "tty.nc"
    code, text = _pty_run(GRANPDE + ["run", str(CASES / "default.toml"), "-o", str(out),
                                     "--set", "output.t_end=20"], after=b"t = ", delay=1.0)
    assert code == 130, text
    assert "interrupted by SIGINT" in text and "Traceback" not in text
    assert "granpde run --resume" in text  # the message says how to continue
    with netCDF4.Dataset(tmp_path / "tty.nc.part") as nc:
        assert nc.status == "interrupted"


@pytest.mark.slow
def test_ignored_sigint_stays_ignored(tmp_path):
    """A background job of a non-interactive shell starts with SIGINT ignored: the run keeps it so."""
    code = ("import signal, os, granpde\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "from granpde.run import SignalGuard\n"
            "from granpde.solvers import control\n"
            "ctl = control.RunControl()\n"
            "with SignalGuard(ctl):\n"
            "    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN\n"
            "    os.kill(os.getpid(), signal.SIGINT)\n"
            "    assert ctl.stop is None\n"
            "    assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL\n"
            "print('ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


# -------------------------------------------------------------------- resume
def _interrupted_run(tmp_path, overrides=None, frames=4):
    """A run stopped by SIGTERM after `frames` output times (in-process); returns (final path, reference)."""
    from granpde import run as runmod

    case = load_case(CASES / "default.toml", {**SMALL, **(overrides or {})})
    out = tmp_path / "run.nc"
    store = runmod.StateRecorder.store

    def store_then_signal(self, t, data):
        store(self, t, data)
        if len(self.times) == frames:
            os.kill(os.getpid(), signal.SIGTERM)

    runmod.StateRecorder.store = store_then_signal
    try:
        with pytest.raises(RunStopped) as err:
            simulate(case, output=out)
    finally:
        runmod.StateRecorder.store = store
    assert err.value.status == "interrupted" and err.value.signal == "SIGTERM"
    assert err.value.path == tmp_path / "run.nc.part"
    return out, case


def test_find_run_names(tmp_path):
    out = tmp_path / "r.nc"
    part = tmp_path / "r.nc.part"
    with pytest.raises(CaseError, match="no such run file"):
        find_run(out)
    part.write_bytes(b"x")
    assert find_run(out) == (part, out)
    assert find_run(part) == (part, out)
    out.write_bytes(b"y")
    with pytest.raises(CaseError, match="both"):
        find_run(out)


@pytest.mark.slow
def test_failed_resume_leaves_the_file_byte_identical(tmp_path, granpde_cli):
    out, case = _interrupted_run(tmp_path)
    part = tmp_path / "run.nc.part"
    before = part.read_bytes()
    refusals = [
        (["--set", "domain.points=128"], "domain.points: cannot be changed on --resume"),
        (["--set", "output.t_end=0.001"], "output.t_end: must exceed the last stored time"),
        (["--set", "output.t_end=1e9"], "solver.max_steps"),  # refused by the pre-flight check
    ]
    for extra, message in refusals:
        r = granpde_cli("run", "--resume", out, *extra)
        assert r.returncode == 2 and message in r.stderr, r.stderr
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
        assert part.read_bytes() == before and not out.exists()
    with netCDF4.Dataset(part, "a") as nc:  # a state the step cannot continue: refused before opening
        nc.solver_dt = 1.0
    before = part.read_bytes()
    r = granpde_cli("run", "--resume", part)
    assert r.returncode == 2 and "solver.dt" in r.stderr and "stability limit" in r.stderr, r.stderr
    assert part.read_bytes() == before and not out.exists()
    assert not (tmp_path / "run.nc.part.part").exists()


@pytest.mark.slow
def test_resume_of_a_complete_run_is_refused_unless_continued(tmp_path, granpde_cli):
    out = tmp_path / "done.nc"
    short = {**SMALL, "output.t_end": 0.01}
    simulate(load_case(CASES / "default.toml", short), output=out)
    before = out.read_bytes()
    r = granpde_cli("run", "--resume", out)
    assert r.returncode == 2 and "already complete" in r.stderr and "output.t_end" in r.stderr
    assert out.read_bytes() == before
    # continued further: the same numbers as one run to the later end, bit-identical (tests/test_resume_exact.py)
    r = granpde_cli("run", "--resume", out, "-q", "--set", "output.t_end=0.02")
    assert r.returncode == 0, r.stderr
    reference = simulate(load_case(CASES / "default.toml", SMALL))
    with netCDF4.Dataset(out) as nc:
        assert nc.status == "complete"
        assert "continued to t_end = 0.02 s" in nc.history
        assert '"t_end": 0.02' in nc.case_json
        np.testing.assert_array_equal(nc["time"][:], reference.time.values)
        np.testing.assert_array_equal(nc["v"][:], reference.v.values)


@pytest.mark.slow
def test_resume_after_sigkill_finds_the_part_file_and_ends_at_the_final_name(tmp_path, granpde_cli):
    out = tmp_path / "k.nc"
    part = tmp_path / "k.nc.part"
    # ~5 s of stepping on an idle machine (64 points, 20000 intervals of 10 ms), so that the kill
    # lands mid-run even on a fast machine (a 2 s run once finished before the kill).
    over = ["--set", "domain.points=64", "--set", "output.t_end=200.0", "--set", "output.interval=0.01"]
    proc = subprocess.Popen(GRANPDE + ["run", str(CASES / "default.toml"), "-o", str(out), *over],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # killed once it is stepping and a block of output times is on disk (a fixed wait after the file
    # appeared once killed it, on a loaded CI machine, with none written)
    _wait_for_stepping_on_disk(part, proc)
    assert proc.poll() is None, "the run ended before it could be killed: lengthen output.t_end"
    proc.kill()
    proc.communicate()
    with netCDF4.Dataset(part) as nc:
        assert nc.status == "running"  # what a killed run leaves
        assert len(nc.dimensions["time"]) >= 3
    r = granpde_cli("run", "--resume", out, "-q", timeout=900)
    assert r.returncode == 0, r.stderr
    assert out.exists() and not part.exists()
    case = load_case(CASES / "default.toml", {"domain.points": 64, "output.t_end": 200.0, "output.interval": 0.01})
    reference = simulate(case)
    with netCDF4.Dataset(out) as nc:
        assert nc.status == "complete" and "resumed at" in nc.history
        np.testing.assert_array_equal(nc["time"][:], reference.time.values)
        np.testing.assert_array_equal(nc["v"][:], reference.v.values)


def test_interrupted_run_resumes_to_the_final_name(tmp_path):
    out, case = _interrupted_run(tmp_path, frames=3)
    reference = simulate(case)
    resume(out)
    assert out.exists() and not (tmp_path / "run.nc.part").exists()
    with netCDF4.Dataset(out) as nc:
        np.testing.assert_array_equal(nc["p"][:], reference.p.values)


def test_a_continued_run_says_so_in_its_case_text_and_overrides(tmp_path):
    """--resume with a new t_end or stall guard: the file's case_text and overrides are the case now run
    (they kept the first run's t_end while case_json and the times went further)."""
    import tomllib

    out = tmp_path / "c.nc"
    simulate(load_case(CASES / "default.toml", {**SMALL, "output.t_end": 0.01}), output=out)
    resume(out, t_end=0.014)
    resume(out, t_end=0.02, stall={"stall_rate": 1e-9})
    with netCDF4.Dataset(out) as nc:
        assert float(nc["time"][-1]) == pytest.approx(0.02)
        text, listed = tomllib.loads(nc.case_text), nc.overrides
        assert text["output"]["t_end"] == 0.02 and text["solver"]["stall_rate"] == 1e-9
        assert text["domain"]["points"] == 64  # the first run's own overrides stay
        items = dict(item.split("=", 1) for item in listed.split("; "))
        assert items["output.t_end"] == "0.02" and items["solver.stall_rate"] == "1e-09"
        assert items["domain.points"] == "64" and items["output.interval"] == "0.002"
        assert json.loads(nc.case_json)["output"]["t_end"] == 0.02


def test_an_output_that_cannot_be_a_run_file_is_refused_by_name(tmp_path, monkeypatch):
    """-o naming a directory, or a place under a file: refused before any work (CaseError, exit 2), nothing
    removed; a write the file system refuses later (a read-only mount) too, instead of a traceback."""
    case = load_case(CASES / "default.toml", {**SMALL, "output.t_end": 0.004})
    (tmp_path / "d.nc").mkdir()
    with pytest.raises(CaseError, match=r"d.nc: is a directory"):
        simulate(case, output=tmp_path / "d.nc", overwrite=True)  # it was unlinked: IsADirectoryError
    assert (tmp_path / "d.nc").is_dir()
    (tmp_path / "plain").write_text("")
    with pytest.raises(CaseError, match=r"x.nc: cannot write the run file there \(.*plain is not a writable directory"):
        simulate(case, output=tmp_path / "plain" / "x.nc")
    import granpde.io

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(granpde.io.netCDF4, "Dataset", refuse)
    with pytest.raises(CaseError, match=r"y.nc: cannot write the run file \(Permission denied\)"):
        simulate(case, output=tmp_path / "y.nc")


def test_a_run_whose_state_steepened_resumes_with_its_step(tmp_path):
    """The hyperbolic scene steepens towards its blow-up: at t = 9 ms the state's own stability limit (1.85e-4 s)
    is below the step the run chose at t = 0 (2e-4 s, solver.dt unset), which the uninterrupted run keeps.  The
    resume rechecked the step against that state and refused ("solver.dt: 0.0002 s exceeds the stability limit")."""
    over = {"output.t_end": 0.009, "output.interval": 1e-3}
    out = tmp_path / "hb.nc"
    simulate(load_case(CASES / "hard" / "hyperbolic_blowup.toml", over), output=out)
    resume(out, t_end=0.0095)
    reference = simulate(load_case(CASES / "hard" / "hyperbolic_blowup.toml", {**over, "output.t_end": 0.0095}))
    with netCDF4.Dataset(out) as nc:
        assert nc.status == "complete"
        np.testing.assert_array_equal(nc["time"][:], reference.time.values)
        np.testing.assert_array_equal(nc["p"][:], reference.p.values)


def test_resume_skips_records_whose_write_was_cut_off(tmp_path):
    """A write cut off inside a flush (kill -9, a full disk) can leave times whose state rows were never written:
    resume read their fill values (finite in a masked array) as the state, ran from them and stopped "non-finite
    v", the times duplicated.  It resumes from the last complete record and writes over the rest."""
    out, case = _interrupted_run(tmp_path, frames=3)
    part = tmp_path / "run.nc.part"
    with netCDF4.Dataset(part, "a") as nc:
        n = len(nc["time"])
        nc["time"][n : n + 2] = [0.006, 0.008]  # two times, one with p only, one with nothing
        nc["p"][n, :] = 0.0
        nc.status = "running"
    resume(out)
    reference = simulate(case)
    with netCDF4.Dataset(out) as nc:
        assert nc.status == "complete"
        np.testing.assert_array_equal(nc["time"][:], reference.time.values)
        for name in ("p", "v", "pressure"):
            np.testing.assert_array_equal(np.ma.filled(nc[name][:], np.nan), reference[name].values)


def test_a_run_file_another_process_writes_is_left_alone(tmp_path):
    """A second run with --overwrite on the output of a run still going truncated its file (HDF5 opens with
    O_TRUNC before it finds the writer's lock), then failed itself: both runs lost.  Now it is refused, and so is
    --resume of it (which said "not a granpde run file"); the running run's file is untouched."""
    out, case = _interrupted_run(tmp_path, frames=3)
    part = tmp_path / "run.nc.part"
    size = part.stat().st_size
    holder = subprocess.Popen(  # another process writing it, as a run does (netCDF4 takes HDF5's exclusive lock)
        [sys.executable, "-c", "import netCDF4, sys; d = netCDF4.Dataset(sys.argv[1], 'a'); print('ready', flush=True); "
         "sys.stdin.read(); d.close()", str(part)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "ready"
        with pytest.raises(CaseError, match=r"run.nc.part: another process is writing it"):
            simulate(case, output=out, overwrite=True)
        with pytest.raises(CaseError, match=r"run.nc.part: another process is writing it"):
            resume(out)
        assert part.stat().st_size >= size and not out.exists()
    finally:
        holder.communicate("", timeout=60)
    with netCDF4.Dataset(part) as nc:
        assert nc.status == "interrupted" and len(nc["time"]) == 3
    resume(out)  # once it is free
    assert out.exists()


@pytest.mark.slow
def test_a_new_run_does_not_clobber_an_unfinished_one(tmp_path, granpde_cli):
    out, _ = _interrupted_run(tmp_path, frames=2)
    part = tmp_path / "run.nc.part"
    before = part.read_bytes()
    r = granpde_cli("run", CASES / "default.toml", "-o", out, "-q")
    assert r.returncode == 2 and "unfinished run" in r.stderr and "--resume" in r.stderr
    assert part.read_bytes() == before


# ---------------------------------------------------------------- pre-flight
@pytest.mark.parametrize("over,key", [
    ({"solver.max_steps": 10.0}, "solver.max_steps"),
    ({"solver.max_memory": 1e-9}, "domain.points"),
])
def test_preflight_refuses_before_the_file(tmp_path, over, key):
    case = load_case(CASES / "default.toml", {**SMALL, **over})
    with pytest.raises(CaseError, match=f"^{key}: .*--force"):
        simulate(case, output=tmp_path / "p.nc")
    assert not list(tmp_path.iterdir())
    assert simulate(case, force=True).sizes["time"] == 11


@pytest.mark.slow
@pytest.mark.parametrize("sets,key", [
    (["physics.grain_diameter=0.1"], "physics.grain_diameter"),
    (["physics.compactness=0.7"], "physics.compactness"),  # paper model, max_compactness 0.64
    (["domain.points=100000000000"], "domain.points"),
    (["domain.points=4096", "output.t_end=100"], "solver.max_steps"),
    (["solver.max_memory=1e-9"], "domain.points"),
])
def test_preflight_refusals_exit_2_with_one_line_and_no_file(granpde_cli, tmp_path, sets, key):
    args = sum((["--set", s] for s in sets), [])
    r = granpde_cli("run", CASES / "default.toml", "-o", tmp_path / "x.nc", *args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"granpde: error: {key}:"), r.stderr
    assert not list(tmp_path.glob("x.nc*"))


@pytest.mark.slow
def test_force_runs_past_the_step_limit(tmp_path, granpde_cli):
    args = ["--set", "domain.points=32", "--set", "output.t_end=0.004", "--set", "output.interval=0.002",
            "--set", "solver.max_steps=1"]
    r = granpde_cli("run", CASES / "default.toml", "-o", tmp_path / "f.nc", "-q", *args)
    assert r.returncode == 2 and "solver.max_steps" in r.stderr and "--force" in r.stderr
    r = granpde_cli("run", CASES / "default.toml", "-o", tmp_path / "f.nc", "-q", "--force", *args)
    assert r.returncode == 0, r.stderr


@pytest.mark.slow
def test_empty_case_file_is_refused_by_run(tmp_path, granpde_cli):
    case = tmp_path / "empty.toml"
    case.write_text("\n   \n")
    r = granpde_cli("run", case, "-o", tmp_path / "e.nc")
    assert r.returncode == 2 and "empty case file" in r.stderr and r.stderr.count("\n") == 1


# ------------------------------------------------------------------ progress
def test_progress_in_a_log_file_is_lines_not_carriage_returns(tmp_path):
    buf = io.StringIO()
    report = Progress(stream=buf, tty=False, every=0.0)
    case = load_case(CASES / "default.toml", {**SMALL, "output.t_end": 0.05})
    simulate(case, output=tmp_path / "log.nc", progress=report)
    text = buf.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    assert all(line.startswith("granpde: ") for line in lines)
    assert lines[0].startswith("granpde: pre-flight: ") or "compiling kernels (first run only)" in lines[0]
    assert any("rk4 steps of" in line and "MiB" in line for line in lines)
    assert lines[-1].startswith("granpde: complete: 26 stored states up to t = 0.05 s in ")


@pytest.mark.parametrize("value", ["nan", "-1", "inf"])
def test_progress_intervals_must_be_seconds(value, tmp_path, capsys):
    """--progress-every nan printed no progress line at all and a negative one a line per update (and the
    sweep's --progress-interval likewise): refused naming the option, nothing run."""
    from granpde.cli import main

    out = tmp_path / "x.nc"
    assert main(["run", str(CASES / "default.toml"), "-o", str(out), "--progress-every", value]) == 2
    assert f"--progress-every: must be a number of seconds >= 0, got {float(value)}" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "x.nc.part").exists()
    sweep = tmp_path / "s.toml"
    sweep.write_text(f"base = '{CASES / 'default.toml'}'\n[axes]\n'physics.gravity' = [9.8]\n")
    assert main(["sweep", str(sweep), "-o", str(tmp_path / "d"), "--progress-interval", value]) == 2
    assert "--progress-interval: must be a number of seconds >= 0" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_progress_line_format():
    buf = io.StringIO()
    report = Progress(0.0, 20.0, stream=buf, tty=False, every=0.0)
    report.samples = [(100.0, 0.0)]
    rate = report.rate(5.0, 110.0)
    assert rate == pytest.approx(0.5)
    assert report.line(5.0, rate) == "t = 5 s of 20 s (25.0 %), 0.5 simulated s per wall s, ETA 30 s"
    tty = Progress(0.0, 20.0, stream=io.StringIO(), tty=True)
    tty.update(1.0)
    tty.update(2.0)
    assert tty.stream.getvalue().count("\r") == 2 and "\n" not in tty.stream.getvalue()
    tty.close()
    assert tty.stream.getvalue().endswith("\n")


def test_the_end_of_run_hint_opens_the_file(tmp_path, granpde_inproc, capsys, monkeypatch):
    """The command ``granpde run`` prints to look at its file works as printed (its code run here)."""
    from .conftest import TINY_RUN

    out = tmp_path / "hint.nc"
    res = granpde_inproc("run", CASES / "default.toml", "-o", out, *TINY_RUN)
    assert res.returncode == 0, res.stderr
    command = res.stdout.split("look at it: ", 1)[1].strip()
    assert command.startswith('python -c "') and command.endswith('"')
    monkeypatch.chdir(tmp_path)
    exec(compile(command[len('python -c "') : -1], "<hint>", "exec"), {})
    shown = capsys.readouterr().out
    assert "xarray.Dataset" in shown and "pressure" in shown


# ------------------------------------------------------------------ the writer's buffer
@pytest.mark.parametrize("boundary", [False, True])
def test_the_writer_buffers_states_and_writes_every_one_at_close(tmp_path, boundary):
    from granpde.io import BOUNDARY_VARIABLES, NetCDFWriter

    rng = np.random.default_rng(3)
    z = np.linspace(0.0, 1.0, 8)
    states = [rng.standard_normal((3, 8)) for _ in range(5)]
    records = [{name: float(rng.standard_normal()) for name in BOUNDARY_VARIABLES} for _ in states]
    w = NetCDFWriter(tmp_path / "b.nc", z, ("p", "v", "c"), {}, 2.0, boundary=boundary, flush_seconds=3600.0)
    for k, u in enumerate(states):
        w.append(0.1 * k, u, records[k] if boundary else None)
    assert w.n_times == 5 and len(w.ds.dimensions["time"]) == 1  # the first on disk at once, the rest in memory
    states[0][:] = 0.0  # the writer keeps its own copy
    w.close("complete", "reached t_end")
    with netCDF4.Dataset(tmp_path / "b.nc") as nc:
        nc.set_auto_mask(False)  # (a masked entry, never written, would compare equal to anything)
        np.testing.assert_array_equal(nc["time"][:], 0.1 * np.arange(5))
        assert not np.all(nc["p"][0] == 0.0)
        for row, name in enumerate(("p", "v", "c")):
            np.testing.assert_array_equal(nc[name][1:], np.array([u[row] for u in states[1:]]))
        np.testing.assert_array_equal(nc["pressure"][1:], 2.0 * (1.0 + np.array([u[0] for u in states[1:]])))
        if boundary:
            for name in BOUNDARY_VARIABLES:
                np.testing.assert_array_equal(nc[name][:], [r[name] for r in records])


def test_the_writer_flushes_once_its_wall_time_is_up(tmp_path):
    from granpde.io import NetCDFWriter

    w = NetCDFWriter(tmp_path / "f.nc", np.arange(4.0), ("p", "v"), {}, 1.0, flush_seconds=0.0)
    for k in range(3):
        w.append(float(k), np.full((2, 4), float(k)))
        assert len(w.ds.dimensions["time"]) == k + 1  # on disk at once
    w.close("interrupted", "test")
    with netCDF4.Dataset(tmp_path / "f.nc.part") as nc:
        np.testing.assert_array_equal(nc["v"][:, 0], [0.0, 1.0, 2.0])


def test_a_flush_that_failed_part_way_is_redone_in_place(tmp_path):
    from granpde.io import NetCDFWriter

    w = NetCDFWriter(tmp_path / "r.nc", np.arange(4.0), ("p", "v"), {}, 1.0, flush_seconds=3600.0)
    for k in range(3):
        w.append(float(k), np.full((2, 4), float(k)))
    P0, w.P0 = w.P0, "not a number"  # the block's pressure fails after its times, p and v are written
    with pytest.raises(TypeError):
        w.flush()
    w.P0 = P0
    assert w.n_times == 3
    w.close("complete", "test")  # flushes the block again
    with netCDF4.Dataset(tmp_path / "r.nc") as nc:
        np.testing.assert_array_equal(nc["time"][:], [0.0, 1.0, 2.0])
        np.testing.assert_array_equal(nc["pressure"][:, 0], [1.0, 2.0, 3.0])


@pytest.mark.slow
def test_a_run_killed_before_its_second_output_time_resumes(tmp_path, granpde_cli):
    out, part = tmp_path / "e.nc", tmp_path / "e.nc.part"
    # two output intervals of 400 s of physics (~10 s of stepping each, idle; the kill comes ~2 s in):
    # killed inside the first
    over = ["--set", "domain.points=64", "--set", "output.t_end=800.0", "--set", "output.interval=400.0"]
    proc = subprocess.Popen(GRANPDE + ["run", str(CASES / "default.toml"), "-o", str(out), *over],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for_stepping_on_disk(part, proc)
    proc.kill()
    proc.communicate()
    with netCDF4.Dataset(part) as nc:
        assert nc.status == "running" and len(nc.dimensions["time"]) == 1  # the initial state only
    r = granpde_cli("run", "--resume", out, "-q", timeout=900)
    assert r.returncode == 0, r.stderr
    with netCDF4.Dataset(out) as nc:
        assert nc.status == "complete" and len(nc.dimensions["time"]) == 3


def test_simulate_without_the_dataset_writes_the_same_file(tmp_path):
    case = load_case(CASES / "default.toml", SMALL)
    ds = simulate(case, output=tmp_path / "a.nc")
    assert simulate(case, output=tmp_path / "b.nc", dataset=False) is None
    with netCDF4.Dataset(tmp_path / "b.nc") as nc:
        assert len(nc["time"]) == ds.sizes["time"]
        np.testing.assert_array_equal(nc["v"][:], ds.v.values)
        np.testing.assert_array_equal(nc["pressure"][:], ds.pressure.values)


@pytest.mark.parametrize("t_start, t_end, interval", [(0.0, 0.02, 2e-3), (0.0, 0.021, 2e-3), (0.0, 0.05, 2e-3),
                                                      (0.0133, 0.05, 2e-3), (0.0, 0.35, 0.05), (0.0, 1e-3, 2e-3),
                                                      (0.0, 60.0, 0.1)])
def test_preflight_counts_the_states_the_run_stores(t_start, t_end, interval):
    """The pre-flight line's (and memory estimate's) count of stored states is the run's own output times: it
    counted one more than stored when t_end lies on the lattice ("12 stored states", then "11 stored states")."""
    from granpde.run import output_times, stored_count

    assert stored_count(t_start, t_end, interval) == len(output_times(t_start, t_end, interval))
    if (t_start, t_end, interval) == (0.0, 0.02, 2e-3):
        assert stored_count(t_start, t_end, interval) == 11
