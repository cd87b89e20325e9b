"""``granpde cache``: what it counts in a kernel cache, and what ``clear`` removes (and never removes)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from granpde import kernels
from granpde.cli import main
from granpde.cli.cache import MODULE

SOURCE = "from numba import njit\n\n\n@njit(cache=True)\ndef f(x):\n    return x + {k}\n"


def _generate(k: int):
    """A generated module in the kernel cache, compiled (numba writes its machine code beside it)."""
    name = f"granpde_test_cache_{k:016x}"
    module = kernels.load_generated(name, SOURCE.format(k=k))
    assert module.f(1.0) == 1.0 + k
    return kernels.cache_dir() / f"{name}.py"


def _files(directory, stem):
    return sorted(p.name for p in directory.iterdir() if p.name.startswith(stem + "."))


def _cache(capsys, *args):
    assert main(["cache", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A kernel cache of two compiled modules, a memo, a killed writer's temporary file, machine code whose
    module is gone, and files that are not granpde's."""
    root = tmp_path / "g"
    monkeypatch.setenv("GRANPDE_CACHE_DIR", str(root))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)  # numba read it at import: in-tree __pycache__ here
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", "")
    monkeypatch.setattr(kernels, "_LOADED", {})  # this process's modules: generated again in each cache
    old, new = _generate(1), _generate(2)
    pyc = root / "__pycache__"
    (root / "granpde_rhs_memo_0123abcd.txt").write_text("granpde_rhs_0123456789abcdef\n")
    (root / "granpde_ros_0123456789ab.4242.1.tmp").write_text("partial")
    (pyc / "granpde_rhs_fedcba9876543210.rhs-5.py311.nbi").write_bytes(b"orphan")
    (root / "notes.txt").write_text("mine")
    (pyc / "other.cpython-311.pyc").write_bytes(b"not granpde's")
    return root, pyc, old, new


def test_info_counts_every_role_and_nothing_else(cache, capsys):
    root, pyc, old, new = cache
    rec = _cache(capsys)
    assert rec["path"] == str(root)
    assert rec["modules"] == 2 and rec["kinds"] == {"test_cache": 2}
    compiled = _files(pyc, old.stem) + _files(pyc, new.stem)
    assert any(n.endswith(".nbi") for n in compiled) and any(n.endswith(".nbc") for n in compiled)
    assert rec["compiled_files"] == len(compiled) + 1  # and the orphan
    assert rec["memo_files"] == 1 and rec["temporary_files"] == 1
    assert rec["other_files"] == ["notes.txt"]
    everything = [old, new, root / "granpde_rhs_memo_0123abcd.txt", root / "granpde_ros_0123456789ab.4242.1.tmp",
                  pyc / "granpde_rhs_fedcba9876543210.rhs-5.py311.nbi"] + [pyc / n for n in compiled]
    assert rec["bytes"] == sum(p.stat().st_size for p in everything)
    assert rec["action"] == "info"


def test_clear_dry_run_removes_nothing(cache, capsys):
    root, pyc, *_ = cache
    before = sorted(p.name for p in root.rglob("*"))
    rec = _cache(capsys, "clear", "--dry-run")
    assert rec["action"] == "clear (dry run)" and rec["modules"] == 2 and "removed" not in rec
    assert sorted(p.name for p in root.rglob("*")) == before


def test_clear_older_than_removes_old_modules_with_their_machine_code(cache, capsys):
    root, pyc, old, new = cache
    two_days_ago = time.time() - 2 * 86400
    os.utime(old, (two_days_ago, two_days_ago))
    old_code, new_code = _files(pyc, old.stem), _files(pyc, new.stem)
    assert old_code and new_code
    rec = _cache(capsys, "clear", "--older-than", "1")
    # the old module and all of its machine code (whatever the code's own age) go; the orphan, memo and
    # temporary file are younger than a day and stay, and so does the new module with its code
    assert rec["modules"] == 1 and rec["removed"] == 1 + len(old_code)
    assert not old.exists() and _files(pyc, old.stem) == []
    assert new.exists() and _files(pyc, new.stem) == new_code
    for name in ("granpde_rhs_memo_0123abcd.txt", "granpde_ros_0123456789ab.4242.1.tmp"):
        assert (root / name).exists()
    orphan = pyc / "granpde_rhs_fedcba9876543210.rhs-5.py311.nbi"
    assert orphan.exists()
    os.utime(orphan, (two_days_ago, two_days_ago))  # dead code of a module that is gone goes by its own age
    assert _cache(capsys, "clear", "--older-than", "1")["removed"] == 1 and not orphan.exists()


def test_clear_removes_all_of_granpdes_files_and_only_those(cache, capsys):
    root, pyc, old, new = cache
    rec = _cache(capsys, "clear")
    assert rec["removed"] == rec["modules"] + rec["compiled_files"] + rec["memo_files"] + rec["temporary_files"]
    assert sorted(p.name for p in root.iterdir()) == ["__pycache__", "notes.txt"]
    assert sorted(p.name for p in pyc.iterdir()) == ["other.cpython-311.pyc"]
    assert _cache(capsys)["modules"] == 0
    # a module removed under a running process's feet is generated again by the next load
    kernels._LOADED.clear()
    assert _generate(2).exists()


def test_text_report_and_bad_options_refused(cache, capsys):
    assert main(["cache"]) == 0
    out = capsys.readouterr().out
    assert "2 generated modules (test_cache 2)" in out and "1 memo files" in out
    assert main(["cache", "clear", "--older-than", "-1"]) == 2
    assert "--older-than" in capsys.readouterr().err
    assert main(["cache", "--dry-run"]) == 2
    assert "--dry-run" in capsys.readouterr().err


def test_module_names_of_every_generator():
    """The names granpde writes (kernels, Jacobians, solver modules and loops, the band's copy, tests)."""
    kinds = {"granpde_rhs_524460c971134219.py": "rhs", "granpde_ajacp_0153e863bbbe8fb2.py": "ajacp",
             "granpde_band_8_8_5dccb0ac01f4.py": "band_8_8",
             "granpde_rosloop_0332bc6135b745b2_9e5901ae3669.py": "rosloop",
             "granpde_ros_05a0c3ae623566cf_6d89a6ddd8e4.py": "ros",
             "granpde_test_exactpow_09ff544c93fddb76.py": "test_exactpow"}
    for name, kind in kinds.items():
        assert MODULE.match(name).group("kind") == kind
    for name in ("granpde_rhs_memo_0123abcd.txt", "granpde_x.py", "granpde_rhs_xyz.py", "rhs_524460c971134219.py"):
        assert MODULE.match(name) is None


@pytest.mark.slow
def test_clear_finds_machine_code_under_numba_cache_dir(tmp_path):
    """With ``$NUMBA_CACHE_DIR`` numba keeps the machine code there, not beside the module: found and removed."""
    env = dict(os.environ, GRANPDE_CACHE_DIR=str(tmp_path / "g"), NUMBA_CACHE_DIR=str(tmp_path / "nb"))
    make = ("from granpde import kernels\n"
            f"m = kernels.load_generated('granpde_test_cache_00000000000000aa', {SOURCE.format(k=3)!r})\n"
            "assert m.f(1.0) == 4.0\n")
    subprocess.run([sys.executable, "-c", make], env=env, check=True, cwd=tmp_path)
    code = [p for p in (tmp_path / "nb").rglob("granpde_test_cache_*") if p.suffix in (".nbi", ".nbc")]
    assert code  # numba wrote it under NUMBA_CACHE_DIR
    out = subprocess.run([sys.executable, "-m", "granpde", "cache", "clear", "--json"], env=env, check=True,
                         cwd=tmp_path, capture_output=True, text=True).stdout
    rec = json.loads(out)
    assert rec["modules"] == 1 and rec["compiled_files"] >= len(code)
    assert not [p for p in (tmp_path / "nb").rglob("granpde_test_cache_*") if p.suffix in (".nbi", ".nbc")]
