"""Every ``--json`` output is strict JSON (RFC 8259): no NaN or Infinity tokens, a missing number is null.

The commands checked here are the cheap ones that had a non-finite number to print: ``info`` with a term
switched off (an infinite step limit, printed as ``Infinity``), ``regime`` where nothing grows (``NaN``), and
``calibrate`` with held-out runs that have no growing mode (its keys kept)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from granpde.cli.common import JSON_NOTE, dumps_json, finite_json

from .conftest import CASES, ROOT, RUNNERS


def strict_loads(text: str):
    """``json.loads`` that refuses the NaN, Infinity and -Infinity tokens RFC 8259 does not have."""

    def refuse(token):
        raise ValueError(f"not JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def test_finite_json_nulls_every_non_finite_number():
    x = {"a": math.nan, "b": [1.0, math.inf, (-math.inf, 2)], "c": {"d": np.float64("nan"), "e": np.float32(1.5)},
         "f": np.array([1.0, np.nan]), "g": np.int64(3), "h": np.bool_(True), "i": "NaN", "j": None}
    got = finite_json(x)
    assert got == {"a": None, "b": [1.0, None, [None, 2]], "c": {"d": None, "e": 1.5}, "f": [1.0, None], "g": 3,
                   "h": True, "i": "NaN", "j": None}
    assert type(got["g"]) is int and type(got["h"]) is bool  # numpy scalars as Python ones
    assert strict_loads(dumps_json(x, indent=1)) == got
    # what a default= fallback returns is cleaned too (granpde sweep passes default=float)
    assert strict_loads(dumps_json({"x": object()}, default=lambda o: math.nan)) == {"x": None}


def test_write_json_is_strict_and_read_json_gives_back_nan(tmp_path):
    """granpde.jsonio: a results file is strict JSON (NaN, infinities, numpy NaN as null), written whole (no
    ``.part`` left); read back, null is NaN; a file written before with the NaN/Infinity tokens reads as it did."""
    from granpde.jsonio import read_json, write_json

    path = tmp_path / "r.json"
    write_json(path, {"a": math.nan, "b": [math.inf, 1.5, np.float64("-inf")], "c": {"d": np.nan, "e": "x"}})
    assert strict_loads(path.read_text()) == {"a": None, "b": [None, 1.5, None], "c": {"d": None, "e": "x"}}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]
    back = read_json(path)
    assert math.isnan(back["a"]) and math.isnan(back["b"][0]) and back["b"][1] == 1.5 and math.isnan(back["c"]["d"])
    assert read_json(path, null_as_nan=False)["a"] is None
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"a": math.nan, "b": math.inf, "c": None}))  # the former writers' tokens
    back = read_json(old)
    assert math.isnan(back["a"]) and back["b"] == math.inf and math.isnan(back["c"])


def test_write_json_is_atomic(tmp_path, monkeypatch):
    """granpde.jsonio.write_json: a write that breaks off (a full disk, a kill) leaves the file as it was, never half
    a file (the text goes to PATH.part first); a reader (a sweep's --resume) sees the old record or the new one."""
    import pathlib

    from granpde.jsonio import read_json, write_json

    path = tmp_path / "r.json"
    write_json(path, {"a": 1.0})
    original = pathlib.Path.write_text

    def broken(self, text, *args, **kwargs):
        original(self, text[: len(text) // 2], *args, **kwargs)
        raise OSError("no space left on device")

    monkeypatch.setattr(pathlib.Path, "write_text", broken)
    with pytest.raises(OSError, match="no space"):
        write_json(path, {"a": 2.0, "b": list(range(50))})
    monkeypatch.setattr(pathlib.Path, "write_text", original)
    assert read_json(path) == {"a": 1.0}


def _json_dumps_outside_print(tree) -> list[int]:
    """Lines of the ``json.dumps`` calls of a module that are not inside a ``print``/``log`` call and do not dump a
    subprocess's arguments (a name ``spec`` or ``kw``): text that may go to a file, directly or through a name."""
    import ast

    def is_dumps(node):
        return (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "dumps"
                and isinstance(node.func.value, ast.Name) and node.func.value.id == "json")

    def name_of(func):
        return func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else None

    allowed = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and name_of(node.func) in ("print", "log"):
            allowed |= {id(n) for n in ast.walk(node) if is_dumps(n)}
    return [n.lineno for n in ast.walk(tree) if is_dumps(n) and id(n) not in allowed
            and not (n.args and isinstance(n.args[0], ast.Name) and n.args[0].id in ("spec", "kw"))]


def test_benchmarks_write_their_results_through_the_shared_helper():
    """The guard for the next results file: no script in benchmarks/ writes json.dumps text to a file (they call
    granpde.jsonio.write_json or dumps_json, strict): every json.dumps left is printed or logged, or is the
    subprocess spec of the Dedalus and memory runs; ``text = json.dumps(...)`` then ``write_text(text)`` counts."""
    import ast

    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        text = path.read_text()
        assert "json.dump(" not in text, path.name
        assert _json_dumps_outside_print(ast.parse(text)) == [], path.name
    # the guard sees the three ways a results file was written before (session 13's writers)
    for src in ("Path(o).write_text(json.dumps(res, indent=1))", "text = json.dumps(res)\nPath(o).write_text(text)",
                "(out / 'x.json').write_text(json.dumps(res, default=float))"):
        assert _json_dumps_outside_print(ast.parse(src)) == [1], src
    assert _json_dumps_outside_print(ast.parse("print(json.dumps(res))\nlog(f'{json.dumps(s)}')\nw(json.dumps(spec))")) == []


def test_no_command_writes_json_but_through_the_shared_helper():
    """The guard for the next --json: in granpde/cli only common.py calls json.dump(s), and every --json help
    text carries the note."""
    from granpde.cli import build_parser

    for path in sorted((ROOT / "granpde" / "cli").glob("*.py")):
        text = path.read_text()
        if path.name != "common.py":
            assert "json.dump" not in text, path.name
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    with_json = []
    for name, parser in sub.choices.items():
        for action in parser._actions:
            if "--json" in action.option_strings:
                assert JSON_NOTE in action.help, name
                with_json.append(name)
    assert len(with_json) >= 10, with_json


@pytest.mark.parametrize("runner", RUNNERS)
def test_info_with_a_term_off_prints_null_for_its_infinite_limit(request, runner):
    r = request.getfixturevalue(runner)("info", CASES / "default.toml", "--set", "terms.pressure_diffusion=false", "--json")
    assert r.returncode == 0, r.stderr
    d = strict_loads(r.stdout)
    assert d["dt_limit_diffusion"] is None  # dz^2/(2 B_1) without the diffusion: infinite
    assert d["dt_limit_acoustic"] > 0


def test_regime_where_nothing_grows_prints_null(granpde_inproc):
    """Wall exponent 2 at run 1: the grain flux c v(c) rises with c, no wave grows and no W_c exists."""
    r = granpde_inproc("regime", CASES / "table1" / "run01.toml", "--set", "physics.wall_exponent=2", "--json")
    assert r.returncode == 0, r.stderr
    d = strict_loads(r.stdout)
    assert d["fastest"]["lambda_over_D"] is None and d["W_c"] is None
    assert d["fastest"]["growth"] < 0 and math.isfinite(d["v0"])


def test_calibrate_with_no_growing_mode_is_strict_json_with_the_issue_keys(granpde_inproc, tmp_path):
    """A fit whose constants let no wave grow at any Table 1 condition (wall exponent 2): every held-out
    prediction's lambda/D, celerity and error are null, and the keys the issue requires are there."""
    (tmp_path / "table1.csv").write_text((ROOT / "data" / "table1.csv").read_text())
    base = Path(CASES / "table1" / "run01.toml").as_posix()
    (tmp_path / "calib.toml").write_text(
        f'base_case = "{base}"\ndata = "table1.csv"\ngrid_points = 2\nstarts = 1\nmax_evaluations = 4\n'
        'celerity_min = -100.0\n[fixed]\n"physics.wall_exponent" = 2.0\n"physics.granular_pressure" = 2.0\n'
        '[free."physics.grain_viscosity"]\nmin = 100.0\nmax = 110.0\nscale = "log"\n'
    )
    r = granpde_inproc("calibrate", tmp_path / "calib.toml", "--train", "1,3,6,8", "--json")
    assert r.returncode == 0, r.stderr
    d = strict_loads(r.stdout)
    for key in ("params", "train", "predictions", "within_sigma", "n_heldout", "mean_abs_error_D"):
        assert key in d, key
    assert d["train"] == [1, 3, 6, 8] and d["n_heldout"] == 6 and d["within_sigma"] == 0
    assert d["mean_abs_error_D"] is None
    for p in d["predictions"]:
        assert set(p) >= {"run", "lambda_over_D", "measured", "sigma", "celerity_over_v0"}
        assert p["lambda_over_D"] is None and p["celerity_over_v0"] is None and p["measured"] > 0
