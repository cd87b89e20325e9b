"""The generated right-hand side: the fused loop (:func:`granpde.kernels._fused_body`) is the kernels' sum.

The fused ``rhs_local`` inlines the closures' and stencils' bodies into one loop; the reference is the
array form (each kernel called on whole arrays, ``_rhs_source(..., fused=False)``), run here by Python
with the compiled closure kernels (numpy's power differs from numba's in the last bit) and the
stencils' ``py_func``; the two agree bit for bit.
"""

import types

import numpy as np
import pytest
from numba import njit

from granpde import boundary, closures, load_case, stencils
from granpde.kernels import _rhs_source
from granpde.model import GranularFlowPDE

from .conftest import CASES, slow_except


def _python(module):
    """A module's numba functions as their Python functions."""
    return types.SimpleNamespace(**{k: getattr(v, "py_func", v) for k, v in vars(module).items()})


def reference_rhs_local(model):
    """``rhs_local`` of the array form, executed by Python (the stencils' ``py_func``, the compiled closures)."""
    src = _rhs_source(model.family, model.scheme, model.boundary, fused=False)
    src = src.replace("from numba import njit", "njit = lambda **_: (lambda f: f)")
    src = src.replace("from granpde import closures as _c, stencils as _s, boundary as _b", "")
    src = src.replace("from granpde import closures as _c, stencils as _s", "")
    ns = {"_c": closures, "_s": _python(stencils), "_b": boundary}
    exec(compile(src, "<reference rhs>", "exec"), ns)
    return ns["rhs_local"]


SCENES = {
    "paper": ("default.toml", {"domain.points": 64}),
    "plug_train": ("plug_train.toml", {"domain.points": 64}),
    "open_tube": ("open_tube.toml", {"domain.points": 64}),
    "spectral": ("default.toml", {"domain.points": 64, "numerics.scheme": "spectral"}),
}


def _scene_and_rough_state(scene):
    """A shipped scene's model and its initial state roughened by 1 %, with the grains rising in the first
    third of the tube (both upwind branches)."""
    name, overrides = SCENES[scene]
    model = GranularFlowPDE(load_case(CASES / name, overrides))
    u = model.initial_data()
    rng = np.random.default_rng(1)
    n = model.n_cells
    u[:, :n] *= 1.0 + 1e-2 * rng.standard_normal((u.shape[0], n))
    u[closures.I_V, : n // 3] *= -1.0
    return model, u


@pytest.mark.parametrize("scene", slow_except(list(SCENES), {"paper", "plug_train"}))
def test_fused_rhs_is_the_kernels_sum_to_rounding(scene):
    model, u = _scene_and_rough_state(scene)
    fused = model.kernels.rhs_local(u, model.prm, model.mult, model.dz)
    ref = reference_rhs_local(model)(u, model.prm, model.mult, model.dz)
    # the shipped module's powers are kernels._fast_powers' (within a few ulp of libm's pow; the v equation
    # cancels: 6.7e-13 of its largest term at the plug train's saturated state)
    scale = np.abs(ref).max(axis=1, keepdims=True)
    assert np.all(np.abs(fused - ref) <= 1e-11 * scale), (np.abs(fused - ref) / scale).max()


def _exact_powers_module(model):
    """The fused kernel module with libm's pow (``_rhs_source(fast_pow=False)``), compiled under its own name."""
    import hashlib

    from granpde.kernels import load_generated

    src = _rhs_source(model.family, model.scheme, model.boundary, fast_pow=False)
    assert "pow_fast" not in src and "for i in range(n):" in src
    return load_generated("granpde_test_exactpow_" + hashlib.sha1(src.encode()).hexdigest()[:16], src)


@pytest.mark.slow  # compiles a kernel variant of its own per scene (libm's pow in the fused loops)
@pytest.mark.parametrize("scene", ["paper", "plug_train", "open_tube"])
def test_fused_rhs_with_libm_powers_is_the_kernels_sum_bit_for_bit(scene):
    """The inliner itself: with libm's pow (no _fast_powers) the fused loop is the array form to the bit."""
    model, u = _scene_and_rough_state(scene)
    fused = _exact_powers_module(model).rhs_local(u, model.prm, model.mult, model.dz)
    ref = reference_rhs_local(model)(u, model.prm, model.mult, model.dz)
    assert np.array_equal(fused, ref), np.abs(fused - ref).max()


@pytest.mark.parametrize("scene", list(SCENES))
def test_the_shipped_scenes_are_fused(scene):
    """The inliner handles every term of these scenes: the fused body is generated, not the array fallback
    (which the bit-for-bit test above would compare with itself)."""
    from granpde import kernels

    name, overrides = SCENES[scene]
    model = GranularFlowPDE(load_case(CASES / name, overrides))
    body = kernels._fused_body(model.family, model.scheme, model.boundary == "open")  # raises if not inlinable
    assert "    for i in range(n):" in body
    assert _rhs_source(model.family, model.scheme, model.boundary) != _rhs_source(
        model.family, model.scheme, model.boundary, fused=False)
    if scene != "spectral":  # the spectral scheme's derivatives stay FFT arrays; every term is still inlined
        assert not any(f"_c.{t.kernel.__name__}(" in line for line in body for t in model.family.terms)


def test_a_kernel_the_inliner_does_not_handle_is_called():
    from granpde import kernels

    def odd(u, d1, du, d2, prm):
        for _ in range(1):
            pass
        return u[0]

    with pytest.raises(kernels._NotInlinable):
        kernels._inline_pointwise(odd, {"u": lambda r: f"u[{r}, i]"}, "_x_")


NEGATIVE = -0.5


def _negative_power(u, d1, du, d2, prm):
    return NEGATIVE**2 + u[0] ** NEGATIVE - NEGATIVE * 2


def test_inlined_constants_keep_their_sign_and_precedence():
    from granpde import kernels

    lines, expr = kernels._inline_pointwise(_negative_power, {"u": lambda r: f"u[{r}, i]"}, "_x_")
    assert not lines
    u = np.array([[3.0]])
    assert eval(expr, {"u": u, "i": 0}) == NEGATIVE**2 + 3.0**NEGATIVE - NEGATIVE * 2


@pytest.mark.slow  # compiles the parallel kernel module (solver.threads > 1)
@pytest.mark.parametrize("scene", ["paper", "plug_train"])
def test_parallel_rhs_is_the_serial_one_bit_for_bit(scene):
    """The fused loops as prange loops (solver.threads > 1): the same arithmetic per element, the same bits."""
    from granpde.kernels import compile_kernels

    name, overrides = SCENES[scene]
    model = GranularFlowPDE(load_case(CASES / name, {**overrides, "domain.points": 200}))
    par = compile_kernels(model.family, model.scheme, model.boundary, parallel=True)
    assert par.__name__ != model.kernels.__name__ and "prange(n)" in open(par.__file__).read()
    u = model.initial_data()
    rng = np.random.default_rng(2)
    u *= 1.0 + 1e-2 * rng.standard_normal(u.shape)
    u[closures.I_V, :70] *= -1.0
    for fn in ("rhs_local", "rhs"):
        a = getattr(model.kernels, fn)(u, model.prm, model.mult, model.dz)
        b = getattr(par, fn)(u, model.prm, model.mult, model.dz)
        assert np.array_equal(a, b), (fn, np.abs(a - b).max())
    assert not np.array_equal(par.rhs_local(u[:, ::-1].copy(), model.prm, model.mult, model.dz), a)


def test_repeated_powers_are_computed_once_per_element_where_that_is_the_same():
    """kernels._share_powers: a power repeated in a loop's one-line statements becomes one temporary before
    its first use, unless an input changes in between or it sits in an if; the lines keep their meaning."""
    from granpde.kernels import _share_powers

    body = [
        "    for i in range(n):",
        "        a = 1.0",
        "        x[i] = (1.0 + u[0, i]) ** (1.0 / g) * 2.0",
        "        y[i] = -(1.0 + u[0, i]) ** (1.0 / g) * c",   # shared with the line above
        "        b = u[1, i] ** 3.0",
        "        b = b + 1.0",                                # changes an input of the next one: not shared
        "        z[i] = b ** 3.0 + u[1, i] ** 3.0",           # u[1, i] ** 3.0 is shared with b's line
        "        w[i] = u[2, i] ** u[2, i] ** 2.0",           # nested powers: not merged textually
        "        q[i] = u[2, i] ** 2.0",
        "        if a > 0.0:",
        "            r[i] = u[0, i] ** 0.5",                  # inside an if: left alone
        "        s[i] = u[0, i] ** 0.5",
        "        e = v[i] ** 2.0",
        "        v[i] = e + 1.0",                             # the array it reads changes: not shared
        "        f = v[i] ** 2.0",
    ]
    got = _share_powers(body)
    text = "\n".join(got)
    assert got[:3] == ["    for i in range(n):", "        a = 1.0", "        _pw0 = (1.0 + u[0, i]) ** (1.0 / g)"]
    assert "x[i] = _pw0 * 2.0" in text and "y[i] = -_pw0 * c" in text
    assert "b = _pw1" in text and "z[i] = b ** 3.0 + _pw1" in text
    assert "r[i] = u[0, i] ** 0.5" in text and "s[i] = u[0, i] ** 0.5" in text
    assert "w[i] = u[2, i] ** u[2, i] ** 2.0" in text or "_pw2" in text
    assert "e = v[i] ** 2.0" in text and "f = v[i] ** 2.0" in text
    # every statement means what it meant, the temporaries substituted back
    import ast

    def expand(lines):
        env = {}
        out = []
        for line in lines:
            s = line.strip()
            if s.startswith("_pw"):
                name, expr = s.split(" = ", 1)
                env[name] = expr
                continue
            for name, expr in sorted(env.items(), key=lambda kv: -len(kv[0])):
                s = s.replace(name, f"({expr})")
            out.append(s)
        return out

    before = [ast.dump(ast.parse(s.strip())) for s in body[1:] if not s.strip().startswith("if")]
    after = [ast.dump(ast.parse(s)) for s in expand(got[1:]) if not s.startswith("if")]
    assert before == after


def test_loop_invariant_powers_become_pow_fast_and_keep_their_meaning():
    """kernels._fast_powers: a power whose exponent the loop does not change (constants, prm[k], names set
    before the loop or once in it to such an expression) is _s.pow_fast with a plan made before the loop;
    literal exponents, exponents the loop changes and lines outside loops are left alone."""
    import ast

    from granpde.kernels import _fast_powers

    lines = [
        "    g = prm[3]",
        "    y0 = u[0, 0] ** g",                                   # not in a loop
        "    for i in range(n):",
        "        t_2 = 1.0/prm_3",                                 # assigned once, invariant (sympy's CSE)
        "        a = (1.0 + u[0, i]) ** (1.0 / prm[3])  # air",
        "        b = u[1, i] ** t_2 + u[2, i] ** g",
        "        c = u[1, i] ** 2.0 + u[1, i]**(-2)",               # literal exponents
        "        k = u[2, i]",
        "        d = u[0, i] ** k",                                # the loop assigns k
        "        if a > 0.0:",
        "            e = u[0, i] ** (1.0 / prm[3])",               # in an if: still a statement of the loop
    ]
    got = _fast_powers(lines)
    text = "\n".join(got)
    assert got[1] == "    y0 = u[0, 0] ** g"
    plans = {ln.split(" = ", 1)[0].strip(): ln.split("pow_plan(", 1)[1][:-1] for ln in got if "pow_plan(" in ln}
    assert sorted(plans.values()) == ["1.0 / prm[3]", "1.0 / prm_3", "g"]
    assert got.index("    for i in range(n):") > max(got.index(ln) for ln in got if "pow_plan(" in ln)
    assert "# air" in text and "        c = u[1, i] ** 2.0 + u[1, i]**(-2)" in got
    assert "d = u[0, i] ** k" in text
    assert text.count("_s.pow_fast(") == 4

    # each rewritten statement is the original with pow_fast(x, plan) for x ** e
    def restore(line):
        for name, expo in plans.items():
            line = line.replace(f", {name})", f", ({expo}))")
        return line.replace("_s.pow_fast(", "_pow(")

    class Back(ast.NodeTransformer):
        def visit_Call(self, node):
            self.generic_visit(node)
            if isinstance(node.func, ast.Name) and node.func.id == "_pow":
                return ast.BinOp(left=node.args[0], op=ast.Pow(), right=node.args[1])
            return node

    body = [ln.replace("** t_2", "** (1.0/prm_3)") for ln in lines[3:] if not ln.strip().startswith("if")]
    out = [ln for ln in got if ln.startswith("        ") and not ln.strip().startswith("if")]
    assert [ast.dump(ast.parse(ln.split("  #")[0].strip())) for ln in body] == [
        ast.dump(Back().visit(ast.parse(restore(ln).split("  #")[0].strip()))) for ln in out]


def test_powers_whose_exponent_a_nested_loop_or_a_long_statement_changes_stay_powers():
    """What the loop assigns is read from the loop parsed as a whole: a nested loop's target and a
    statement over two lines (which do not parse line by line) change the exponent, so their powers stay
    ``**`` (hoisted, k would be undefined before the loop and e the value from before it)."""
    from granpde.kernels import _fast_powers

    lines = [
        "    e = 2.5",
        "    for i in range(n):",
        "        for k in range(3):",
        "            a[i] += u[0, i] ** k",
        "        e = max(u[1, i],",
        "                0.5)",
        "        b[i] = u[0, i] ** e",
        "        c[i] = u[0, i] ** prm[2]",
    ]
    got = _fast_powers(lines)
    assert "            a[i] += u[0, i] ** k" in got and "        b[i] = u[0, i] ** e" in got
    assert [ln for ln in got if "pow_plan(" in ln] == ["    _fp0 = _s.pow_plan(prm[2])"]
    # a loop that does not parse as a block is left as it is
    broken = ["    for i in range(n):", "        a[i] = (u[0, i] ** prm[2]"]
    assert _fast_powers(broken) == broken


@njit(cache=True)
def _libm_pow(xs, e):
    out = np.empty(xs.size)
    for i in range(xs.size):
        out[i] = xs[i] ** e
    return out


@pytest.mark.parametrize("e", [1 / 1.4, 1 - 1 / 1.4, 0.5, -1.7, 2.0, 20.0, -2.0, 3.0, 0.0, 2.5, 65.0])
def test_pow_fast_is_libm_pow_within_its_bound(e):
    """stencils.pow_fast: near x = 1 (the series) within 1 ulp of x ** e, integral e within |e| ulp, the
    rest (and every special value, and a subnormal result of a negative power) libm's pow itself."""
    from granpde.stencils import POW_SERIES_REACH, pow_fast, pow_plan

    rng = np.random.default_rng(3)
    plan = pow_plan(e)
    near = 1.0 + (2.0 * rng.random(4000) - 1.0) * POW_SERIES_REACH
    far = np.concatenate([rng.random(500) * 3.0, 1.0 + POW_SERIES_REACH * (1.0 + rng.random(200))])
    # 1e160 ** -2 is the subnormal 1e-320 (1e160 ** 2 overflows: its reciprocal would be 0)
    special = np.array([0.0, -0.0, 1.0, np.inf, np.nan, -2.0, 1e-300, 1e300, 1e160, 1e16])
    integral = e == np.floor(e) and abs(e) <= 64
    bound = max(abs(e), 1.0) if integral else 1.0
    for xs, exact in ((near, not integral and abs(e) > 2.0), (far, not integral), (special, not integral)):
        want = _libm_pow(xs, e)  # numba's **, libm's pow (numpy's array power differs in the last bit)
        got = np.array([pow_fast(x, plan) for x in xs])
        same = np.isnan(want) == np.isnan(got)
        assert same.all()
        ok = ~np.isnan(want)
        if exact:
            assert np.array_equal(got[ok], want[ok])
        else:
            fin = ok & np.isfinite(want) & (want != 0.0)
            assert np.all(got[ok & ~fin] == want[ok & ~fin])
            assert np.all(np.abs(got[fin] - want[fin]) <= bound * np.spacing(np.abs(want[fin])))
    if not integral and abs(e) <= 2.0:
        assert plan[0] == 2.0  # the series (|e| <= 2, not integral)


@pytest.mark.slow  # a process of its own (~3 s), and the spectral kernel module compiled there if not cached
def test_a_run_without_numbas_extensions_imports_rocket_fft_only_for_a_kernel_that_calls_an_fft():
    """kernels.defer_numba_extensions (what ``granpde run`` calls): numba loads no extension by itself, and
    load_generated imports rocket_fft for a module whose source calls an FFT (the spectral scheme), which
    then compiles and runs; the plug train's kernels load without it."""
    import subprocess
    import sys

    code = f"""
import sys
import numpy as np
from granpde.kernels import defer_numba_extensions
defer_numba_extensions()
from granpde import load_case
from granpde.model import GranularFlowPDE
m = GranularFlowPDE(load_case({str(CASES / 'plug_train.toml')!r}, {{'domain.points': 64}}))
m.kernels.rhs(m.initial_data(), m.prm, m.mult, m.dz)
assert 'rocket_fft' not in sys.modules
m = GranularFlowPDE(load_case({str(CASES / 'default.toml')!r}, {{'domain.points': 64, 'numerics.scheme': 'spectral'}}))
assert 'rocket_fft' in sys.modules
assert np.all(np.isfinite(m.kernels.rhs(m.initial_data(), m.prm, m.mult, m.dz)))
print('ok')
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]



# ------------------------------------------------ the kernel module's name remembered (model._memo_key)
def _memo_scene(tmp_path, monkeypatch, overrides=None):
    from granpde import kernels, model

    monkeypatch.setenv("GRANPDE_CACHE_DIR", str(tmp_path))  # an empty kernel cache
    monkeypatch.setattr(kernels, "_LOADED", {})  # and no module loaded from another one yet
    scene = GranularFlowPDE(load_case(CASES / "plug_train.toml", {"domain.points": 16, **(overrides or {})}))
    return kernels, model, scene


def test_a_remembered_kernel_module_is_loaded_without_generating_its_source(tmp_path, monkeypatch):
    """The second kernel_module of a family finds the module's name under its memo key: the same
    module (the same source), without _rhs_source; a remembered name whose file is not the source its
    name hashes (edited) is not used: the source is generated again."""
    kernels, model, scene = _memo_scene(tmp_path, monkeypatch)
    first = scene.kernels
    key = model._memo_key(scene.family, scene.scheme, scene.boundary, False)
    assert key is not None and model._memo_path(key).read_text().strip() == first.__name__
    assert first.__name__ == kernels.compile_kernels(scene.family, scene.scheme, scene.boundary).__name__
    real = kernels._rhs_source
    calls = []

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(kernels, "_rhs_source", counted)
    kernels._LOADED.pop(first.__name__)
    again = model.kernel_module(scene.family, scene.scheme, scene.boundary)
    assert again.__name__ == first.__name__ and not calls
    # the file under the remembered name no longer its name's source: generated again, and rewritten
    path = tmp_path / f"{first.__name__}.py"
    path.write_text(path.read_text() + "\nX = 1\n")
    kernels._LOADED.pop(first.__name__)
    third = model.kernel_module(scene.family, scene.scheme, scene.boundary)
    assert calls and third.__name__ == first.__name__ and not hasattr(third, "X")


def test_the_memo_key_changes_with_everything_the_source_depends_on(tmp_path, monkeypatch):
    """Another scheme, boundary, parallel flag, family (a switched-off term), Python, or the text of
    any module of the package: another key; a family function from outside the package (a ufunc, a
    function of another module), or a lambda: no key (the source is generated)."""
    import dataclasses
    import shutil
    from pathlib import Path

    kernels, model, scene = _memo_scene(tmp_path, monkeypatch)
    fam, key = scene.family, model._memo_key
    base = key(fam, scene.scheme, "periodic", False)
    assert base == key(closures.family(scene.case), scene.scheme, "periodic", False)  # no addresses in it
    other = GranularFlowPDE(load_case(CASES / "plug_train.toml", {"domain.points": 16, "terms.wall_stress": False}))
    keys = {base, key(fam, "upwind1", "periodic", False), key(fam, scene.scheme, "open", False),
            key(fam, scene.scheme, "periodic", True), key(other.family, scene.scheme, "periodic", False)}
    assert len(keys) == 5
    monkeypatch.setattr(model.sys, "version", model.sys.version + " (another)")
    assert key(fam, scene.scheme, "periodic", False) not in keys
    monkeypatch.setattr(model.sys, "version", model.sys.version.removesuffix(" (another)"))
    # one changed byte in any module of the package directory: parameters.py (which closures' constants
    # come from), closures.py, kernels.py, and run.py (which the generator does not read: a conservative key)
    here = model._HERE
    for name in ("parameters.py", "closures.py", "kernels.py", "run.py"):
        copy = tmp_path / f"pkg_{name}"
        shutil.copytree(here, copy, ignore=shutil.ignore_patterns("__pycache__"))
        (copy / name).write_text((copy / name).read_text() + "\n# changed\n")
        monkeypatch.setattr(model, "_HERE", copy)
        assert key(fam, scene.scheme, "periodic", False) not in keys, name
    monkeypatch.setattr(model, "_HERE", Path(here))
    assert key(fam, scene.scheme, "periodic", False) == base
    for func in (np.sin, _python):  # a ufunc; a function of another module (this one)
        outside = dataclasses.replace(fam.terms[0], kernel=func)
        assert key(dataclasses.replace(fam, terms=[outside, *fam.terms[1:]]), scene.scheme, "periodic", False) is None
    # a lambda, even one of the physics module (no name identifies its source)
    anon = eval("lambda u, prm: u[0]", vars(closures))
    assert anon.__module__ == "granpde.closures"
    lam = dataclasses.replace(fam.terms[0], weight=anon)
    assert key(dataclasses.replace(fam, terms=[lam, *fam.terms[1:]]), scene.scheme, "periodic", False) is None


def test_the_memo_never_stops_a_model_an_editor_file_or_a_read_only_cache(tmp_path, monkeypatch):
    """An editor's lock file in the package (``.#closures.py``, a dangling link) is not a module of the key;
    an unreadable module gives no key; a memo that cannot be written leaves the model built (review s7)."""
    import shutil
    from pathlib import Path

    kernels, model, scene = _memo_scene(tmp_path, monkeypatch)
    fam, key = scene.family, model._memo_key
    base = key(fam, scene.scheme, "periodic", False)
    copy = tmp_path / "pkg"
    shutil.copytree(model._HERE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / ".#closures.py").symlink_to("someone@host.4242:1700000000")
    monkeypatch.setattr(model, "_HERE", copy)
    assert key(fam, scene.scheme, "periodic", False) == base
    (copy / "zz_broken.py").symlink_to(copy / "missing.py")  # not hidden, not a file: skipped too
    assert key(fam, scene.scheme, "periodic", False) == base
    real_read = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda p: (_ for _ in ()).throw(PermissionError(13, "denied", str(p)))
                        if p.name == "run.py" else real_read(p))
    assert key(fam, scene.scheme, "periodic", False) is None
    monkeypatch.setattr(Path, "read_bytes", real_read)
    monkeypatch.setattr(model, "_HERE", Path(model.__file__).parent)
    model._memo_path(base).unlink()
    real_write = Path.write_text

    def read_only(p, *a, **k):
        if "granpde_rhs_memo_" in p.name:
            raise PermissionError(30, "Read-only file system", str(p))
        return real_write(p, *a, **k)

    monkeypatch.setattr(Path, "write_text", read_only)
    kernels._LOADED.clear()
    again = model.kernel_module(fam, scene.scheme, scene.boundary)
    assert again.__name__ == scene.kernels.__name__ and not model._memo_path(base).exists()
    assert not list(tmp_path.glob("granpde_rhs_memo_*.tmp"))
