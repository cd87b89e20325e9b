import os
import sys
from pathlib import Path

import pytest

# Two xdist workers share two cores: OpenBLAS's own threads only contend with the
# other worker (warm suite, idle machine: 26.3 s with them, 24.7 s without).
# Set before the workers start, so they inherit it; a user's setting is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"


@pytest.fixture
def granpde_cli(tmp_path):
    """Run ``python -m granpde ARGS`` in a subprocess; returns CompletedProcess."""
    import subprocess

    def run(*args, cwd=tmp_path, timeout=600):
        return subprocess.run(
            [sys.executable, "-m", "granpde", *map(str, args)],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=timeout,
            env={**os.environ, "PYTHONWARNINGS": "ignore"},
        )

    return run


@pytest.fixture
def granpde_inproc(tmp_path, capsys, monkeypatch):
    """``granpde.cli.main(ARGS)`` in this process, as :func:`granpde_cli` returns it.

    For the many checks of exit status and message that need no process of
    their own (a subprocess costs ~3 s of imports); each such test keeps its
    subprocess twin in the slow set.
    """
    import subprocess

    from granpde.cli import main

    def run(*args, cwd=tmp_path, timeout=None):
        monkeypatch.chdir(cwd)
        capsys.readouterr()
        code = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out, err)

    return run


def slow_except(values, keep):
    """``values`` for ``parametrize``, each outside ``keep`` moved to the slow set.

    For parameters that each compile a kernel variant of their own (10-30 s of
    CPU on a cold cache): the default set keeps the variants the rest of the
    suite compiles anyway.
    """
    slow = pytest.mark.slow
    return [v if v in keep else pytest.param(*(v if isinstance(v, tuple) else (v,)), marks=slow) for v in values]


#: how a CLI test starts granpde: in this process (default set) or as its own process (slow set)
RUNNERS = ["granpde_inproc", pytest.param("granpde_cli", marks=pytest.mark.slow)]


#: tiny files of every kind granpde writes (CF checkers, plots); cheap once the kernels are cached
TINY_RUN = ["--set", "domain.points=32", "--set", "output.t_end=0.004", "--set", "output.interval=0.002"]
TINY_PLUGS = ["--set", "domain.points=32", "--set", "domain.length_over_D=12.5", "--set", "output.t_end=1.0",
              "--set", "output.interval=0.05"]
TINY_VERIFY = ["--modes", "1,3", "--set", "domain.points=70", "--set", "output.t_end=0.05"]


#: axes of a tiny regime map (granpde regime --map) and a tiny linear sweep (granpde sweep --linear)
TINY_MAP = """[axes]
"physics.grain_diameter" = [159e-6, 256e-6]
"physics.mass_flow_rate" = [4e-4, 1e-3, 2.5e-3]
"""
TINY_SWEEP = f"""base = "{CASES / 'table1' / 'run01.toml'}"
[axes]
"physics.mass_flow_rate" = [4e-4, 1e-3, 2.5e-3]
"physics.grain_diameter" = [159e-6, 256e-6]
[linear]
kD = {{ start = 0.05, stop = 8.0, num = 60 }}
"""


@pytest.fixture(scope="session")
def granpde_files(tmp_path_factory):
    """``{"run", "plug_run", "dispersion", "verify", "regime", "sweep"}`` -> path of a tiny file written by the
    commands (the sweep: a linear one, in this process)."""
    from granpde.cli import main

    d = tmp_path_factory.mktemp("granpde_files")
    files = {k: d / f"{k}.nc" for k in ("run", "plug_run", "dispersion", "verify", "regime")}
    assert main(["run", str(CASES / "default.toml"), "-o", str(files["run"]), "-q", *TINY_RUN]) == 0
    assert main(["run", str(CASES / "plug_train.toml"), "-o", str(files["plug_run"]), "-q", *TINY_PLUGS]) == 0
    assert main(["dispersion", str(CASES / "paper_fig3.toml"), "--kD", "0:1:41", "-o", str(files["dispersion"])]) == 0
    assert main(["verify", str(CASES / "growth_check.toml"), *TINY_VERIFY, "-o", str(files["verify"])]) in (0, 1)
    (d / "axes.toml").write_text(TINY_MAP)
    assert main(["regime", str(CASES / "table1" / "run01.toml"), "--map", str(d / "axes.toml"),
                 "-o", str(files["regime"])]) == 0
    (d / "tiny_sweep.toml").write_text(TINY_SWEEP)
    assert main(["sweep", str(d / "tiny_sweep.toml"), "--linear", "-o", str(d / "sweep"), "-q"]) == 0
    files["sweep"] = d / "sweep" / "sweep.nc"
    return files
