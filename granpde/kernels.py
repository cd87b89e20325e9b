"""Code generation and the on-disk kernel cache.

The right-hand side is generated as Python source listing exactly the terms
the case switches on (a switched-off term is absent from the compiled code),
written to an on-disk module named by the hash of its text and of the physics
and stencil sources, and compiled by numba with ``cache=True``: a second run of
the same scene loads machine code from disk instead of compiling it.

Only the right-hand side is generated; the solver loops that must call it
(numba cannot cache a function that receives a dispatcher) are static
templates, real Python files in :mod:`granpde.templates`, appended to the
generated kernel module (:data:`KERNEL_TEMPLATES`) or loaded next to it by
:func:`load_companion`.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import inspect
import math
import os
import re
import sys
import textwrap
import threading
from importlib import resources
from pathlib import Path

from . import closures, stencils
from .closures import I_V

__all__ = ["cache_dir", "compile_kernels", "load_companion", "load_generated", "template"]

_HERE = Path(__file__).parent

#: held while a module's source is generated (the rhs here, the analytic Jacobian in
#: :mod:`granpde.jacobian`) and while a generated module is written and imported.  CPython 3.11.0-3.11.7
#: can raise "SystemError: AST constructor recursion depth mismatch" when two threads build ASTs at once
#: (python/cpython#106905, fixed in 3.11.8), as in-process (threaded) dask workers generating their
#: kernels do; and two threads writing the same new module raced on its temporary file
_AST_LOCK = threading.RLock()


def cache_dir() -> Path:
    """Where generated kernels live (``$GRANPDE_CACHE_DIR`` or ``~/.cache/granpde``)."""
    root = os.environ.get("GRANPDE_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "granpde"
    )
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _rhs_source(family: closures.Family, scheme: str, boundary: str = "periodic", fused: bool = True,
                parallel: bool = False, fast_pow: bool = True) -> str:
    """Source of ``rhs(state, prm, mult, dz)`` for the family's enabled terms.

    ``fused``: one loop over the cells with the kernels' bodies inlined (:func:`_fused_body`); else
    (the reference, and the fallback) the kernels called on whole arrays.  ``parallel``: the fused
    loops as numba ``prange`` loops (``rhs_local`` compiled with ``parallel=True``; the same arithmetic
    per element, so the same bits); periodic only, and the array form stays serial.  ``boundary = "open"``:
    the periodic body becomes ``_cells`` (evaluated on the state padded with ghost cells,
    :mod:`granpde.boundary`, and returning the face fluxes too) and ``rhs_local`` crops it to the
    cells and adds the time derivatives of the boundary-flux integrals (:func:`_open_source`).
    ``fast_pow``: the fused loops' powers with a loop-invariant exponent as :func:`granpde.stencils.pow_fast`
    (:func:`_fast_powers`; within ~1 ulp of libm's ``pow``, not the same bits).
    """
    is_open = boundary == "open"
    body = None
    if fused:
        try:
            body = _share_powers(_fused_body(family, scheme, is_open))
            if fast_pow:
                body = _fast_powers(body)
        except _NotInlinable:
            body = None
    parallel = parallel and body is not None and not is_open
    if parallel:  # every fused loop writes only its own element (the faces' loop, then the cells')
        body = [line.replace("for i in range(n):", "for i in prange(n):") for line in body]
    lines = [
        "import numpy as np",
        "from numba import njit, prange" if parallel else "from numba import njit",
        "from granpde import closures as _c, stencils as _s" + (", boundary as _b" if is_open else ""),
        "",
        f"N_EXTRA = {2 if is_open else 0}  # state columns after the cells (granpde.boundary)",
        "",
        "",
        "@njit(cache=True, parallel=True)" if parallel else "@njit(cache=True)",
        "def _cells(u, prm, mult, dz):" if is_open else "def rhs_local(u, prm, mult, dz):",
        '    """du/dt without the forcing (the forcing may couple the whole domain)."""',
        "    n = u.shape[1]",
    ]
    lines += body if body is not None else _array_body(family, scheme, is_open)
    if is_open:
        lines.extend(_open_source(family))
        force = f"    _c.{family.forcing.__name__}(u[:, :n], out[:, :n], prm)" if family.forcing is not None else "    pass"
        force = "    n = u.shape[1] - N_EXTRA\n" + force
    else:
        lines.append("    return out")
        force = f"    _c.{family.forcing.__name__}(u, out, prm)" if family.forcing is not None else "    pass"
    lines += ["", "", "@njit(cache=True)", "def rhs(u, prm, mult, dz):", "    out = rhs_local(u, prm, mult, dz)",
              force, "    return out",
              "", "", "@njit(cache=True)", "def rhs_split(u, prm, mult, dz):",
              '    """(du/dt, rhs_local): both, for solvers that also need the unforced tendency."""',
              "    local = rhs_local(u, prm, mult, dz)", "    out = local.copy()", force, "    return out, local"]
    return "\n".join(lines) + "\n"


def _array_derivative_lines(family: closures.Family, scheme: str, needs) -> list[str]:
    """Lines filling the derivative arrays ``d1``, ``du``, ``d2`` (n_fields, n) the terms read."""
    nf = len(family.fields)
    lines = []
    for arr in ("d1", "du", "d2"):
        if any(a == arr for a, _ in needs):
            lines.append(f"    {arr} = np.zeros(({nf}, n))")
        else:
            lines.append(f"    {arr} = out  # unused by the enabled terms")
    if scheme == "spectral":
        # one forward transform per field read, one inverse per distinct
        # derivative (spectrally the advective and centred d1 coincide)
        for row in sorted({row for _, row in needs}):
            lines.append(f"    uh{row} = np.fft.rfft(u[{row}])")
    done = {}
    for arr, row in needs:
        if scheme == "spectral":
            kind = "d2" if arr == "d2" else "d1"
            if (kind, row) in done:
                lines.append(f"    _s.row_set({arr}, {row}, {done[kind, row]}[{row}])")
                continue
            done[kind, row] = arr
            op = "_s.spectral_d2_hat" if kind == "d2" else "_s.spectral_d1_hat"
            lines.append(f"    _s.row_set({arr}, {row}, {op}(uh{row}, n, dz))")
        elif arr == "d1" or (arr == "du" and scheme == "centred"):
            lines.append(f"    _s.row_set({arr}, {row}, _s.d1_centred(u[{row}], dz))")
        elif arr == "du":
            lines.append(f"    _s.row_set({arr}, {row}, _s.d1_{scheme}(u[{row}], u[{I_V}], dz))")
        else:
            lines.append(f"    _s.row_set({arr}, {row}, _s.d2_centred(u[{row}], dz))")
    return lines


def _array_body(family: closures.Family, scheme: str, is_open: bool) -> list[str]:
    """Body lines of the reference ``rhs_local``/``_cells``: each kernel called on whole arrays."""
    nf = len(family.fields)
    needs = sorted({need for term in family.terms for need in term.needs})
    lines = [f"    out = np.zeros(({nf}, n))"] + _array_derivative_lines(family, scheme, needs)
    for term in family.terms:
        expr = f"_c.{term.kernel.__name__}(u, d1, du, d2, prm)"
        if term.filtered:
            expr = f"_s.apply_multiplier({expr}, mult)"
        if term.weight is not None:
            expr = f"_c.{term.weight.__name__}(u, prm) * {expr}"
        lines.append(f"    _s.row_add(out, {term.field}, {expr}, 1.0)  # {term.name}")
    if family.flux_terms:
        lines.extend(_flux_source(family, is_open))
    return lines


def _flux_source(family: closures.Family, is_open: bool = False) -> list[str]:
    """Lines of the flux-form terms: face states, fluxes, conservative differences.

    Face j + 1/2: rows in ``family.upwind_faces`` are reconstructed upwind of
    the face-averaged grain speed (:func:`granpde.stencils.face_upwind3`), the
    others averaged; ``gf`` holds the face gradients.  Each distinct flux is
    evaluated and differenced once.
    """
    nf = len(family.fields)
    lines = [f"    uf = np.empty(({nf}, n))", f"    gf = np.empty(({nf}, n))"]
    for row in range(nf):
        if row not in family.upwind_faces:
            lines.append(f"    _s.row_set(uf, {row}, _s.face_average(u[{row}]))")
    for row in family.upwind_faces:
        lines.append(f"    _s.row_set(uf, {row}, _s.face_upwind3(u[{row}], uf[{I_V}]))")
    if is_open and family.upwind_faces:
        lines.append(f"    _b.outlet_faces(uf, u, prm, {tuple(family.upwind_faces)!r})")
    if any(term.faces == "average" for term in family.flux_terms):
        lines.append(f"    ua = np.empty(({nf}, n))  # every row averaged onto the faces")
        lines += [f"    _s.row_set(ua, {row}, _s.face_average(u[{row}]))" for row in range(nf)]
    for row in range(nf):
        lines.append(f"    _s.row_set(gf, {row}, _s.face_gradient(u[{row}], dz))")
    if is_open and _diffusive(family):
        lines.append("    _b.outlet_gradients(gf, prm)")
    done = set()
    for term in family.flux_terms:
        name, label = term.flux.__name__, flux_label(term)
        if label not in done:
            if term.faces == "cells":
                lines.append(f"    F_{label} = _s.face_average(_c.{name}(u, gf, prm))  # evaluated on the cells")
            else:
                lines.append(f"    F_{label} = _c.{name}({'ua' if term.faces == 'average' else 'uf'}, gf, prm)")
            lines.append(f"    div_{label} = _s.face_divergence(F_{label}, dz)")
            done.add(label)
        expr = f"div_{label}"
        if term.weight is not None:
            expr = f"_c.{term.weight.__name__}(u, prm) * {expr}"
        lines.append(f"    _s.row_add(out, {term.field}, {expr}, -1.0)  # {term.name} (flux form)")
    return lines


def _diffusive(family: closures.Family) -> bool:
    """Whether a flux reads the compactness gradient (``physics.grain_diffusivity``): then the open tube's free
    exits set that gradient on the outlet face (:func:`granpde.boundary.outlet_gradients`)."""
    return any(term.flux is closures.flux_grain_diffusion for term in family.flux_terms)


def flux_label(term: closures.FluxTerm) -> str:
    """The name of a flux term's face flux in generated code: its function's, with the face state
    (:attr:`granpde.closures.FluxTerm.faces`) appended unless it is the family's reconstruction."""
    name = term.flux.__name__
    return name if term.faces == "reconstructed" else f"{name}_{term.faces}"


def _open_source(family: closures.Family) -> list[str]:
    """Lines closing ``_cells`` and the open tube's ``rhs_local``.

    ``rhs_local`` pads the cells with the ghosts of :func:`granpde.boundary.pad_open`,
    evaluates ``_cells`` there, keeps the cells, and sets the derivatives of
    the extra columns: the air-mass and grain fluxes on the inlet face (padded
    face 1) and the outlet face (padded face N + 1), and d tau/dt = 1.
    """
    from . import boundary

    air, grain = boundary.conserved_fluxes(family)
    names = list(dict.fromkeys(air + grain))
    zero = "np.zeros(u.shape[1])"
    lines = ["    return out, (" + ", ".join([f"F_{name}" for name in names] or [zero]) + ("," if len(names) <= 1 else "") + ")"]
    lines += [
        "",
        "",
        "@njit(cache=True)",
        "def rhs_local(u, prm, mult, dz):",
        '    """du/dt of the cells and of the boundary-flux integrals, without the forcing."""',
        "    n = u.shape[1] - N_EXTRA",
        "    w = _b.pad_open(u, prm, dz)",
        "    cells, fluxes = _cells(w, prm, mult, dz)",
        "    out = np.zeros(u.shape)",
        "    for r in range(u.shape[0]):  # the cells (element loops: no shape-error path)",
        "        for j in range(n):",
        "            out[r, j] = cells[r, j + 2]",
        f"    out[{closures.I_V}, n] = 1.0  # the inlet clock",
    ]
    for row, group in ((closures.I_P, air), (closures.I_C, grain)):
        for j, name in enumerate(names):
            if name in group:
                lines.append(f"    out[{row}, n] += fluxes[{j}][1]  # {name}, inlet face")
                lines.append(f"    out[{row}, n + 1] += fluxes[{j}][n + 1]  # {name}, outlet face")
    lines.append("    return out")
    return lines


# ----------------------------------------------------------- the fused rhs
# numba types and compiles every function a kernel module calls once per module that calls it
# (and re-optimises the linked callees in each entry point): a rhs that calls ~15 kernels and
# stencils cost ~4 s of a cold first run.  The fused rhs inlines, at the source level, the
# kernels' and stencils' own bodies into one loop over the cells (one over the faces for flux
# terms), so that there is one function to compile.  The arithmetic of every element is the
# kernels' (same expression trees, evaluated per element instead of per array), so the result is
# bit-identical to calling the kernels; what cannot be inlined (a kernel with other statements,
# the spectral scheme's FFTs, the plug-length filter) is evaluated as an array before the loop.
class _NotInlinable(Exception):
    """A kernel whose body the source-level inliner does not handle (it is then called)."""


_MATH_MODULES = {"np", "math"}


def _function_ast(func) -> ast.FunctionDef:
    py = getattr(func, "py_func", func)
    try:
        node = ast.parse(textwrap.dedent(inspect.getsource(py))).body[0]
    except (OSError, TypeError, SyntaxError) as err:  # no source (built in the interpreter, a C function)
        raise _NotInlinable(str(err)) from None
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]  # the docstring
    node.body = body
    return node


def _int_constant(node, glb) -> int:
    if isinstance(node, ast.Constant) and type(node.value) is int:
        return node.value
    if isinstance(node, ast.Name) and type(glb.get(node.id)) is int:
        return glb[node.id]
    raise _NotInlinable(ast.unparse(node))


class _Inliner(ast.NodeTransformer):
    """Rewrites a kernel's expressions for one point of the fused loop.

    ``rows``: array parameter -> ``f(row) -> source`` (a row of an (n_fields, N) array at the
    point); ``vectors``: array parameter -> ``f(index source) -> source`` (the 1-D arrays of a
    stencil, indexed by its own offsets); ``scalars``: parameter -> name; ``local``: the kernel's locals,
    renamed with ``prefix``.  ``prm[K]`` keeps ``prm`` (the constants vector) with ``K`` as a literal.
    """

    def __init__(self, func, rows=None, vectors=None, scalars=None, prefix="_", index_names=()):
        self.glb = getattr(func, "py_func", func).__globals__
        self.rows, self.vectors, self.scalars = rows or {}, vectors or {}, scalars or {}
        self.prefix, self.local, self.index_names = prefix, {}, set(index_names)

    def expr(self, node) -> str:
        return ast.unparse(self.visit(node))

    def visit_Subscript(self, node):
        base = node.value
        if not isinstance(base, ast.Name):
            raise _NotInlinable(ast.unparse(node))
        if base.id == "prm":
            return ast.parse(f"prm[{_int_constant(node.slice, self.glb)}]", mode="eval").body
        if base.id in self.rows:
            return ast.parse(self.rows[base.id](_int_constant(node.slice, self.glb)), mode="eval").body
        if base.id in self.vectors:
            return ast.parse(self.vectors[base.id](self.expr(node.slice)), mode="eval").body
        raise _NotInlinable(ast.unparse(node))

    def visit_Name(self, node):
        if node.id in self.local:
            return ast.Name(self.local[node.id], ast.Load())
        if node.id in self.scalars:
            return ast.Name(self.scalars[node.id], ast.Load())
        if node.id in self.index_names:
            return node
        value = self.glb.get(node.id)
        if type(value) in (int, float) and math.isfinite(value):
            if math.copysign(1.0, value) < 0:  # a unary minus: precedence kept by ast.unparse (-x ** 2 is -(x ** 2))
                return ast.UnaryOp(ast.USub(), ast.Constant(-value))
            return ast.Constant(value)
        raise _NotInlinable(node.id)

    def visit_Call(self, node):
        f = node.func
        if not (isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in _MATH_MODULES
                and self.glb.get(f.value.id) is not None and not node.keywords):
            raise _NotInlinable(ast.unparse(node))
        node.args = [self.visit(a) for a in node.args]
        return node

    def generic_visit(self, node):
        allowed = (ast.BinOp, ast.UnaryOp, ast.Constant, ast.Compare, ast.BoolOp, ast.IfExp, ast.operator,
                   ast.unaryop, ast.cmpop, ast.boolop, ast.Load, ast.Tuple)
        if not isinstance(node, allowed):
            raise _NotInlinable(type(node).__name__)
        return super().generic_visit(node)

    def bind(self, name: str) -> str:
        self.local[name] = f"{self.prefix}{name}"
        return self.local[name]


def _inline_pointwise(func, rows, prefix) -> tuple[list[str], str]:
    """(statements, expression) of a pointwise kernel (``name = ...`` lines, then ``return ...``) at a point."""
    node = _function_ast(func)
    params = [a.arg for a in node.args.args]
    tr = _Inliner(func, rows={p: rows[p] for p in params if p in rows}, prefix=prefix)
    lines = []
    *stmts, last = node.body
    for stmt in stmts:
        if not (isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name)):
            raise _NotInlinable(ast.unparse(stmt))
        value = tr.expr(stmt.value)
        lines.append(f"{tr.bind(stmt.targets[0].id)} = {value}")
    if not isinstance(last, ast.Return) or last.value is None:
        raise _NotInlinable("no final return")
    return lines, tr.expr(last.value)


def _inline_stencil(func, arrays, target, prefix, hoisted: dict) -> list[str]:
    """Statements setting ``target`` to a stencil's value at point ``i``.

    The stencil is ``n = x.size; out = np.empty(n); [name = scalar ...]; for i in range(n): ... out[i] = ...;
    return out``.  Its scalar set-up lines go to ``hoisted`` (before the loop, shared between calls), its
    loop body is returned with ``out[i] = e`` as ``target = e``.
    """
    node = _function_ast(func)
    fname = getattr(func, "__name__", "f")
    tr = _Inliner(func, vectors=arrays, scalars={"dz": "dz", "n": "n"}, prefix=prefix, index_names=("i",))
    *setup, loop, ret = node.body
    if not (isinstance(loop, ast.For) and isinstance(loop.target, ast.Name) and loop.target.id == "i"
            and isinstance(ret, ast.Return) and isinstance(ret.value, ast.Name) and ret.value.id == "out"):
        raise _NotInlinable(fname)
    for stmt in setup:
        if not (isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name)):
            raise _NotInlinable(ast.unparse(stmt))
        name, text = stmt.targets[0].id, ast.unparse(stmt.value)
        if name == "n" or name == "out":  # the loop's n is the row's size; out is the target
            continue
        value = tr.expr(stmt.value)
        key = f"_{fname}_{name}"
        if hoisted.setdefault(key, value) != value:
            raise _NotInlinable(f"{fname}: {text}")
        tr.scalars[name] = key

    def block(stmts, depth):
        out = []
        pad = "    " * depth
        for stmt in stmts:
            if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
                tgt = stmt.targets[0]
                value = tr.expr(stmt.value)
                if (isinstance(tgt, ast.Subscript) and isinstance(tgt.value, ast.Name) and tgt.value.id == "out"
                        and isinstance(tgt.slice, ast.Name) and tgt.slice.id == "i"):
                    out.append(f"{pad}{target} = {value}")
                elif isinstance(tgt, ast.Name) and tgt.id not in ("i", "n"):
                    out.append(f"{pad}{tr.local.get(tgt.id) or tr.bind(tgt.id)} = {value}")
                else:
                    raise _NotInlinable(ast.unparse(stmt))
            elif isinstance(stmt, ast.If):
                out.append(f"{pad}if {tr.expr(stmt.test)}:")
                out += block(stmt.body, depth + 1)
                if stmt.orelse:
                    out.append(f"{pad}else:")
                    out += block(stmt.orelse, depth + 1)
            else:
                raise _NotInlinable(ast.unparse(stmt))
        return out

    return block(loop.body, 0)


def _fused_body(family: closures.Family, scheme: str, is_open: bool) -> list[str]:
    """Body lines of the fused ``rhs_local`` (periodic) or ``_cells`` (open) after ``n = u.shape[1]``.

    Raises :class:`_NotInlinable` when the face reconstruction does not fit the one-loop form.
    """
    nf = len(family.fields)
    needs = sorted({need for term in family.terms for need in term.needs})
    cell = {"u": lambda r: f"u[{r}, i]"}
    # which terms inline: a term whose kernel does not, or a filtered one, is an array (and so
    # are then the derivatives it reads)
    plan = []
    for k, term in enumerate(family.terms):
        try:
            if term.filtered:
                raise _NotInlinable("filtered")
            probe = {a: (lambda r, a=a: f"{a}_{r}") for a in ("d1", "du", "d2")}
            _inline_pointwise(term.kernel, {**cell, **probe}, f"_t{k}_")
            plan.append(True)
        except _NotInlinable:
            plan.append(False)
    arrays = scheme == "spectral" or not all(plan)
    deriv = {a: (lambda r, a=a: f"{a}[{r}, i]") if arrays else (lambda r, a=a: f"{a}_{r}") for a in ("d1", "du", "d2")}
    pre = [f"    out = np.empty(({nf}, n))"]
    hoisted: dict[str, str] = {}
    point: list[str] = []  # the cell loop's statements (indented by 2 levels later)
    if arrays:
        pre += _array_derivative_lines(family, scheme, needs)
    else:
        for arr, row in needs:
            if arr == "d1" or (arr == "du" and scheme == "centred"):
                func, rows = stencils.d1_centred, {"u": lambda _, r=row: f"u[{r}, {_}]"}
            elif arr == "du":
                func = getattr(stencils, f"d1_{scheme}")
                rows = {"u": lambda _, r=row: f"u[{r}, {_}]", "vel": lambda _: f"u[{I_V}, {_}]"}
            else:
                func, rows = stencils.d2_centred, {"u": lambda _, r=row: f"u[{r}, {_}]"}
            point += _inline_stencil(func, rows, f"{arr}_{row}", f"_{arr}{row}_", hoisted)
    # pointwise terms
    contrib: dict[int, list[tuple[str, str, str]]] = {f: [] for f in range(nf)}  # (sign, expression, term)
    for k, (term, inline) in enumerate(zip(family.terms, plan, strict=True)):
        if inline:
            lines, expr = _inline_pointwise(term.kernel, {**cell, **deriv}, f"_t{k}_")
            point += lines
        else:
            call = f"_c.{term.kernel.__name__}(u, d1, du, d2, prm)"
            if term.filtered:
                call = f"_s.apply_multiplier({call}, mult)"
            pre.append(f"    T{k} = {call}  # {term.name}")
            expr = f"T{k}[i]"
        if term.weight is not None:
            expr = f"({_weight(term.weight, f'_w{k}_', pre, point, f'W{k}')}) * ({expr})"
        contrib[term.field].append(("1.0", expr, term.name))
    # flux terms: face values and fluxes on the faces, their divergence in the cell loop
    if family.flux_terms:
        if I_V in family.upwind_faces:
            raise _NotInlinable("the upwind reconstruction reads the face speed")
        pre += [f"    uf = np.empty(({nf}, n))", f"    gf = np.empty(({nf}, n))"]
        kinds = {flux_label(term): term for term in family.flux_terms}
        names = list(kinds)
        averaged = any(term.faces == "average" for term in family.flux_terms)
        if averaged:
            pre.append(f"    ua = np.empty(({nf}, n))  # the upwind rows averaged onto the faces")
        pre += [f"    F_{name} = np.empty(n)" for name in names]
        faces = []
        for row in range(nf):
            if row not in family.upwind_faces:
                faces += _inline_stencil(stencils.face_average, {"u": lambda _, r=row: f"u[{r}, {_}]"},
                                         f"uf[{row}, i]", f"_fa{row}_", hoisted)
        for row in family.upwind_faces:
            faces += _inline_stencil(stencils.face_upwind3, {"u": lambda _, r=row: f"u[{r}, {_}]",
                                     "vel": lambda _: f"uf[{I_V}, {_}]"}, f"uf[{row}, i]", f"_fu{row}_", hoisted)
            if averaged:
                faces += _inline_stencil(stencils.face_average, {"u": lambda _, r=row: f"u[{r}, {_}]"},
                                         f"ua[{row}, i]", f"_fc{row}_", hoisted)
        for row in range(nf):
            faces += _inline_stencil(stencils.face_gradient, {"u": lambda _, r=row: f"u[{r}, {_}]"},
                                     f"gf[{row}, i]", f"_fg{row}_", hoisted)
        fluxes, after = [], []
        for name in names:
            term = kinds[name]
            func = term.flux
            try:
                if term.faces == "cells":  # (F(u_i) + F(u_{i+1}))/2: face_average's expression of the cell values
                    la, ea = _inline_pointwise(func, {"uf": lambda r: f"u[{r}, i]"}, f"_f_{name}_a_")
                    lb, eb = _inline_pointwise(func, {"uf": lambda r: f"u[{r}, (i + 1) % n]"}, f"_f_{name}_b_")
                    fluxes += la + lb + [f"F_{name}[i] = 0.5 * (({ea}) + ({eb}))"]
                    continue
                up = term.faces != "average"
                face = {"uf": lambda r, up=up: f"uf[{r}, i]" if up or r not in family.upwind_faces else f"ua[{r}, i]",
                        "gf": lambda r: f"gf[{r}, i]"}
                lines, expr = _inline_pointwise(func, face, f"_f_{name}_")
                fluxes += lines + [f"F_{name}[i] = {expr}"]
            except _NotInlinable:
                if term.faces == "average":
                    raise  # ua holds only the upwind rows here: the array form
                call = f"_c.{func.__name__}(uf, gf, prm)"
                after.append(f"    F_{name} = " + (f"_s.face_average({call.replace('(uf,', '(u,')})" if term.faces == "cells" else call))
        loops = ["    for i in range(n):"] + [f"        {s}" for s in faces]
        if is_open and family.upwind_faces:
            loops.append(f"    _b.outlet_faces(uf, u, prm, {tuple(family.upwind_faces)!r})")
            if _diffusive(family):
                loops.append("    _b.outlet_gradients(gf, prm)")
            if fluxes:
                loops.append("    for i in range(n):")
        loops += [f"        {s}" for s in fluxes] + after
        done = set()
        for k, term in enumerate(family.flux_terms):
            name = flux_label(term)
            if name not in done:
                point += _inline_stencil(stencils.face_divergence, {"flux": lambda idx, m=name: f"F_{m}[{idx}]"},
                                         f"div_{name}", f"_fd_{name}_", hoisted)
                done.add(name)
            expr = f"div_{name}"
            if term.weight is not None:
                expr = f"({_weight(term.weight, f'_v{k}_', pre, point, f'V{k}')}) * ({expr})"
            contrib[term.field].append(("-1.0", expr, f"{term.name} (flux form)"))
    else:
        loops = []
    body = pre + [f"    {name} = {value}" for name, value in hoisted.items()] + loops
    body.append("    for i in range(n):")
    body += [f"        {s}" for s in point]
    for f in range(nf):
        body.append(f"        a{f} = 0.0")
        # row_add's out[row, i] += sign * x[i]: the same sum, in the same order
        body += [f"        a{f} += {sign} * ({expr})  # {name}" for sign, expr, name in contrib[f]]
        body.append(f"        out[{f}, i] = a{f}")
    return body


def _share_powers(body: list[str]) -> list[str]:
    """The fused loops' repeated powers computed once per element (the same ``pow`` call, so the same bits).

    Inlined kernels repeat subexpressions (the plug train's ``(1 + uf_p)**(1/gamma)`` in two air fluxes,
    ``(1 + p)**(1 - 1/gamma)`` in two pressure terms), and numba's ``**`` is a call to libm's ``pow``
    that LLVM does not merge: at N = 256 ``pow`` was ~20 % of a Rosenbrock step, and sharing those two cut
    the rhs from 17.8 to 14.5 us (docs/benchmarks.md, issue 17 session 5).  Per ``for`` loop: a power
    (without a power inside it) that occurs in two or more of the loop's one-line statements (not inside
    an ``if``), whose inputs no statement from its first to its last occurrence assigns, becomes
    ``_pwK = <power>`` just before its first occurrence; each line is checked to parse to the
    original with those powers replaced (else it is left as it was).
    """
    out: list[str] = []
    k = 0
    i = 0
    while i < len(body):
        out.append(body[i])
        if not body[i].strip().startswith("for i in "):
            i += 1
            continue
        indent = body[i][: len(body[i]) - len(body[i].lstrip())] + "    "
        j = i + 1
        while j < len(body) and body[j].startswith(indent):
            j += 1
        loop, k = _share_loop_powers(body[i + 1 : j], indent, k)
        out += loop
        i = j
    return out


def _fast_powers(lines: list[str]) -> list[str]:
    """Every loop's powers with a loop-invariant, non-literal exponent as :func:`granpde.stencils.pow_fast`.

    ``A ** B`` in a ``for`` loop's one-line statements, B made of constants, ``prm[k]`` and names the
    loop does not assign (``1.0 / prm[3]``, ``prm_15``), becomes ``_s.pow_fast(A, _fpK)`` with
    ``_fpK = _s.pow_plan(B)`` just before the loop: the plug train's three ``pow`` calls per cell were
    ~60 % of its right-hand side (docs/benchmarks.md, issue 17 session 6).  Not the same bits as libm's
    ``pow`` (within ~1 ulp near x = 1, |e| ulp for an integral e: :func:`granpde.stencils.pow_fast`).
    Powers with a literal exponent (``u2**(-2)``, ``x ** 2.0``) are left to numba and LLVM.
    """
    out: list[str] = []
    k = 0
    i = 0
    while i < len(lines):
        head = lines[i]
        m = re.match(r"^(\s*)for (\w+) in p?range\(", head)
        if not m:
            out.append(head)
            i += 1
            continue
        indent = m.group(1)
        j = i + 1
        while j < len(lines) and (lines[j].startswith(indent + " ") or not lines[j].strip()):
            j += 1
        body = lines[i + 1 : j]
        # what the loop assigns, from the whole loop parsed at once: a nested loop's target or a statement
        # over several lines is seen too (line by line they do not parse); a loop that does not parse
        # as a block is left as it is
        try:
            block = ast.parse(textwrap.dedent("\n".join([head] + body)))
        except SyntaxError:
            out += lines[i:j]
            i = j
            continue
        assigned: set[str] = set()
        count: dict[str, int] = {}
        for node in ast.walk(block):
            targets = list(getattr(node, "targets", []))
            if isinstance(node, (ast.AugAssign, ast.AnnAssign, ast.For, ast.comprehension, ast.NamedExpr)):
                targets.append(node.target)
            for target in targets:
                for name in _target_names(target):
                    assigned.add(name)
                    count[name] = count.get(name, 0) + 1
        plans: dict[str, str] = {}
        # names the loop assigns once, to an invariant expression (sympy's ``t_2 = 1.0/prm_3``): their
        # expression is the plan's exponent (the same value, computed before the loop)
        once: dict[str, ast.expr] = {}
        for line in body:
            try:
                tree = ast.parse(line.strip())
            except SyntaxError:
                continue
            stmt = tree.body[0] if len(tree.body) == 1 else None
            if (isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name)
                    and not line.startswith(indent + "     ")):
                once[stmt.targets[0].id] = stmt.value

        def invariant(node) -> bool:
            if isinstance(node, ast.Constant):
                return isinstance(node.value, (int, float))
            if isinstance(node, ast.Name):
                if node.id not in assigned:
                    return True
                return count.get(node.id) == 1 and node.id in once and invariant(once[node.id])
            if isinstance(node, ast.Subscript):
                return (isinstance(node.value, ast.Name) and node.value.id == "prm" and "prm" not in assigned
                        and isinstance(node.slice, ast.Constant))
            if isinstance(node, ast.UnaryOp):
                return invariant(node.operand)
            if isinstance(node, ast.BinOp):
                return invariant(node.left) and invariant(node.right)
            return False

        def _expand(node):
            """The exponent with the loop's invariant names replaced by their expressions."""

            class Sub(ast.NodeTransformer):
                def visit_Name(self, name):
                    if name.id in assigned:
                        return ast.copy_location(_expand(once[name.id]), name)
                    return name

            import copy

            return Sub().visit(copy.deepcopy(node))

        class Swap(ast.NodeTransformer):
            def visit_BinOp(self, node):
                self.generic_visit(node)
                e = node.right
                if (isinstance(node.op, ast.Pow) and invariant(e)
                        and any(isinstance(x, (ast.Name, ast.Subscript)) for x in ast.walk(e))):
                    key = ast.unparse(_expand(e))
                    if key not in plans:
                        plans[key] = f"_fp{k + len(plans)}"
                    return ast.Call(func=ast.Attribute(value=ast.Name(id="_s", ctx=ast.Load()), attr="pow_fast",
                                                       ctx=ast.Load()),
                                    args=[node.left, ast.Name(id=plans[key], ctx=ast.Load())], keywords=[])
                return node

        new = []
        for line in body:
            code, sep, comment = line.partition("  # ")
            if "**" not in code:
                new.append(line)
                continue
            try:
                tree = ast.parse(code.strip())
            except SyntaxError:
                new.append(line)
                continue
            before = len(plans)
            tree = Swap().visit(tree)
            if len(plans) == before and ast.unparse(tree) == ast.unparse(ast.parse(code.strip())):
                new.append(line)
                continue
            pad = code[: len(code) - len(code.lstrip())]
            new.append(pad + ast.unparse(tree) + (sep + comment if sep else ""))
        out += [f"{indent}{name} = _s.pow_plan({key})" for key, name in plans.items()]
        k += len(plans)
        out.append(head)
        out += new
        i = j
    return out


def _powers(node) -> list:
    """The powers (``**``) in an expression that contain no other power."""
    found = []
    for sub in ast.walk(node):
        if isinstance(sub, ast.BinOp) and isinstance(sub.op, ast.Pow):
            if not any(isinstance(x, ast.BinOp) and isinstance(x.op, ast.Pow) for x in ast.walk(sub) if x is not sub):
                found.append(sub)
    return found


def _share_loop_powers(lines: list[str], indent: str, k: int) -> tuple[list[str], int]:
    simple = {}  # line index -> parsed statement (one-line assignments at the loop's own level)
    for n, line in enumerate(lines):
        if line.startswith(indent + " ") or not line.strip():
            continue  # inside a nested block
        try:
            tree = ast.parse(line.strip())
        except SyntaxError:
            continue
        if len(tree.body) == 1 and isinstance(tree.body[0], (ast.Assign, ast.AugAssign)):
            simple[n] = tree.body[0]
    where: dict[str, list[int]] = {}
    text: dict[str, str] = {}
    for n, stmt in simple.items():
        for node in _powers(stmt.value):
            key = ast.dump(node)
            where.setdefault(key, []).append(n)
            text[key] = ast.unparse(node)
    assigned = {}  # line index -> the names and subscripts it assigns (every line of the loop)
    for n, line in enumerate(lines):
        names = set()
        try:
            tree = ast.parse(line.strip())
            for node in ast.walk(tree):
                for target in getattr(node, "targets", []) + ([node.target] if isinstance(node, ast.AugAssign) else []):
                    names |= _target_names(target)
        except SyntaxError:
            names.add("*")  # a block header: assume it may assign anything
        assigned[n] = names
    new = list(lines)
    inserts: dict[int, list[str]] = {}
    for key, at in where.items():
        if len(at) < 2:
            continue
        node = ast.parse(text[key], mode="eval").body
        reads = {x.id for x in ast.walk(node) if isinstance(x, ast.Name)}
        first, last = at[0], at[-1]
        # the occurrences' own lines may assign a name the power reads only after reading it (a += ...), but
        # nothing in between (nor the first line, for the later ones) may change an input
        if any(("*" in assigned[n] or assigned[n] & reads) for n in range(first, last)):
            continue
        name = f"_pw{k}"
        ok = []
        for n in sorted(set(at)):
            candidate = new[n].replace(text[key], name)
            want = _replaced(simple[n], key, name)
            try:
                got = ast.dump(ast.parse(candidate.strip()).body[0])
            except SyntaxError:
                got = None
            if got != want:
                break
            ok.append((n, candidate))
        else:
            for n, candidate in ok:
                new[n] = candidate
                simple[n] = ast.parse(candidate.strip()).body[0]
            inserts.setdefault(first, []).append(f"{indent}{name} = {text[key]}")
            k += 1
    out = []
    for n, line in enumerate(new):
        out += inserts.get(n, [])
        out.append(line)
    return out, k


def _target_names(target) -> set:
    """The variables an assignment target writes: a name, or the array of a subscript (not its index)."""
    if isinstance(target, ast.Name):
        return {target.id}
    if isinstance(target, (ast.Subscript, ast.Attribute, ast.Starred)):
        return _target_names(target.value)
    if isinstance(target, (ast.Tuple, ast.List)):
        return set().union(*(_target_names(t) for t in target.elts))
    return {"*"}


def _replaced(stmt, key: str, name: str) -> str:
    """ast.dump of a statement with every power whose dump is ``key`` replaced by the name."""

    class Swap(ast.NodeTransformer):
        def visit_BinOp(self, node):
            if ast.dump(node) == key:
                return ast.Name(id=name, ctx=ast.Load())
            return self.generic_visit(node)

    import copy

    return ast.dump(Swap().visit(copy.deepcopy(stmt)))


def _weight(func, prefix, pre, point, array_name) -> str:
    """A term's local weight at the point: inlined, or an array evaluated before the loop."""
    try:
        lines, expr = _inline_pointwise(func, {"u": lambda r: f"u[{r}, i]"}, prefix)
    except _NotInlinable:
        pre.append(f"    {array_name} = _c.{func.__name__}(u, prm)")
        return f"{array_name}[i]"
    point += lines
    return expr


#: template line after which a template's text is used (above it: names for linters)
TEMPLATE_MARKER = "# --- template ---"
#: templates appended to every generated kernel module
KERNEL_TEMPLATES = ("stepper",)


def template(name: str) -> str:
    """The text of ``granpde/templates/NAME.py`` after its marker line."""
    text = resources.files("granpde.templates").joinpath(f"{name}.py").read_text()
    return "\n\n" + text.split(TEMPLATE_MARKER + "\n", 1)[1].lstrip("\n")


def _source_hash() -> str:
    h = hashlib.sha1()
    for mod in ("closures.py", "stencils.py", "kernels.py", "boundary.py"):
        h.update((_HERE / mod).read_bytes())
    for name in KERNEL_TEMPLATES:
        h.update(template(name).encode())
    return h.hexdigest()[:12]


_LOADED: dict[str, object] = {}


#: what in a generated module's source calls an FFT in compiled code (numpy.fft directly, or a stencil that does)
FFT_MARKERS = ("fft", "apply_multiplier", "spectral_d1_hat", "spectral_d2_hat")


def defer_numba_extensions() -> None:
    """Skip numba's loading of every installed extension (entry points ``numba_extensions``) in this process.

    numba imports them all on its first compilation or cache load; here that is rocket_fft (numpy.fft in
    compiled code), ~45 ms of every ``granpde run`` start-up although only the spectral scheme, the
    plug-length filter and ETDRK4 use it (docs/benchmarks.md, issue 17 session 6).  After this call
    :func:`load_generated` imports rocket_fft itself for a module whose source calls an FFT
    (:data:`FFT_MARKERS`).  For the command line (:func:`granpde.cli.entry`, ``granpde run``), not for a
    library user's process, whose own numba code may need other extensions.
    """
    from numba.core import entrypoints

    entrypoints._already_initialized = True


def write_atomic(path: Path, text: str) -> None:
    """Write ``path`` through a temporary file of this process and thread and ``os.replace``: a reader (another
    process or thread) sees the old file or the whole new one, never a part."""
    tmp = path.with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load_generated(name: str, src: str):
    """Import generated source as module ``name`` from the kernel cache directory.

    The file is (re)written atomically when missing or different, so that
    numba's ``cache=True`` finds its machine code next to it on the next run;
    modules are kept per process.  A source that calls an FFT (:data:`FFT_MARKERS`) has rocket_fft
    imported first (numba's FFT support; numba loads it by itself unless :func:`defer_numba_extensions`).
    """
    if name in _LOADED:
        return _LOADED[name]
    with _AST_LOCK:  # one thread writes and imports a module; the others then find it loaded
        if name in _LOADED:
            return _LOADED[name]
        if any(marker in src for marker in FFT_MARKERS):
            import rocket_fft  # noqa: F401  (registers numpy.fft for numba)
        path = cache_dir() / f"{name}.py"
        if not path.exists() or path.read_text() != src:
            write_atomic(path, src)
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        _LOADED[name] = module
        return module


def load_companion(model, prefix: str, names: str, name: str):
    """Template ``name`` loaded as a module that imports ``names`` from the model's kernel module.

    For solver loops that call the compiled right-hand side (numba cannot
    cache a function that receives it as an argument): the template's text is
    prefixed with the imports and loaded by :func:`load_generated` under a
    name made of ``prefix``, the kernel module's hash and the source's.
    """
    kernel = model.kernels.__name__
    src = f"import numpy as np\nfrom numba import njit\nfrom {kernel} import {names}\n" + template(name)
    key = hashlib.sha1(src.encode()).hexdigest()[:12]
    return load_generated(f"{prefix}_{kernel.rsplit('_', 1)[-1]}_{key}", src)


def compile_kernels(family: closures.Family, scheme: str, boundary: str = "periodic", parallel: bool = False):
    """The generated kernel module of a family: ``rhs(u, prm, mult, dz)`` and
    the fixed-step loops and the admissibility check of ``templates/stepper.py``,
    compiled once and cached on disk.  ``boundary``: ``domain.boundary``.
    ``parallel``: a second module whose fused ``rhs_local`` runs its loops on
    numba's threads (``solver.threads > 1``; :func:`_rhs_source`)."""
    with _AST_LOCK:
        src = _rhs_source(family, scheme, boundary, parallel=parallel)
    src += "".join(template(name) for name in KERNEL_TEMPLATES)
    key = hashlib.sha1((src + _source_hash()).encode()).hexdigest()[:16]
    return load_generated(f"granpde_rhs_{key}", src)
