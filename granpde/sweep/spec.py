"""Sweep files: parsing, validation and expansion into runs.

A sweep file (TOML) names a base case, overrides for every run, axes whose
outer product gives the runs, zip groups (keys that vary together along one
dimension) and what to keep::

    base = "cases/default.toml"            # a path, or a shipped case name
    [set]                                  # overrides for every run
    "output.t_end" = 0.02
    [axes]                                 # the outer product of these
    "physics.mass_flow_rate" = [3e-3, 5e-3, 7e-3]
    "physics.compactness" = { start = 0.55, stop = 0.60, num = 2 }   # scale = "log" allowed
    [zip.run]                              # keys that vary together: one dimension "run"
    "physics.grain_diameter" = [2.56e-4, 1.59e-4]
    "physics.tube_diameter" = [3e-3, 3e-3]
    [keep]
    runs = false                           # true: keep every run file
    [run]
    retries = 2                            # a run whose worker dies is retried this often
    last = 0.3333                          # fraction of each run the diagnostics analyse
    linear_prediction = true               # also the fastest linear mode of each run's case
    [linear]                               # --linear: the wavenumbers sampled
    kD = { start = 0.005, stop = 8.0, num = 1600 }
    discrete = false

Every key of the sweep file itself is checked before anything runs (unknown
keys, wrong shapes, unequal zip lengths, keys not in the parameter table):
:class:`~granpde.parameters.CaseError` naming the key.  Each point's case is
validated as a case file is, but an invalid point only makes that point
``invalid`` (:attr:`Point.error`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..case import SHIPPED_CASES, Case, load_case
from ..parameters import CaseError, split_key

__all__ = ["Dimension", "Point", "SweepSpec", "load_sweep", "parse_sweep", "run_hash", "resolve_base"]

TOP_KEYS = ("base", "description", "set", "axes", "zip", "keep", "run", "linear")
RANGE_KEYS = ("start", "stop", "num", "scale")
KEEP_KEYS = {"runs": False}
RUN_KEYS = {"retries": 2, "last": 1 / 3, "linear_prediction": True}
LINEAR_KEYS = {"kD": {"start": 0.005, "stop": 8.0, "num": 1600}, "discrete": False}


@dataclass(frozen=True)
class Dimension:
    """One dimension of the sweep: a single axis or a zip group.

    ``name`` is the key without its section for an axis
    (``mass_flow_rate``), the group's name for a zip group; ``values`` maps
    each dotted key to its values along the dimension (one key for an axis).
    """

    name: str
    values: dict[str, list]
    zipped: bool = False

    @property
    def size(self) -> int:
        return len(next(iter(self.values.values())))

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.values)


@dataclass
class Point:
    """One point of the sweep: its position, its overrides and its validated case."""

    index: tuple[int, ...]
    overrides: dict[str, Any]
    case: Case | None = None
    error: str | None = None
    run_id: str | None = None


@dataclass
class SweepSpec:
    """A validated sweep file.

    Attributes
    ----------
    path : Path or None
    text : str
        The sweep file's text (stored in the results' attributes).
    base_path : Path
    base : Case
        The base case with ``[set]`` applied.
    overrides : dict
        ``[set]``, dotted keys.
    dims : list of Dimension
        In file order: ``[axes]`` first, then the ``[zip.*]`` groups.
    keep_runs : bool
    retries : int
    last : float
    linear_prediction : bool
        Full runs also record the fastest linear mode of their case.
    kD : ndarray
        Wavenumbers times D sampled by ``--linear``.
    discrete : bool
        ``--linear`` uses the grid's semi-discrete dispersion.
    """

    path: Path | None
    text: str
    base_path: Path
    base: Case
    overrides: dict[str, Any]
    dims: list[Dimension]
    keep_runs: bool = False
    retries: int = 2
    last: float = 1 / 3
    linear_prediction: bool = True
    kD: np.ndarray = field(default_factory=lambda: np.linspace(0.005, 8.0, 1600))
    discrete: bool = False

    @property
    def name(self) -> str:
        return self.path.stem if self.path is not None else "sweep"

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(d.size for d in self.dims)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def points(self) -> list[Point]:
        """Every point in C order of :attr:`shape`, its case validated (or its error kept)."""
        out = []
        for index in itertools.product(*(range(n) for n in self.shape)):
            over = {}
            for dim, i in zip(self.dims, index):
                for key, values in dim.values.items():
                    over[key] = values[i]
            point = Point(index=index, overrides=over)
            try:
                point.case = self.base.with_overrides(over)
            except CaseError as err:
                point.error = str(err)
            else:
                point.run_id = run_hash(point.case)
            out.append(point)
        return out


def run_hash(case: Case) -> str:
    """Identity of a run: the SHA-256 of every key of the validated case (16 hex digits).

    Two points with the same validated case are the same run, whatever the
    sweep file or the key order that produced them.
    """
    text = json.dumps(case.as_dict(), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# -------------------------------------------------------------------- parsing
def resolve_base(base: str, sweep_path: Path | None) -> Path:
    """The base case file: a path (absolute, from the working directory, from the
    sweep file's folder or one of its parents), else a shipped case name
    (``default``, ``table1/run01``, ...)."""
    p = Path(base)
    candidates = [p] if p.is_absolute() else [Path.cwd() / p]
    if sweep_path is not None and not p.is_absolute():
        candidates += [parent / p for parent in sweep_path.resolve().parents]
    shipped = SHIPPED_CASES
    candidates += [shipped / base, shipped / f"{base}.toml"]
    for c in candidates:
        if c.is_file():
            return c
    raise CaseError(f"base: no case file {base!r} (not a path, nor a shipped case in {shipped})")


def _flatten(where: str, table: dict, is_leaf) -> dict[str, Any]:
    """``{"physics": {"x": 1}}`` and ``{"physics.x": 1}`` alike -> ``{"physics.x": 1}``."""
    out = {}
    for key, value in table.items():
        if isinstance(value, dict) and not is_leaf(value) and "." not in key:
            for sub, v in value.items():
                if isinstance(v, dict) and not is_leaf(v):
                    raise CaseError(f"{where}.{key}.{sub}: expected a value, got a table")
                out[f"{key}.{sub}"] = v
        else:
            out[key] = value
    for key in out:
        try:
            split_key(key)
        except CaseError as err:
            raise CaseError(f"{where}.{err}") from None
    return out


def _is_range(value) -> bool:
    return isinstance(value, dict) and set(value) <= set(RANGE_KEYS) and bool(value)


def _scalar(x) -> bool:
    return isinstance(x, (int, float, str, bool))


def _values(where: str, value) -> list:
    """The values of one axis key: a list of scalars, or a range table."""
    if isinstance(value, dict):
        unknown = set(value) - set(RANGE_KEYS)
        if unknown:
            raise CaseError(f"{where}.{sorted(unknown)[0]}: unknown key (a range has {', '.join(RANGE_KEYS)})")
        for key in ("start", "stop", "num"):
            if key not in value:
                raise CaseError(f"{where}.{key}: missing (a range has start, stop, num [, scale])")
        start, stop, num = value["start"], value["stop"], value["num"]
        for key, x in (("start", start), ("stop", stop)):
            if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x):
                raise CaseError(f"{where}.{key}: expected a finite number, got {x!r}")
        if not isinstance(num, int) or isinstance(num, bool) or num < 1:
            raise CaseError(f"{where}.num: expected a positive integer, got {num!r}")
        scale = value.get("scale", "linear")
        if scale not in ("linear", "log"):
            raise CaseError(f"{where}.scale: must be linear or log, got {scale!r}")
        if scale == "log":
            if start <= 0 or stop <= 0:
                raise CaseError(f"{where}: scale = log needs start and stop > 0, got {start!r}, {stop!r}")
            return [float(x) for x in np.geomspace(start, stop, num)]
        return [float(x) for x in np.linspace(start, stop, num)]
    if not isinstance(value, list):
        raise CaseError(f"{where}: expected a list of values or a table {{start, stop, num}}, got {value!r}")
    if not value:
        raise CaseError(f"{where}: empty list")
    for i, x in enumerate(value):
        if not _scalar(x):
            raise CaseError(f"{where}[{i}]: axis values must be numbers, strings or booleans, got {x!r}")
    kinds = {("number" if isinstance(x, (int, float)) and not isinstance(x, bool) else type(x).__name__) for x in value}
    if len(kinds) > 1:
        raise CaseError(f"{where}: values of mixed types {value!r}")
    return list(value)


def _dim_name(key: str) -> str:
    return split_key(key)[1]


def _table(data: dict, key: str, defaults: dict) -> dict:
    given = data.get(key, {})
    if not isinstance(given, dict):
        raise CaseError(f"{key}: expected a table [{key}], got {given!r}")
    unknown = set(given) - set(defaults)
    if unknown:
        raise CaseError(f"{key}.{sorted(unknown)[0]}: unknown key (allowed: {', '.join(defaults)})")
    return {**defaults, **given}


def parse_sweep(text: str, path: Path | None = None, base_dir_path: Path | None = None) -> SweepSpec:
    """Validate a sweep file's text; see the module docstring for its keys.

    Raises
    ------
    CaseError
        One line naming the sweep-file key (``axes.physics.x``,
        ``zip.run.physics.y``, ``keep.runs``, ...) and the reason.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CaseError(f"not valid TOML ({err})") from None
    unknown = set(data) - set(TOP_KEYS)
    if unknown:
        raise CaseError(f"{sorted(unknown)[0]}: unknown key (allowed: {', '.join(TOP_KEYS)})")
    base = data.get("base")
    if not isinstance(base, str) or not base:
        raise CaseError(f"base: expected the base case's path or name, got {base!r}")
    if "description" in data and not isinstance(data["description"], str):
        raise CaseError(f"description: expected a string, got {data['description']!r}")

    raw_set = data.get("set", {})
    if not isinstance(raw_set, dict):
        raise CaseError(f"set: expected a table [set], got {raw_set!r}")
    overrides = _flatten("set", raw_set, lambda v: False)

    dims: list[Dimension] = []
    raw_axes = data.get("axes", {})
    if not isinstance(raw_axes, dict):
        raise CaseError(f"axes: expected a table [axes], got {raw_axes!r}")
    from ..io import check_axis_order

    for key, value in _flatten("axes", raw_axes, _is_range).items():
        values = _values(f"axes.{key}", value)
        # an axis is its dimension's coordinate; a zip group is indexed 0..n-1, its values in any order
        check_axis_order(f"axes.{key}", values, hint="; in another order, or repeated, as a zip group [zip.NAME]")
        dims.append(Dimension(_dim_name(key), {key: values}))
    raw_zip = data.get("zip", {})
    if not isinstance(raw_zip, dict):
        raise CaseError(f"zip: expected tables [zip.NAME], got {raw_zip!r}")
    for group, table in raw_zip.items():
        where = f"zip.{group}"
        if not isinstance(table, dict) or not table:
            raise CaseError(f"{where}: expected a table of keys with equal-length lists, got {table!r}")
        if not group.isidentifier():
            raise CaseError(f"{where}: the group name must be an identifier (it names a dimension)")
        values = {key: _values(f"{where}.{key}", v) for key, v in _flatten(where, table, _is_range).items()}
        lengths = {key: len(v) for key, v in values.items()}
        first = next(iter(lengths))
        for key, n in lengths.items():
            if n != lengths[first]:
                raise CaseError(f"{where}.{key}: has {n} values, {where}.{first} has {lengths[first]} (zip lengths must agree)")
        dims.append(Dimension(group, values, zipped=True))
    if not dims:
        raise CaseError("axes: no axis and no zip group (give [axes] or [zip.NAME])")

    seen: dict[str, str] = {}
    names: dict[str, str] = {}
    for dim in dims:
        label = f"zip.{dim.name}" if dim.zipped else "axes"
        for key in dim.keys:
            if key in seen:
                raise CaseError(f"{label}.{key}: also in {seen[key]} (a key varies along one dimension only)")
            if key in overrides:
                raise CaseError(f"{label}.{key}: also in [set]")
            seen[key] = label
        labels = [dim.name] + ([_dim_name(k) for k in dim.keys] if dim.zipped else [])
        for n in labels:
            if n in names and names[n] != label + dim.name:
                raise CaseError(f"{label}.{n}: the name {n!r} is taken by another dimension or coordinate")
            names[n] = label + dim.name

    keep = _table(data, "keep", KEEP_KEYS)
    if not isinstance(keep["runs"], bool):
        raise CaseError(f"keep.runs: expected true or false, got {keep['runs']!r}")
    run = _table(data, "run", RUN_KEYS)
    if not isinstance(run["retries"], int) or isinstance(run["retries"], bool) or run["retries"] < 0:
        raise CaseError(f"run.retries: expected a non-negative integer, got {run['retries']!r}")
    if not isinstance(run["linear_prediction"], bool):
        raise CaseError(f"run.linear_prediction: expected true or false, got {run['linear_prediction']!r}")
    if not isinstance(run["last"], (int, float)) or isinstance(run["last"], bool) or not 0 < run["last"] <= 1:
        raise CaseError(f"run.last: must lie in (0, 1], got {run['last']!r}")
    lin = _table(data, "linear", LINEAR_KEYS)
    kD = np.asarray(_values("linear.kD", lin["kD"]), dtype=float)
    if kD.size < 3 or (kD <= 0).any() or (np.diff(kD) <= 0).any():
        raise CaseError("linear.kD: needs at least 3 increasing values > 0")
    if not isinstance(lin["discrete"], bool):
        raise CaseError(f"linear.discrete: expected true or false, got {lin['discrete']!r}")

    base_path = resolve_base(base, path if path is not None else base_dir_path)
    try:
        base_case = load_case(base_path)
    except CaseError as err:
        raise CaseError(f"base ({base_path}): {err}") from None
    try:
        base_case = base_case.with_overrides(overrides)
    except CaseError as err:
        raise CaseError(f"set.{err}") from None
    return SweepSpec(
        path=path, text=text, base_path=base_path, base=base_case, overrides=overrides, dims=dims,
        keep_runs=keep["runs"], retries=run["retries"], last=float(run["last"]), linear_prediction=run["linear_prediction"], kD=kD, discrete=lin["discrete"],
    )


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (:func:`parse_sweep`); errors name the file and the key."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise CaseError(f"{path}: cannot read sweep file ({err.strerror})") from None
    try:
        return parse_sweep(text, path)
    except CaseError as err:
        raise CaseError(f"{path}: {err}") from None
