"""Provenance: the installed granpde version (``0+unknown`` from a source tree that is not installed)
and the command line that is running (the ``history`` of the files it writes)."""

import shlex
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

try:
    __version__ = version("granpde")
except PackageNotFoundError:
    __version__ = "0+unknown"

_COMMAND: dict[str, str | None] = {"line": None}


def record_command(argv) -> None:
    """Remember the command line that is running (``granpde.cli.main`` calls it)."""
    _COMMAND["line"] = " ".join(shlex.quote(str(a)) for a in argv)


def use_command_line(line: str) -> None:
    """Take ``line`` as the command that is running (a sweep's task in a dask worker: the ``granpde sweep`` that
    submitted it, not the worker's own command line)."""
    _COMMAND["line"] = str(line)


def command_line() -> str:
    """The command recorded by :func:`record_command`, else this process's ``sys.argv``."""
    if _COMMAND["line"]:
        return _COMMAND["line"]
    argv = [Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python", *sys.argv[1:]]
    return " ".join(shlex.quote(a) for a in argv)
