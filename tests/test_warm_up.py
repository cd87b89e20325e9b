"""``granpde warm-up``: the caches it fills are the ones a run finds (it compiles nothing twice)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

CASES = Path(__file__).resolve().parents[1] / "cases"


def warm(case, tmp_path, *sets):
    env = dict(os.environ, GRANPDE_CACHE_DIR=str(tmp_path / "cache"), HOME=str(tmp_path / "home"),
               XDG_CACHE_HOME=str(tmp_path / "xdg"))
    env.pop("NUMBA_CACHE_DIR", None)
    args = [sys.executable, "-m", "granpde", "warm-up", str(case), "--json"]
    for s in sets:
        args += ["--set", s]
    p = subprocess.run(args, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_warm_up_fills_the_cache_a_run_uses(tmp_path):
    """From empty caches (the plug train with rodas4: kernels and the analytic Jacobian's module): the first
    warm-up compiles, the second finds everything cached; nothing is written outside the kernel cache
    (HOME and XDG_CACHE_HOME stay empty)."""
    first = warm(CASES / "plug_train.toml", tmp_path, "solver.name=rodas4")
    assert first["cached_before"] is False
    second = warm(CASES / "plug_train.toml", tmp_path, "solver.name=rodas4")
    assert second["cached_before"] is True
    assert {p.name for p in tmp_path.iterdir()} <= {"cache", "home", "xdg"}
    for other in ("home", "xdg"):
        assert not any((tmp_path / other).rglob("*")), other


def test_warm_up_rejects_an_unknown_key(capsys):
    from granpde.cli import main

    assert main(["warm-up", str(CASES / "default.toml"), "--set", "solver.nope=1"]) == 2
    assert "solver.nope" in capsys.readouterr().err
