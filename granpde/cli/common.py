"""What the sub-commands share: the case argument and ``--set``; ``--json`` and its strict JSON."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..case import load_case, parse_overrides
from ..jsonio import dumps_json, finite_json  # the strict JSON of every --json (granpde.jsonio), re-exported
from ..parameters import CaseError

__all__ = ["JSON_NOTE", "add_case_arguments", "add_json_argument", "check_seconds", "dumps_json", "finite_json", "load_from_args", "print_json"]

#: what every ``--json`` help text says of the output
JSON_NOTE = "strict JSON (RFC 8259): NaN and infinite numbers are written as null"


def add_case_arguments(p, optional: bool = False, help: str = "TOML case file") -> None:
    """Add ``case`` (positional; optional with ``nargs="?"``) and the repeatable ``--set SECTION.KEY=VALUE``."""
    p.add_argument("case", nargs="?" if optional else None, help=help)
    p.add_argument(
        "--set", action="append", metavar="SECTION.KEY=VALUE",
        help="override a case key, typed from the parameter table (repeatable)",
    )


def load_from_args(args):
    """The validated :class:`granpde.Case` of ``args.case`` with the ``--set`` overrides."""
    return load_case(args.case, parse_overrides(getattr(args, "set", None)))


def check_seconds(option: str, value: float) -> None:
    """Refuse (:class:`granpde.parameters.CaseError` naming ``option``) a time in seconds that is not finite and
    >= 0 (a progress interval: nan printed no line at all, a negative one a line per update)."""
    if not 0 <= value < float("inf"):
        raise CaseError(f"{option}: must be a number of seconds >= 0, got {value}")


def add_json_argument(p, help: str) -> None:
    """Add ``--json`` with ``help`` and :data:`JSON_NOTE` (the output goes through :func:`print_json`)."""
    p.add_argument("--json", action="store_true", help=f"{help}; {JSON_NOTE}")


def print_json(obj: Any, indent: int | None = None, default: Callable[[Any], Any] | None = None) -> None:
    """Print ``obj`` as strict JSON (:func:`dumps_json`) and a newline: what every ``--json`` prints."""
    print(dumps_json(obj, indent=indent, default=default))
