"""Invalid and malformed case files: one line naming the key and the reason.

Property-based (hypothesis): a valid case (cases/default.toml) gets one
defect -- a value of the wrong type, an unknown key or section, NaN/inf, a
zero, negative or out-of-range size, c outside (0, 1), inconsistent options,
a section that is not a table, a broken mode table, or text that is not
TOML -- and the loader must raise :class:`granpde.CaseError` whose message
is one line starting with the key (``section.key: reason``).  The bulk runs
in-process against :func:`granpde.load_case` and :func:`granpde.cli.main`
(exit status 2, nothing written); a handful of examples go through a real
``granpde run`` subprocess (no traceback, no output file).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import string
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from granpde import CaseError, load_case
from granpde.cli import main
from granpde.parameters import PARAMETERS, parse_override

from .conftest import CASES, RUNNERS

BASE_TEXT = (CASES / "default.toml").read_text()
BASE = tomllib.loads(BASE_TEXT)
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------- TOML out
def toml_value(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, str):
        return json.dumps(x)  # printable ASCII only (see TEXT): JSON and TOML basic strings agree
    if isinstance(x, list):
        return "[" + ", ".join(toml_value(v) for v in x) + "]"
    if isinstance(x, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in x.items()) + "}"
    raise TypeError(x)


def to_toml(data: dict) -> str:
    lines = []
    for section, entries in data.items():
        if not isinstance(entries, dict):
            lines.append(f"{section} = {toml_value(entries)}")
    for section, entries in data.items():
        if isinstance(entries, dict):
            lines.append(f"[{section}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in entries.items()]
    return "\n".join(lines) + "\n"


def test_writer_round_trips_the_base_case():
    assert tomllib.loads(to_toml(BASE)) == BASE


def with_value(section, key, value) -> dict:
    data = json.loads(json.dumps(BASE))
    data.setdefault(section, {})[key] = value
    return data


def case_error(text: str) -> str:
    """Load text as a case file; return the CaseError message (fails if none)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bad.toml"
        path.write_text(text)
        with pytest.raises(CaseError) as info:
            load_case(path)
    message = str(info.value)
    assert "\n" not in message and message.strip() == message and message
    return message


def assert_names(message: str, name: str, *reasons: str):
    assert message.startswith((f"{name}: ", f"{name}[")), message
    assert len(message) > len(name) + 4
    if reasons:
        assert any(r in message for r in reasons), message


# ---------------------------------------------------------------- strategies
TEXT = st.text(alphabet=string.ascii_letters + string.digits + " _-./", max_size=12)
FINITE = st.floats(allow_nan=False, allow_infinity=False, width=64)
NEGATIVE = st.floats(max_value=-5e-324, allow_nan=False, allow_infinity=False)  # -0.0 is a valid zero
SCALARS = st.one_of(st.booleans(), st.integers(-10**6, 10**6), FINITE, TEXT)
NON_SCALARS = st.one_of(st.lists(SCALARS, max_size=3), st.dictionaries(st.sampled_from("abcxyz"), SCALARS, max_size=2))
KEYS = [(s, k, p) for s, entries in PARAMETERS.items() for k, p in entries.items()]
FLOAT_KEYS = [(s, k) for s, k, p in KEYS if p.kind == "float"]


def wrong_type(kind):
    """Values a key of this kind must reject."""
    if kind == "float":
        return st.one_of(st.booleans(), TEXT, NON_SCALARS)
    if kind == "int":
        return st.one_of(st.booleans(), TEXT, NON_SCALARS, FINITE.filter(lambda x: not x.is_integer()))
    if kind == "bool":
        return st.one_of(st.integers(), FINITE, TEXT, NON_SCALARS)
    if kind == "str":
        return st.one_of(st.booleans(), st.integers(), FINITE, NON_SCALARS)
    if kind == "choice":
        return st.one_of(st.booleans(), st.integers(), FINITE, TEXT, NON_SCALARS)
    if kind == "modes":
        return st.one_of(st.booleans(), st.integers(), FINITE, TEXT, st.lists(SCALARS, min_size=1, max_size=2))
    raise AssertionError(kind)


@st.composite
def wrong_typed(draw):
    section, key, par = draw(st.sampled_from(KEYS))
    value = draw(wrong_type(par.kind))
    if par.kind == "choice":
        value = value if value not in par.choices else 123
    return section, key, value


# ------------------------------------------------------------------ loader
@SETTINGS
@given(wrong_typed())
@example(("physics", "compactness", "0.6"))
@example(("domain", "points", 64.5))
@example(("terms", "compression", 1))
@example(("closure", "model", "plugs"))
def test_wrong_type_names_the_key(bad):
    section, key, value = bad
    message = case_error(to_toml(with_value(section, key, value)))
    assert_names(message, f"{section}.{key}", "expected", "must be")


@SETTINGS
@given(st.sampled_from(FLOAT_KEYS), st.sampled_from([math.nan, math.inf, -math.inf]))
def test_nan_and_inf_are_refused(where, value):
    section, key = where
    message = case_error(to_toml(with_value(section, key, value)))
    assert_names(message, f"{section}.{key}", "must be finite")


# real-valued keys (an integer key refuses -0.5 as "expected an integer" first)
POSITIVE = [(s, k) for s, k, p in KEYS if p.kind != "int" and p.check is not None and p.check(-1.0) == "must be > 0"]


@SETTINGS
@given(st.sampled_from(POSITIVE), st.one_of(st.just(0.0), st.just(-0.0), NEGATIVE))
@example(("domain", "length_over_D"), 0.0)
@example(("physics", "grain_diameter"), -1e-4)
def test_zero_or_negative_sizes_are_refused(where, value):
    section, key = where
    message = case_error(to_toml(with_value(section, key, value)))
    assert_names(message, f"{section}.{key}", "must be > 0")


@SETTINGS
@given(st.integers(-10**9, 7))
def test_too_few_points_are_refused(n):
    message = case_error(to_toml(with_value("domain", "points", n)))
    assert_names(message, "domain.points", "must be >= 8")


OPEN_UNIT = st.one_of(st.one_of(NEGATIVE, st.just(0.0)), FINITE.filter(lambda x: x >= 1))


@SETTINGS
@given(st.sampled_from(["compactness", "max_compactness"]), OPEN_UNIT)
@example("compactness", 1.0)
@example("compactness", 0.0)
def test_compactness_outside_the_unit_interval(key, value):
    message = case_error(to_toml(with_value("physics", key, value)))
    assert_names(message, f"physics.{key}", "must lie in (0, 1)")


OUT_OF_RANGE = [
    ("physics", "gamma", FINITE.filter(lambda x: x < 1), "must be >= 1"),
    ("physics", "friction_angle_deg", st.one_of(st.one_of(NEGATIVE, st.just(0.0)), FINITE.filter(lambda x: x >= 90)), "must lie in (0, 90)"),
    ("physics", "surface_tension", NEGATIVE, "must be >= 0"),
    ("physics", "gravity", NEGATIVE, "must be >= 0"),
    ("initial", "noise_amplitude", NEGATIVE, "must be >= 0"),
    ("initial", "noise_seed", st.integers(max_value=-1), "must be >= 0"),
]


@SETTINGS
@given(st.data())
def test_other_ranges(data):
    section, key, values, reason = data.draw(st.sampled_from(OUT_OF_RANGE))
    message = case_error(to_toml(with_value(section, key, data.draw(values))))
    assert_names(message, f"{section}.{key}", reason)


@pytest.mark.parametrize("section, key, value, scale", [
    ("physics", "grain_diameter", 1e-170, "B_1 = "),      # B_1 = 0: ZeroDivisionError in the step limits
    ("physics", "compactness", 1e-300, "v_0 = "),         # c^2 = 0: ZeroDivisionError in B_1
    ("physics", "grain_density", 1e-300, "v_0 = "),       # v_0 = inf: LinAlgError in the eigenvalues
    ("physics", "mass_flow_rate", 1e300, "v_0 = "),
    ("physics", "p_atm", 1e-300, "B_1 = "),               # ran, on c_s = 1e-150 m/s
    ("domain", "length_over_D", 1e-300, "dz = L/N = "),   # ZeroDivisionError in the model
])
def test_derived_scales_beyond_float64_name_their_keys(section, key, value, scale):
    """Each value valid on its own, their combination out of float64's reach: one line naming the keys the
    scale is made of (it was a traceback, or a run on an underflowed scale)."""
    message = case_error(to_toml(with_value(section, key, value)))
    names = message.split(": ", 1)[0].split(", ")
    assert f"{section}.{key}" in names and scale in message, message


IDENT = st.from_regex(r"[a-z][a-z0-9_]{0,15}", fullmatch=True)


@SETTINGS
@given(st.sampled_from(list(PARAMETERS)), IDENT, SCALARS)
@example("physics", "tube_diametre", 0.01)
def test_unknown_key(section, key, value):
    if key in PARAMETERS[section]:
        key = key + "_x"
    message = case_error(to_toml(with_value(section, key, value)))
    assert_names(message, f"{section}.{key}", "unknown key")


@SETTINGS
@given(IDENT.filter(lambda s: s not in PARAMETERS), st.dictionaries(IDENT, SCALARS, max_size=2))
def test_unknown_section(section, entries):
    data = json.loads(json.dumps(BASE))
    data[section] = entries
    message = case_error(to_toml(data))
    assert_names(message, section, "unknown section")


@SETTINGS
@given(st.sampled_from(list(PARAMETERS)), st.one_of(SCALARS, st.lists(SCALARS, max_size=2)))
def test_section_that_is_not_a_table(section, value):
    data = {s: v for s, v in BASE.items() if s != section}
    data[section] = value
    message = case_error(to_toml(data))
    assert_names(message, section, "expected a table")


@SETTINGS
@given(st.lists(st.sampled_from(list(PARAMETERS)), unique=True))
def test_missing_sections_take_the_defaults(missing):
    """Not an error: every key has a default (the table), so a section may be left out
    (all of them: an empty file, refused by test_empty_case_file_is_an_error)."""
    data = {s: v for s, v in BASE.items() if s not in missing}
    assume(data)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "partial.toml"
        path.write_text(to_toml(data))
        case = load_case(path)
    for section in missing:
        for key, par in PARAMETERS[section].items():
            expected = par.default if par.kind != "float" or par.default is None else float(par.default)
            assert case.get(f"{section}.{key}") == expected


MODE_DEFECTS = st.one_of(
    st.tuples(st.just("field"), st.one_of(TEXT.filter(lambda s: s not in ("p", "v", "c")), st.integers())),
    st.tuples(st.just("n"), st.one_of(st.integers(max_value=-1), FINITE, st.booleans(), TEXT)),
    st.tuples(st.just("amplitude"), st.one_of(st.sampled_from([math.nan, math.inf, -math.inf]), TEXT, st.booleans())),
    st.tuples(st.just("phase"), st.one_of(st.sampled_from([math.nan, math.inf]), TEXT)),
    st.tuples(IDENT.filter(lambda s: s not in ("field", "n", "amplitude", "phase")), SCALARS),
)


@SETTINGS
@given(MODE_DEFECTS, st.integers(0, 1))
def test_broken_mode_table(defect, index):
    key, value = defect
    modes = [dict(m) for m in BASE["initial"]["modes"]]
    modes[index][key] = value
    message = case_error(to_toml(with_value("initial", "modes", modes)))
    assert_names(message, f"initial.modes[{index}].{key}")


INCONSISTENT = [
    ({"output.interval": 1.0, "output.t_end": 0.5}, "output.interval"),
    ({"domain.length": 0.5}, "domain.length"),  # length_over_D is in the base file too
    ({"closure.model": "plug_train", "physics.compactness": 0.64, "physics.max_compactness": 0.64}, "physics.compactness"),
    ({"closure.model": "plug_train", "physics.compactness": 0.63, "physics.max_compactness": 0.5}, "physics.compactness"),
    ({"initial.modes": [{"field": "c", "n": 1, "amplitude": 0.1}]}, "initial.modes[0].field"),
    ({"initial.modes": [{"field": "p", "n": 129, "amplitude": 0.1}]}, "initial.modes[0].n"),
    ({"solver.name": "leapfrog"}, "solver.name"),
]


@pytest.mark.parametrize("changes,name", INCONSISTENT, ids=[n for _, n in INCONSISTENT])
def test_inconsistent_options(changes, name):
    data = json.loads(json.dumps(BASE))
    for dotted, value in changes.items():
        section, key = dotted.split(".")
        data[section][key] = value
    message = case_error(to_toml(data))
    assert_names(message, name)


@SETTINGS
@given(st.integers(0, len(BASE_TEXT)), st.sampled_from(["=", "[", "]", "{", '"', "= =", "\n[physics]\n", "x", "\n1 = ", ","]))
@example(0, "[")
def test_broken_toml(pos, junk):
    text = BASE_TEXT[:pos] + junk + BASE_TEXT[pos:]
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        message = case_error(text)
        assert "bad.toml: not valid TOML (" in message and message.endswith(")")
    else:  # the junk happened to be valid TOML (e.g. inside a comment): still one clean outcome
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "ok.toml"
            path.write_text(text)
            try:
                load_case(path)
            except CaseError as err:
                assert "\n" not in str(err)


def test_unreadable_files(tmp_path):
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"[physics]\n\xff\xfe = 1\n")
    assert "not a UTF-8 text file" in case_error_path(binary)
    assert "cannot read case file" in case_error_path(tmp_path / "missing.toml")
    assert "cannot read case file" in case_error_path(tmp_path)


def case_error_path(path) -> str:
    with pytest.raises(CaseError) as info:
        load_case(path)
    assert "\n" not in str(info.value)
    return str(info.value)


@SETTINGS
@given(st.sampled_from(FLOAT_KEYS + [("domain", "points"), ("terms", "compression")]), st.sampled_from(["nan", "inf", "-1", "abc", '"x"', "[1, 2]", "true", "{a = 1}"]))
def test_bad_overrides(where, raw):
    section, key = where
    try:
        s, k, value = parse_override(f"{section}.{key}={raw}")
        load_case(CASES / "default.toml", {f"{s}.{k}": value})
    except CaseError as err:
        assert_names(str(err), f"{section}.{key}")
        assert "\n" not in str(err)
    else:  # only valid values may pass: -1 for a key that allows negatives, true for a bool
        assert PARAMETERS[section][key].check is None or raw == "true"


# ------------------------------------------------------------- granpde run
def run_main(text: str) -> tuple[int, str, list[str]]:
    """``granpde run bad.toml -o out.nc`` in-process: (status, stderr, files left)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bad.toml"
        path.write_text(text)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            status = main(["run", str(path), "-o", str(Path(tmp) / "out.nc"), "-q"])
        left = sorted(p.name for p in Path(tmp).iterdir() if p.name != "bad.toml")
    return status, err.getvalue(), left


@settings(max_examples=40, deadline=None)
@given(wrong_typed())
def test_run_exits_2_with_one_line_and_no_file(bad):
    section, key, value = bad
    text = to_toml(with_value(section, key, value))
    case_error(text)  # the loader refuses it (so main never starts a run)
    status, err, left = run_main(text)
    assert status == 2
    assert err.startswith("granpde: error: ") and err.count("\n") == 1, err
    assert f"{section}.{key}" in err
    assert left == []


@pytest.mark.parametrize("text", ["", "  \n\t\n", "# only a comment\n"], ids=["empty", "blank", "comment"])
def test_empty_case_file_is_an_error(text):
    assert "empty case file" in case_error(text)


SUBPROCESS_EXAMPLES = [
    ("[physics]\ncompactness = 1.5\n", "physics.compactness: must lie in (0, 1)"),
    ("[physics]\ngrain_diameter = nan\n", "physics.grain_diameter: must be finite"),
    ("[domain]\npoints = 0\n", "domain.points: must be >= 8"),
    ("[solver]\nname = 'rk4'\ndt = 1.0\n[domain]\npoints = 32\n", "solver.dt: 1 s exceeds the stability limit"),
    ("[output]\nt_end = 0.1\ninterval = 1.0\n", "output.interval: must not exceed"),
    ("[physics\ncompactness = 0.5\n", "not valid TOML"),
    # a default step beyond the stability limit (it ran, and blew up: exit 1), and an initial perturbation the
    # state cannot hold (a file with no state, exit 1): impossible values, refused naming the key
    ("[solver]\nname = 'rk4'\ndt_safety = 1.5\n[domain]\npoints = 32\n", "solver.dt_safety: 1.5 times the stability limit"),
    ("[physics]\ngrain_diameter = 1e-170\n", "physics.grain_diameter, physics.compactness, "),
    ("[domain]\npoints = 32\n[initial]\nmodes = [{field = 'p', n = 1, amplitude = 2.0}]\n",
     "initial.modes, initial.noise_amplitude: the initial state is not physical: pressure P = "),
]


@pytest.mark.parametrize("runner", RUNNERS)
@pytest.mark.parametrize("text,expected", SUBPROCESS_EXAMPLES, ids=[e.split(":")[0] for _, e in SUBPROCESS_EXAMPLES])
def test_granpde_run_subprocess(request, runner, tmp_path, text, expected):
    case = tmp_path / "bad.toml"
    case.write_text(text)
    r = request.getfixturevalue(runner)("run", case, "-o", tmp_path / "out.nc")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    # the step-limit check needs the compiled model: on a cold kernel cache the
    # note that it is being compiled comes first
    lines = [line for line in r.stderr.splitlines() if line != "granpde: compiling kernels (first run only)"]
    assert len(lines) == 1 and expected in lines[0], r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
