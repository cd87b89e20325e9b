"""Strict JSON (RFC 8259) for everything granpde writes: NaN and infinities as null.

Python's :mod:`json` writes NaN and infinities as the tokens ``NaN`` and ``Infinity``, which RFC 8259 does
not have and strict parsers (JavaScript's ``JSON.parse``, ``json.loads`` with ``parse_constant`` raising)
refuse.  Every ``--json`` output (:func:`granpde.cli.common.print_json`), every sweep record
(``DIR/runs/ID.json``, :mod:`granpde.sweep.engine`) and the results files of ``benchmarks/`` go through
:func:`dumps_json`; a missing number (no growing mode, a failed fit, an infinite step limit) is null.
Reading back, :func:`read_json` turns null into NaN where numbers are expected, and accepts the old
tokens (``json.loads`` does), so files written before are read as they were.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["dumps_json", "finite_json", "nan_for_null", "read_json", "write_json"]


def finite_json(x: Any) -> Any:
    """``x`` with every non-finite float replaced by None, in dicts, lists and tuples at any depth.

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


def write_json(path, obj: Any, indent: int | None = 1, default: Callable[[Any], Any] | None = None) -> None:
    """Write ``obj`` to ``path`` as strict JSON (:func:`dumps_json`), atomically: the text goes to
    ``PATH.part`` and is moved into place, so that a reader never sees half a file."""
    path = Path(path)
    text = dumps_json(obj, indent=indent, default=default)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text)
    os.replace(tmp, path)


def nan_for_null(x: Any) -> Any:
    """``x`` with every None (JSON null) replaced by NaN, in dicts and lists at any depth: the inverse of
    :func:`finite_json` for a structure whose nulls all stand for missing numbers."""
    if x is None:
        return math.nan
    if isinstance(x, dict):
        return {k: nan_for_null(v) for k, v in x.items()}
    if isinstance(x, list):
        return [nan_for_null(v) for v in x]
    return x


def read_json(path, null_as_nan: bool = True) -> Any:
    """The JSON file at ``path``; with ``null_as_nan`` every null is NaN (:func:`nan_for_null`: for files
    whose nulls are all missing numbers, as the results files of ``benchmarks/``).  A file written with the
    non-standard tokens ``NaN``/``Infinity`` (before the writers were strict) reads as before."""
    data = json.loads(Path(path).read_text())
    return nan_for_null(data) if null_as_nan else data
