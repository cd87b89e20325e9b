"""The documented API and every CLI command stay where the README says they are."""

import subprocess
import sys

import pytest

from granpde.cli import COMMANDS, build_parser

README_COMMANDS = ("run", "info", "dispersion", "verify", "plugs", "regime", "calibrate", "sweep")


def test_documented_python_api():
    import granpde
    from granpde import Case, CaseError, load_case, simulate  # noqa: F401
    from granpde.linear import dispersion, fastest_mode, unstable_band  # noqa: F401

    assert callable(granpde.simulate) and callable(granpde.load_case)
    assert isinstance(granpde.__version__, str)


def test_import_granpde_is_light():
    """``import granpde`` (config only) does not pull in numba or py-pde: the CLI's --help and
    scripts that only read case files start fast."""
    code = "import sys, granpde; granpde.load_case; print(sorted(m for m in ('numba', 'pde') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("name", README_COMMANDS)
def test_every_documented_command_has_help(name, capsys):
    parser = build_parser()
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args([name, "--help"])
    assert exit_.value.code == 0
    assert name in capsys.readouterr().out


def test_each_command_module_adds_its_parser():
    names = [m.__name__.rsplit(".", 1)[-1] for m in COMMANDS]
    assert set(README_COMMANDS) <= set(names)
    assert all(hasattr(m, "add_parser") for m in COMMANDS)
