"""A wheel install has everything: the shipped cases, the plotting code, the commands.

The wheel is built from this checkout and installed (without its
dependencies) into a fresh virtual environment in a temporary folder; the
dependencies come from the test environment through a ``.pth`` line, so the
test checks what the wheel itself holds (package data, entry point) without
downloading anything.  Then, from an empty folder, as the issue's acceptance
lists: ``granpde cases``, ``granpde run default``, ``granpde plot default.nc``,
``granpde dispersion paper_fig3 --plot``.
"""

import os
import subprocess
import sys
import sysconfig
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
    sh(py, "-m", "pip", "install", "--no-deps", "--quiet", wheel)
    site = sh(py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").strip()
    with open(os.path.join(site, "granpde_test_deps.pth"), "w") as f:
        f.write(sysconfig.get_paths()["purelib"] + "\n")  # appended after the venv's own granpde

    empty = tmp_path / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    granpde = venv / "bin" / "granpde"
    where = sh(py, "-c", "import granpde; print(granpde.__file__)", cwd=empty, env=env)
    assert where.startswith(str(venv)), where
    listing = sh(granpde, "cases", cwd=empty, env=env)
    assert "default" in listing and "table1/run01" in listing and "calibration" not in listing
    sh(granpde, "run", "default", "-q", *TINY_RUN, cwd=empty, env=env)
    assert (empty / "default.nc").exists()
    sh(granpde, "plot", "default.nc", "-o", "d.png", cwd=empty, env=env)
    sh(granpde, "dispersion", "paper_fig3", "--plot", "f.png", "--rows", "0", cwd=empty, env=env)
    for name in ("d.png", "f.png"):
        assert (empty / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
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
