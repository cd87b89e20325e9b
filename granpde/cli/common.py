"""What every sub-command that reads a case shares: the case argument and ``--set``."""

from __future__ import annotations

from ..case import load_case, parse_overrides

__all__ = ["add_case_arguments", "load_from_args"]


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
