"""A wheel install has everything: the shipped cases, the plotting code, the commands, the dependencies.

The wheel is built from this checkout and installed with its dependencies
(``pip install granpde-*.whl[movies]``, as a user would; pip takes them from
its configured indexes, find-links and cache) into a fresh virtual
environment in a temporary folder, with nothing of the test environment on
its path.  Then, from an empty folder, as the issue's acceptance lists:
``granpde cases``, ``granpde run default``, ``granpde plot default.nc``,
``granpde dispersion paper_fig3 --plot``, and an mp4 movie with no ffmpeg on
the PATH (the imageio-ffmpeg wheel's binary).
"""

import os
import subprocess
import sys
import zipfile

import pytest

from .conftest import ROOT, TINY_RUN


def sh(*args, cwd=None, env=None):
    r = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, f"{args}\n{r.stdout}\n{r.stderr}"
    return r.stdout


@pytest.mark.slow
def test_wheel_install_has_everything(tmp_path):
    dist = tmp_path / "dist"
    sh(sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", dist, ROOT)
    (wheel,) = dist.glob("granpde-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "granpde/cases/default.toml" in names and "granpde/cases/table1/run01.toml" in names
    assert "granpde/plotting/run.py" in names and "granpde/templates/stepper.py" in names

    venv = tmp_path / "venv"
    sh(sys.executable, "-m", "venv", venv)
    py = venv / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    sh(py, "-m", "pip", "install", "--quiet", f"{wheel}[movies]", env=env)  # with every dependency
    sh(py, "-m", "pip", "check", env=env)

    empty = tmp_path / "empty"
    empty.mkdir()
    env["GRANPDE_CACHE_DIR"] = str(tmp_path / "kernels")  # the fresh install compiles its own kernels
    granpde = venv / "bin" / "granpde"
    # nothing from the test environment: granpde and its dependencies are the venv's own
    where = sh(py, "-c", "import granpde, numba, pde, matplotlib, xarray, imageio_ffmpeg as f; "
               "print(granpde.__file__, numba.__file__, pde.__file__, matplotlib.__file__, xarray.__file__, f.__file__)",
               cwd=empty, env=env).split()
    assert len(where) == 6 and all(w.startswith(str(venv)) for w in where), where
    listing = sh(granpde, "cases", cwd=empty, env=env)
    assert "default" in listing and "table1/run01" in listing and "calibration" not in listing
    sh(granpde, "run", "default", "-q", *TINY_RUN, cwd=empty, env=env)
    assert (empty / "default.nc").exists()
    sh(granpde, "plot", "default.nc", "-o", "d.png", cwd=empty, env=env)
    sh(granpde, "dispersion", "paper_fig3", "--plot", "f.png", "--rows", "0", cwd=empty, env=env)
    for name in ("d.png", "f.png"):
        assert (empty / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bare = {**env, "PATH": str(tmp_path / "no_ffmpeg")}  # no system ffmpeg
    out = sh(granpde.resolve(), "plot", "default.nc", "--movie", "m.mp4", cwd=empty, env=bare)
    assert "(3 frames)" in out
    assert (empty / "m.mp4").read_bytes()[4:8] == b"ftyp"
    sh(granpde, "cases", "--copy", "mine", cwd=empty, env=env)
    assert (empty / "mine" / "plug_train.toml").exists()


def test_shipped_case_names(tmp_path, capsys):
    from granpde import load_case
    from granpde.case import SHIPPED_CASES, shipped_cases
    from granpde.cli import main

    cases = shipped_cases()
    assert cases["default"] == SHIPPED_CASES / "default.toml" and "table1/run01" in cases
    assert not any(name.startswith("calibration") for name in cases)
    assert (ROOT / "cases").resolve() == SHIPPED_CASES  # the checkout's cases/ are the shipped ones
    assert load_case("table1/run01").name == "run01"
    assert main(["cases"]) == 0
    assert "plug_train" in capsys.readouterr().out
    assert main(["cases", "--copy", str(tmp_path / "c")]) == 0
    assert sorted(p.relative_to(tmp_path / "c").with_suffix("").as_posix() for p in (tmp_path / "c").rglob("*.toml")) == sorted(cases)
    assert main(["info", "no_such_case"]) == 2
    assert "granpde cases" in capsys.readouterr().err
