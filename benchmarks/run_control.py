"""Run control under real signals: Ctrl-C in a pty, SIGTERM on a large grid, broken inputs.

Measures the acceptance items of issue 12 (docs/robustness.md):

- ``ctrlc``: ``granpde run CASE`` in a real pseudo-terminal (``pty.fork``: the
  run is the session leader and the terminal's foreground process group),
  Ctrl-C typed into the terminal (byte 0x03, the line discipline sends
  SIGINT) after a random delay; counts exit status 130, ``status =
  "interrupted"`` in the file and a message naming SIGINT; records the time
  from the key press to the process end.
- ``sigterm``: SIGTERM to ``granpde run --set domain.points=4096`` once the
  run is stepping; time from the signal to the process end.
- ``inputs``: each broken input of the issue, exit status 2, one line naming
  the key, no traceback, no file.

Usage::

    python benchmarks/run_control.py --trials 10 --json run_control.json
"""

from __future__ import annotations

import argparse
import os
import pty
import random
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from granpde.jsonio import write_json

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"
GRANPDE = [sys.executable, "-m", "granpde"]


def _read_all(fd, until: float, buf: bytearray, stop_on: bytes | None = None) -> bool:
    """Read the pty master into buf until the deadline (or stop_on appears); False at EOF."""
    while time.monotonic() < until:
        r, _, _ = select.select([fd], [], [], 0.05)
        if fd in r:
            try:
                data = os.read(fd, 65536)
            except OSError:  # EIO: the child closed the terminal
                return False
            if not data:
                return False
            buf += data
            if stop_on is not None and stop_on in buf:
                return True
    return True


def ctrlc_trial(case: str, extra: list[str], delay: float, out: Path) -> dict:
    """One run in a pty, Ctrl-C after `delay` s of stepping; what happened."""
    argv = GRANPDE + ["run", str(CASES / case), "-o", str(out), "--overwrite", *extra]
    for old in (out, out.with_name(out.name + ".part")):
        old.unlink(missing_ok=True)
    pid, fd = pty.fork()
    if pid == 0:  # child: the pty is its controlling terminal, it is the foreground group
        # as an interactive shell starts a job: SIGINT at its default, even when this benchmark was started
        # in the background (`cmd &` in a script ignores SIGINT, and an ignored signal stays ignored across exec)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.execvp(argv[0], argv)
    buf = bytearray()
    start = time.monotonic()
    # wait for the stepping to start (the progress line shows simulated time), then the delay
    _read_all(fd, start + 120, buf, stop_on=b"t = ")
    _read_all(fd, time.monotonic() + delay, buf)
    os.write(fd, b"\x03")
    pressed = time.monotonic()
    alive = True
    while alive:
        alive = _read_all(fd, time.monotonic() + 0.2, buf)
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() - pressed > 60:
            os.kill(pid, signal.SIGKILL)
    if not done:
        _, status = os.waitpid(pid, 0)
    ended = time.monotonic()
    os.close(fd)
    text = buf.decode(errors="replace")
    file_status = _file_status(out)
    code = os.waitstatus_to_exitcode(status)
    return {
        "case": case, "delay_s": round(delay, 2), "exit": code, "stop_s": round(ended - pressed, 3),
        "file": file_status, "names_signal": "SIGINT" in text, "traceback": "Traceback" in text,
        "ok": code == 130 and file_status.get("status") == "interrupted" and "SIGINT" in text
        and "Traceback" not in text,
        "tail": text.strip().splitlines()[-3:],
    }


def _file_status(out: Path) -> dict:
    import netCDF4

    for path in (out.with_name(out.name + ".part"), out):
        if path.exists():
            try:
                with netCDF4.Dataset(path) as nc:
                    return {"path": path.name, "status": nc.getncattr("status"), "frames": len(nc.dimensions["time"]),
                            "stop_reason": nc.getncattr("stop_reason")}
            except OSError as err:
                return {"path": path.name, "error": str(err)}
    return {}


def sigterm_trial(points: int, delay: float, out: Path) -> dict:
    argv = GRANPDE + ["run", str(CASES / "default.toml"), "-o", str(out), "--overwrite",
                      "--set", f"domain.points={points}", "--set", "output.t_end=1"]
    part = out.with_name(out.name + ".part")
    for old in (out, part):  # an interrupted trial leaves its .part: the next must not mistake it for its own
        old.unlink(missing_ok=True)
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not part.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(delay)
    sent = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    ended = time.monotonic()
    fs = _file_status(out)
    return {"points": points, "delay_s": delay, "exit": proc.returncode, "stop_s": round(ended - sent, 3),
            "file": fs, "names_signal": "SIGTERM" in err, "traceback": "Traceback" in err,
            "ok": proc.returncode == 143 and fs.get("status") == "interrupted" and "SIGTERM" in err
            and "Traceback" not in err and ended - sent < 2.0,
            "stderr_tail": err.strip().splitlines()[-2:]}


#: the broken inputs of issue 12: (name, case text or None for default.toml, --set list, key expected)
BROKEN = [
    ("grain as wide as the tube", None, ["physics.grain_diameter=0.1"], "physics.grain_diameter"),
    ("10^11 points", None, ["domain.points=100000000000"], "domain.points"),
    ("empty case file", "", [], "case file"),
    ("whitespace-only case file", "  \n\t\n", [], "case file"),
    ("compactness above max_compactness (paper)", None, ["physics.compactness=0.7"], "physics.compactness"),
    ("compactness above max_compactness (plug train)", "plug_train", ["physics.compactness=0.65"], "physics.compactness"),
    ("10^9 steps", None, ["output.t_end=100", "domain.points=4096"], "solver.max_steps"),
]


def input_trial(name, text, sets, key, tmp: Path) -> dict:
    if text is None:
        case = CASES / "default.toml"
    elif text == "plug_train":
        case = CASES / "plug_train.toml"
    else:
        case = tmp / "empty.toml"
        case.write_text(text)
    out = tmp / "broken.nc"
    argv = GRANPDE + ["run", str(case), "-o", str(out)] + sum((["--set", s] for s in sets), [])
    r = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    lines = r.stderr.strip().splitlines()
    # a cold numba cache adds the note "granpde: compiling kernels (first run only)" before a
    # refusal that needs the compiled model (the pre-flight step count); -q would silence it
    errors = [line for line in lines if line.startswith("granpde: error: ")]
    notes = [line for line in lines if line.startswith("granpde: ") and line not in errors]
    files = sorted(p.name for p in tmp.iterdir() if p.name.startswith("broken"))
    return {"input": name, "exit": r.returncode, "stderr": lines, "files": files,
            "ok": r.returncode == 2 and len(errors) == 1 and key in errors[0] and len(errors) + len(notes) == len(lines)
            and "Traceback" not in r.stderr and not files}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--only", choices=["ctrlc", "sigterm", "inputs"], action="append")
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--case", action="append", choices=["default", "plug_train"], help="Ctrl-C cases (default both)")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    parts = args.only or ["ctrlc", "sigterm", "inputs"]
    res = {"load_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if "ctrlc" in parts:
            scenes = {"default": ("default.toml", ["--set", "output.t_end=20"]), "plug_train": ("plug_train.toml", [])}
            for case, extra in (scenes[c] for c in (args.case or list(scenes))):
                trials = [ctrlc_trial(case, extra, rng.uniform(0.5, 4.0), tmp / "c.nc") for _ in range(args.trials)]
                res[f"ctrlc {case}"] = trials
                ok = sum(t["ok"] for t in trials)
                worst = max(t["stop_s"] for t in trials)
                print(f"Ctrl-C {case}: {ok}/{len(trials)} ok, slowest stop {worst:.2f} s", flush=True)
        if "sigterm" in parts:
            trials = [sigterm_trial(4096, d, tmp / "t.nc") for d in (1.0, 2.0, 3.0, 4.5, 6.0)]
            res["sigterm 4096"] = trials
            ok = sum(t["ok"] for t in trials)
            print(f"SIGTERM 4096 points: {ok}/{len(trials)} ok, stop times {[t['stop_s'] for t in trials]} s", flush=True)
        if "inputs" in parts:
            trials = []
            for spec in BROKEN:
                sub = tmp / f"in{len(trials)}"
                sub.mkdir()
                trials.append(input_trial(*spec, sub))
                t = trials[-1]
                print(f"broken input {t['input']!r}: exit {t['exit']}, {'ok' if t['ok'] else 'NOT OK'}: {t['stderr'][-1:]}",
                      flush=True)
            res["inputs"] = trials
    res["load_after"] = os.getloadavg()
    print(f"load average before {res['load_before'][0]:.2f}, after {res['load_after'][0]:.2f}")
    if args.json:
        write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
