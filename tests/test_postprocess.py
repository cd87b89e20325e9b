"""Every postprocess script runs, as a user runs it, on tiny inputs made by granpde's commands."""

import subprocess
import sys

import pytest

from .conftest import CASES

POST = CASES.parent / "postprocess"
SCRIPTS = sorted(p.name for p in POST.glob("*.py"))


def script(name, *args, cwd):
    return subprocess.run([sys.executable, str(POST / name), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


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


@pytest.mark.parametrize("name", SCRIPTS)
def test_script_runs(name, inputs, tmp_path):
    assert name in inputs, f"{name}: add its tiny input to tests/test_postprocess.py"
    out = tmp_path / "fig.png"
    r = script(name, *inputs[name], "-o", out, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert out.exists() and out.stat().st_size > 10_000  # a real figure, not an empty file
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
