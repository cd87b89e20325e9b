"""What the sub-commands share: the case argument and ``--set``; ``--json`` and its strict JSON."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ..case import load_case, parse_overrides

__all__ = ["JSON_NOTE", "add_case_arguments", "add_json_argument", "dumps_json", "finite_json", "load_from_args", "print_json"]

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


def add_json_argument(p, help: str) -> None:
    """Add ``--json`` with ``help`` and :data:`JSON_NOTE` (the output goes through :func:`print_json`)."""
    p.add_argument("--json", action="store_true", help=f"{help}; {JSON_NOTE}")


def finite_json(x: Any) -> Any:
    """``x`` with every non-finite float replaced by None, in dicts, lists and tuples at any depth.

    Python's :mod:`json` writes NaN and infinities as the tokens ``NaN`` and ``Infinity``, which RFC 8259
    does not have and strict parsers (JavaScript's ``JSON.parse``, ``json.loads`` with ``parse_constant``
    raising) refuse; a missing number (no growing mode, no crossover, an infinite step limit) is null.
    numpy scalars and arrays become their Python values first, so that their NaN is caught too.

    Parameters
    ----------
    x : object
        What a command prints: dicts, lists, tuples, numbers, strings, None, numpy scalars and arrays.

    Returns
    -------
    object
        The same structure (tuples as lists, numpy values as Python ones) with no non-finite float in it.
    """
    if isinstance(x, np.ndarray):
        x = x.tolist()
    elif isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: finite_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_json(v) for v in x]
    return x


def dumps_json(obj: Any, indent: int | None = None, default: Callable[[Any], Any] | None = None) -> str:
    """``obj`` as strict JSON text (:func:`finite_json`); ``default`` as in :func:`json.dumps`, its results
    cleaned too.  ``allow_nan=False``: a non-finite number that got past the cleaning raises instead of being
    written as an invalid token."""
    fallback = None if default is None else (lambda o: finite_json(default(o)))
    return json.dumps(finite_json(obj), indent=indent, default=fallback, allow_nan=False)


def print_json(obj: Any, indent: int | None = None, default: Callable[[Any], Any] | None = None) -> None:
    """Print ``obj`` as strict JSON (:func:`dumps_json`) and a newline: what every ``--json`` prints."""
    print(dumps_json(obj, indent=indent, default=default))
