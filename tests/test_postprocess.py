"""Every postprocess script runs, as a user runs it, on tiny inputs made by granpde's commands."""

import contextlib
import io
import runpy
import subprocess
import sys

import pytest

from .conftest import CASES

POST = CASES.parent / "postprocess"
SCRIPTS = sorted(p.name for p in POST.glob("*.py"))


def script(name, *args, cwd):
    return subprocess.run([sys.executable, str(POST / name), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def script_inproc(name, *args, cwd):
    """The script as ``__main__`` in this process (``python SCRIPT ARGS`` without the new interpreter)."""
    argv, err = sys.argv, io.StringIO()
    sys.argv = [str(POST / name), *map(str, args)]
    try:
        with contextlib.chdir(cwd), contextlib.redirect_stderr(err):
            runpy.run_path(str(POST / name), run_name="__main__")
        code = 0
    except SystemExit as stop:
        code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    finally:
        sys.argv = argv
    return subprocess.CompletedProcess(sys.argv, code, "", err.getvalue())


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A tiny run (plug train, so c exists), a dispersion file and a verify report."""
    from granpde import cli

    d = tmp_path_factory.mktemp("post")
    run = d / "run.nc"
    assert cli.main(["run", str(CASES / "plug_train.toml"), "-o", str(run), "-q", "--set", "domain.points=32",
                     "--set", "output.t_end=0.02", "--set", "output.interval=0.005"]) == 0
    disp = d / "disp.nc"
    assert cli.main(["dispersion", str(CASES / "paper_fig3.toml"), "--kD", "0:1:40", "-o", str(disp)]) == 0
    rep = d / "verify.nc"
    rc = cli.main(["verify", str(CASES / "growth_check.toml"), "--set", "domain.points=140",
                   "--set", "domain.length_over_D=70", "--modes", "1-3", "-o", str(rep)])
    assert rc in (0, 1) and rep.exists()
    axes = d / "axes.toml"
    axes.write_text('[axes]\n"physics.grain_diameter" = [159e-6, 256e-6]\n'
                    '"physics.mass_flow_rate" = {min = 4e-4, max = 4e-3, points = 4, scale = "log"}\n')
    regime = d / "regime.nc"
    assert cli.main(["regime", str(CASES / "table1" / "run01.toml"), "--map", str(axes), "-o", str(regime)]) == 0
    return {"plot_spacetime.py": [run], "plot_dispersion.py": [disp], "plot_verify.py": [rep], "plot_regime.py": [regime]}


def test_every_script_has_an_input():
    assert SCRIPTS, "no postprocess scripts found"


#: in this process (default set) or, as a user runs it, with its own interpreter (slow set)
HOW = {"inproc": script_inproc, "subprocess": script}


@pytest.mark.parametrize("how", ["inproc", pytest.param("subprocess", marks=pytest.mark.slow)])
@pytest.mark.parametrize("name", SCRIPTS)
def test_script_runs(name, how, inputs, tmp_path):
    assert name in inputs, f"{name}: add its tiny input to tests/test_postprocess.py"
    out = tmp_path / "fig.png"
    r = HOW[how](name, *inputs[name], "-o", out, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert out.exists() and out.stat().st_size > 10_000  # a real figure, not an empty file
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
