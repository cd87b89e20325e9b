"""The analytic Jacobian of ``rhs_local``, generated from the closures' own kernels.

Every term of :mod:`granpde.closures` is a pointwise function of the state
and of a few difference-operator outputs (``d1``, ``du``, ``d2``; for flux
terms the face values ``uf`` and gradients ``gf``) times an optional local
weight.  Its Jacobian on the grid is therefore, by the chain rule,

    dT_j/du_r(l) = dT/du_r|_j delta_jl + sum_ops dT/d(op_r)|_j d(op_r)_j/du_r(l),
    flux terms:  d[-w_j (F_j - F_{j-1})/dz]/du_r(l)
               = -(dw/du_r)_j (div F)_j delta_jl - (w_j/dz) (dF_j/du_r(l) - dF_{j-1}/du_r(l)),
    dF_j/du_r(l) = dF/d(uf_r)|_j d(uf_r)_j/du_r(l) + dF/d(gf_r)|_j d(gf_r)_j/du_r(l).

The pointwise partials are exact: each kernel's Python source (``py_func``)
is evaluated on sympy symbols (the kernels use array arithmetic only, the
property the linear module's complex step relies on too), differentiated
symbolically, and printed as scalar numba code; the operators' weights are
those of :mod:`granpde.stencils` (upwind switches and the clip of
``face_upwind3`` are piecewise, so their own derivative is zero).  The
generated ``jacobian_local(u, prm, mult, dz, src, rest, blk, data)`` fills the CSC
values of the pattern (:func:`granpde.solvers.sparsity.jacobian_sparsity`)
in two passes over the cells (pointwise terms, then faces) and costs a few
right-hand-side evaluations, against one per colour (13 for the plug train)
for coloured finite differences.

Not covered (:func:`supported` says why): the spectral scheme and filtered
terms (non-local operators) and the open tube (ghost cells).
"""

from __future__ import annotations

import hashlib
import types
from pathlib import Path

import numpy as np
from numba import njit, prange

from . import closures
from .closures import I_V
from .kernels import _AST_LOCK, _fast_powers, cache_dir, load_generated

__all__ = ["block_layout", "compile_jacobian_kernels", "module_name", "reachable", "scatter", "scatter_parallel", "supported"]

_HERE = Path(__file__).parent
#: ``put_du``'s scheme argument
_DU_SCHEME = {"centred": 0, "upwind1": 1, "upwind2": 2}


def supported(family: closures.Family, scheme: str, boundary: str = "periodic", n: int = 5) -> str | None:
    """None when the analytic Jacobian covers the scene, else the reason it does not."""
    if boundary != "periodic":
        return "the open tube's ghost cells are not differentiated"
    if scheme not in _DU_SCHEME:
        return f"numerics.scheme = {scheme!r} has non-local derivatives"
    if any(term.filtered for term in family.terms):
        return "a filtered term (plug_length = spectral) is non-local"
    if n < 5:
        return "fewer than 5 cells: stencil offsets -2 .. 2 alias"
    return None


# ------------------------------------------------------------ symbolic kernels
def _symbolic():
    import sympy

    shim = types.SimpleNamespace(sqrt=sympy.sqrt, exp=sympy.exp, log=sympy.log, abs=sympy.Abs)
    return sympy, shim


class _Rows:
    """Stands in for an (n_fields, N) array: row r is one symbol."""

    def __init__(self, symbols):
        self.symbols = symbols

    def __getitem__(self, r):
        return self.symbols[r]


def _traced(fn, shim):
    """The kernel's Python source with ``np`` bound to sympy's functions."""
    f = fn.py_func
    return types.FunctionType(f.__code__, {**f.__globals__, "np": shim}, f.__name__, f.__defaults__, f.__closure__)


def _names(prefix, count):
    return [f"{prefix}{r}" for r in range(count)]


class _Symbols:
    def __init__(self, nf):
        sympy, self.shim = _symbolic()
        self.sympy = sympy
        mk = lambda names: [sympy.Symbol(s, real=True) for s in names]  # noqa: E731
        self.u, self.d1, self.du, self.d2 = (mk(_names(p, nf)) for p in ("u", "d1_", "du_", "d2_"))
        self.uf, self.gf = mk(_names("uf", nf)), mk(_names("gf", nf))
        self.ua = mk(_names("ua", nf))  # face values of a flux on averaged faces, or on the cells (FluxTerm.faces)
        self.prm = mk(_names("prm_", len(closures.CONSTANTS) + 64))

    def term(self, term):
        args = [_Rows(self.u), _Rows(self.d1), _Rows(self.du), _Rows(self.d2), _Rows(self.prm)]
        expr = _traced(term.kernel, self.shim)(*args)
        if term.weight is not None:
            expr = _traced(term.weight, self.shim)(_Rows(self.u), _Rows(self.prm)) * expr
        return expr

    def flux(self, flux, faces="reconstructed"):
        uf = self.uf if faces == "reconstructed" else self.ua
        return _traced(flux, self.shim)(_Rows(uf), _Rows(self.gf), _Rows(self.prm))

    def weight(self, weight):
        return _traced(weight, self.shim)(_Rows(self.u), _Rows(self.prm))


def _code(sympy, exprs):
    """(lines, printed) for a list of expressions with common subexpressions shared."""
    from sympy.printing.pycode import pycode

    subs, reduced = sympy.cse(exprs, symbols=sympy.numbered_symbols("t_"))
    lines = [f"{name} = {pycode(value, fully_qualified_modules=True)}" for name, value in subs]
    return lines, [pycode(e, fully_qualified_modules=True) for e in reduced]


def _used_prm(text: str, count: int) -> list[str]:
    return [f"prm_{k} = prm[{k}]" for k in range(count) if f"prm_{k}" in text]


# ------------------------------------------------------------------ generation
#: operator codes of the cell items (:func:`scatter`)
OP_LOCAL, OP_D1, OP_DU, OP_D2, OP_WEIGHT = range(5)
#: face value of a face item (:func:`scatter`): the face average, the upwind reconstruction
#: (``face_upwind3``), or the flux evaluated on the two cells and averaged (``FluxTerm.faces = "cells"``)
FACE_AVERAGE, FACE_UPWIND, FACE_CELLS = range(3)


def _items(family: closures.Family, sym):
    """The nonzero partial derivatives, as ``(cell, face)`` item lists.

    cell: ``(op, i, r, flux_index, expr)`` (``OP_WEIGHT``: the flux term's
    weight derivative, times -div F of flux ``flux_index``); face:
    ``(i, r, weight_index, face_kind, dF/duf_r, dF/dgf_r)`` (weight_index -1: no weight; face_kind
    ``FACE_*``; with ``FACE_CELLS`` the partial is the flux's at the cell, and dF/dgf must be 0).
    """
    from .kernels import flux_label

    sympy = sym.sympy
    nf = len(family.fields)
    flux_names = list(dict.fromkeys(flux_label(term) for term in family.flux_terms))
    weight_names = list(dict.fromkeys(t.weight.__name__ for t in family.flux_terms if t.weight is not None))
    cell, face = [], []
    for term in family.terms:
        expr = sym.term(term)
        for r in range(nf):
            d = sympy.diff(expr, sym.u[r])
            if d != 0:
                cell.append((OP_LOCAL, term.field, r, -1, d))
        for arr, r in term.needs:
            d = sympy.diff(expr, {"d1": sym.d1, "du": sym.du, "d2": sym.d2}[arr][r])
            if d != 0:
                cell.append(({"d1": OP_D1, "du": OP_DU, "d2": OP_D2}[arr], term.field, r, -1, d))
    for term in family.flux_terms:
        f = flux_names.index(flux_label(term))
        if term.weight is not None:
            w = sym.weight(term.weight)
            for r in range(nf):
                d = sympy.diff(w, sym.u[r])
                if d != 0:
                    cell.append((OP_WEIGHT, term.field, r, f, d))
        F = sym.flux(term.flux, term.faces)
        k = weight_names.index(term.weight.__name__) if term.weight is not None else -1
        uf = sym.uf if term.faces == "reconstructed" else sym.ua
        for r in range(nf):
            a, b = sympy.diff(F, uf[r]), sympy.diff(F, sym.gf[r])
            if term.faces == "cells":
                if b != 0:
                    raise ValueError(f"{term.flux.__name__}: a flux on the cells (faces = \"cells\") must not read gf")
                kind = FACE_CELLS
            elif term.faces == "average" or r not in family.upwind_faces:
                kind = FACE_AVERAGE
            else:
                kind = FACE_UPWIND
            if a != 0 or b != 0:
                face.append((term.field, r, k, kind, a, b))
    return cell, face, flux_names, weight_names


def _jacobian_source(family: closures.Family, scheme: str, parallel: bool = False) -> str:
    """Source of ``jacobian_local(u, prm, mult, dz, src, rest, blk, data)`` for the family's enabled terms.

    Generated: the operator outputs (as ``rhs_local`` computes them) and one
    loop per pass writing the partial derivatives into arrays; the scatter
    through the operators is the static :func:`scatter`.  ``parallel``
    (``solver.threads > 1``): the two loops as ``prange`` loops and
    :func:`scatter_parallel` (the same values to the bit).
    """
    from .kernels import flux_label

    nf = len(family.fields)
    sym = _Symbols(nf)
    sympy = sym.sympy
    cell, face, flux_names, weight_names = _items(family, sym)
    needs = sorted({need for term in family.terms for need in term.needs})
    cell_lines, cell_vals = _code(sympy, [it[-1] for it in cell])
    face_exprs = [e for it in face for e in it[4:]]
    face_lines, face_vals = _code(sympy, face_exprs) if face_exprs else ([], [])
    body_text = "\n".join(cell_lines + cell_vals + face_lines + face_vals)
    table = lambda rows: "np.array([" + ", ".join(f"[{', '.join(map(str, r))}]" for r in rows) + "], dtype=np.int64)"  # noqa: E731
    L = [
        "import math",
        "import numpy as np",
        "from numba import njit, prange" if parallel else "from numba import njit",
        "from granpde import closures as _c, stencils as _s",
        "from granpde.jacobian import scatter_parallel as scatter" if parallel else
        "from granpde.jacobian import _face_weights, scatter",
        "",
        f"CELL = {table([it[:4] for it in cell] or [[0, 0, 0, -1]])}  # op, i, r, flux",
        f"FACE = {table([it[:4] for it in face] or [[0, 0, -1, 0]])}  # i, r, weight, face kind",
        f"UPWIND = np.array({[int(r in family.upwind_faces) for r in range(nf)]}, dtype=np.int64)",
        "",
        "",
        "@njit(cache=True, parallel=True)" if parallel else "@njit(cache=True)",
        "def jacobian_local(u, prm, mult, dz, src, rest, blk, data):",
        '    """CSC values of d(rhs_local)/du at u (analytic, granpde.jacobian); returns what fell outside the pattern."""',
        "    n = u.shape[1]",
    ]
    L += ["    " + line for line in _used_prm(body_text, len(sym.prm))]
    for arr in ("d1", "du", "d2"):
        L.append(f"    {arr} = np.zeros(({nf}, n))")
    # rows by stencils.row_set (element loops), not ``arr[row] = ...``: a row assigned from an array compiles
    # numba's shape-error path with its string formatting (~5 s of a cold process; docs/ARCHITECTURE.md, "Tests")
    for arr, row in needs:
        if arr == "d1" or (arr == "du" and scheme == "centred"):
            L.append(f"    _s.row_set({arr}, {row}, _s.d1_centred(u[{row}], dz))")
        elif arr == "du":
            L.append(f"    _s.row_set({arr}, {row}, _s.d1_{scheme}(u[{row}], u[{I_V}], dz))")
        else:
            L.append(f"    _s.row_set({arr}, {row}, _s.d2_centred(u[{row}], dz))")
    L += [f"    uf = np.zeros(({nf}, n))", f"    gf = np.zeros(({nf}, n))",
          f"    divs = np.zeros(({max(len(flux_names), 1)}, n))", f"    weights = np.ones(({max(len(weight_names), 1)}, n))"]
    if family.flux_terms:
        for row in range(nf):
            if row not in family.upwind_faces:
                L.append(f"    _s.row_set(uf, {row}, _s.face_average(u[{row}]))")
        for row in family.upwind_faces:
            L.append(f"    _s.row_set(uf, {row}, _s.face_upwind3(u[{row}], uf[{I_V}]))")
        if any(term.faces == "average" for term in family.flux_terms):
            L.append(f"    ua = np.zeros(({nf}, n))")
            L += [f"    _s.row_set(ua, {row}, _s.face_average(u[{row}]))" for row in range(nf)]
        for row in range(nf):
            L.append(f"    _s.row_set(gf, {row}, _s.face_gradient(u[{row}], dz))")
        terms = {flux_label(term): term for term in family.flux_terms}
        for k, name in enumerate(flux_names):
            term = terms[name]
            F = f"_c.{term.flux.__name__}({ {'reconstructed': 'uf', 'average': 'ua', 'cells': 'u'}[term.faces] }, gf, prm)"
            if term.faces == "cells":
                F = f"_s.face_average({F})"
            L.append(f"    _s.row_set(divs, {k}, _s.face_divergence({F}, dz))")
        for k, name in enumerate(weight_names):
            L.append(f"    _s.row_set(weights, {k}, _c.{name}(u, prm))")
    L += [f"    cv = np.empty(({max(len(cell), 1)}, n))", f"    fv = np.empty(({max(2 * len(face), 1)}, n))"]
    loop = "prange" if parallel else "range"
    L.append(f"    for j in {loop}(n):")
    L += [f"        u{r} = u[{r}, j]" for r in range(nf)]
    L += [f"        {a}_{r} = {a}[{r}, j]" for a, r in needs]
    L += ["        " + line for line in cell_lines]
    L += [f"        cv[{k}, j] = {val}" for k, val in enumerate(cell_vals)]
    if face:
        L.append(f"    for j in {loop}(n):")
        L += [f"        uf{r} = uf[{r}, j]" for r in range(nf)]
        L += _face_state_lines(family, "j", "uf", "ua")
        L += [f"        gf{r} = gf[{r}, j]" for r in range(nf)]
        L += ["        " + line for line in face_lines]
        L += [f"        fv[{k}, j] = {val}" for k, val in enumerate(face_vals)]
    ret = (f"scatter(u, uf[{I_V}], dz, src, rest, blk, data, CELL[:{len(cell)}], cv, divs, FACE[:{len(face)}], fv, weights, "
           f"UPWIND, {_DU_SCHEME[scheme]})")
    L += [f"    return {ret}"]
    if parallel:
        fused_ret, unrolled = ret, []
    else:  # one thread: the scatter unrolled for these tables (the same bits)
        fused_ret = f"scatter_unrolled(u, uf[{I_V}], dz, src, rest, blk, data, cv, divs, fv, weights)"
        unrolled = _scatter_source(cell, face, _DU_SCHEME[scheme], nf)
    fused = _fused_source(family, scheme, parallel, sym, cell_lines, cell_vals, face, face_lines, face_vals,
                          flux_names, weight_names, fused_ret, len(cell))
    if fused:
        fused = unrolled + fused
    # the powers as the rhs's (kernels._rhs_source): rhs_split_jacobian's rhs has the rhs module's bits
    return "\n".join(_fast_powers(L + fused)) + "\n"


def _scatter_source(cell, face, du_scheme: int, nf: int) -> list[str]:
    """Lines of ``scatter_unrolled(u, face_vel, dz, src, rest, blk, data, cv, divs, fv, weights)``: :func:`scatter`
    for this family's operator tables (``CELL``, ``FACE``, ``UPWIND``, the scheme's ``du_scheme``) with every
    operator's branch taken here, so that the compiled loops are straight code with constant indices.

    The same operations in the same order as :func:`scatter` on every entry of ``blk`` (the cells' terms cell
    by cell, then the faces' face by face, each in the tables' order), so the same values to the bit (test).
    :func:`scatter` reads the tables at run time: a branch per operator and entry, an index check per
    access (at N = 256 for the plug train 25 us of a 38 us ``rhs_split_jacobian``; docs/benchmarks.md,
    issue 17 session 8).  Used by ``rhs_split_jacobian`` on one thread; ``jacobian_local`` keeps
    :func:`scatter` (the reference).
    """
    L = ["", "", "@njit(cache=True)",
         "def scatter_unrolled(u, face_vel, dz, src, rest, blk, data, cv, divs, fv, weights):",
         '    """jacobian.scatter with this module\'s CELL, FACE, UPWIND and du_scheme unrolled (the same bits)."""',
         "    n = u.shape[1]",
         "    blk[:] = 0.0",
         "    inv, half, inv2 = 1.0 / dz, 0.5 / dz, 1.0 / (dz * dz)",
         f"    vel = u[{I_V}]",
         "    for j in range(n):"]
    body = []
    for k, (op, i, r, f) in enumerate(it[:4] for it in cell):
        at = f"blk[j, {i}, {r}, "
        body.append(f"        val = cv[{k}, j]")
        if op == OP_LOCAL:
            body.append(f"        {at}2] += val")
        elif op == OP_WEIGHT:
            body.append(f"        {at}2] -= divs[{f}, j] * val")
        elif op == OP_D2:
            body += ["        h = val * inv2", f"        {at}3] += h", f"        {at}2] -= 2.0 * h", f"        {at}1] += h"]
        elif op == OP_D1 or du_scheme == 0:
            body += ["        h = val * half", f"        {at}3] += h", f"        {at}1] -= h"]
        elif du_scheme == 1:
            body += ["        h = val * inv", "        if vel[j] >= 0.0:", f"            {at}2] += h", f"            {at}1] -= h",
                     "        else:", f"            {at}3] += h", f"            {at}2] -= h"]
        else:
            body += ["        h = val * half", "        if vel[j] >= 0.0:", f"            {at}2] += 3.0 * h",
                     f"            {at}1] -= 4.0 * h", f"            {at}0] += h", "        else:",
                     f"            {at}2] -= 3.0 * h", f"            {at}3] += 4.0 * h", f"            {at}4] -= h"]
    L += body or ["        pass"]
    if face:
        upwind_rows = sorted({it[1] for it in face if it[3] == FACE_UPWIND})
        L.append(f"    W = np.empty(({nf}, n, 4))")
        L += [f"    _face_weights(u[{r}], face_vel, UPWIND[{r}] != 0, W[{r}])" for r in upwind_rows]
        L += ["    for j in range(n):", "        j1 = (j + 1) % n"]
        for k, (i, r, w, kind) in enumerate(it[:4] for it in face):
            L += [f"        alpha, beta = fv[{2 * k}, j], fv[{2 * k + 1}, j]",
                  f"        wj, wj1 = weights[{w}, j], weights[{w}, j1]" if w >= 0 else "        wj, wj1 = 1.0, 1.0",
                  "        a, b = -wj * inv, wj1 * inv"]
            if kind == FACE_CELLS:
                for q in (1, 2):
                    L += [f"        c = 0.5 * fv[{2 * k}, (j + {q - 1}) % n]",
                          f"        blk[j, {i}, {r}, {q + 1}] += a * c", f"        blk[j1, {i}, {r}, {q}] += b * c"]
            else:
                L.append("        if alpha != 0.0:")
                for q in (range(4) if kind == FACE_UPWIND else range(1, 3)):
                    L += [f"            c = alpha * W[{r}, j, {q}]" if kind == FACE_UPWIND else "            c = alpha * 0.5",
                          f"            blk[j, {i}, {r}, {q + 1}] += a * c", f"            blk[j1, {i}, {r}, {q}] += b * c"]
            L += ["        if beta != 0.0:", "            g = beta * inv",
                  f"            blk[j, {i}, {r}, 3] += a * g", f"            blk[j, {i}, {r}, 2] -= a * g",
                  f"            blk[j1, {i}, {r}, 2] += b * g", f"            blk[j1, {i}, {r}, 1] -= b * g"]
    L += ["    flat = blk.reshape(blk.size)",
          "    for p in range(data.size):",
          "        data[p] = flat[np.uint64(src[p])]  # (>= 0: unsigned, no negative-index check)",
          "    out = 0.0",
          "    for q in range(rest.size):",
          "        a = abs(flat[np.uint64(rest[q])])",
          "        if a > out:",
          "            out = a",
          "    return out"]
    return L


def _fused_source(family, scheme, parallel, sym, cell_lines, cell_vals, face, face_lines, face_vals, flux_names,
                  weight_names, ret, n_cell) -> list[str]:
    """Lines of ``rhs_split_jacobian(u, prm, mult, dz, src, rest, blk, data) -> (f, f_loc, outside)``.

    ``rhs_split`` (:func:`granpde.kernels._rhs_source`'s fused body, the same lines) and
    ``jacobian_local`` in one pass: the partial derivatives are evaluated in the rhs's own loops
    (faces, then cells), from the face values, gradients and derivatives the rhs has just computed
    (the same expressions as ``jacobian_local``'s operator arrays), and LLVM evaluates the powers that
    both need once.  f is rhs_split's and the Jacobian's values are jacobian_local's at the states tested,
    not at every state: the same lines compile to other last bits in the two functions (2e-14 at 1 of
    40 plug-train states; with the generated scatter, :func:`_scatter_source`, p's rhs 1.6e-14 at the
    saturated train), so the Python reference loop takes both from this function.
    Empty (no such function) when the rhs is not the fused one (a kernel the inliner does not handle).
    """
    from .kernels import _fused_body, _inline_pointwise, _NotInlinable, _share_powers

    nf = len(family.fields)
    try:
        body = _share_powers(_fused_body(family, scheme, False))  # as kernels._rhs_source's (the same bits)
        weights = [_inline_pointwise(getattr(closures, name), {"u": lambda r: f"u[{r}, i]"}, f"_jw{k}_")
                   for k, name in enumerate(weight_names)]
    except _NotInlinable:
        return []
    heads = [k for k, line in enumerate(body) if line == "    for i in range(n):"]
    if any(line.startswith("    d1 = ") for line in body) or not heads:
        return []  # derivative arrays: a term evaluated on arrays
    if parallel:
        body = [line.replace("for i in range(n):", "for i in prange(n):") for line in body]
    cell_at = heads[-1]
    if face and (len(heads) < 2 or any(not line.startswith("        ") for line in body[heads[0] + 1:cell_at])):
        return []
    text = "\n".join(cell_lines + cell_vals + face_lines + face_vals)
    L = ["", "", "@njit(cache=True, parallel=True)" if parallel else "@njit(cache=True)",
         "def rhs_split_jacobian(u, prm, mult, dz, src, rest, blk, data):",
         '    """(rhs_split(u), jacobian_local(u)\'s outside-the-pattern magnitude), J_loc\'s CSC values in data: one pass."""',
         "    n = u.shape[1]"]
    L += ["    " + line for line in _used_prm(text, len(sym.prm))]
    L += [f"    cv = np.empty(({max(n_cell, 1)}, n))", f"    fv = np.empty(({max(2 * len(face), 1)}, n))",
          f"    divs = np.zeros(({max(len(flux_names), 1)}, n))", f"    weights = np.ones(({max(len(weight_names), 1)}, n))"]
    if not family.flux_terms:
        L.append(f"    uf = np.zeros(({nf}, n))")
    faces = [f"        uf{r} = uf[{r}, i]" for r in range(nf)] + _face_state_lines(family, "i", "uf", "ua")
    faces += [f"        gf{r} = gf[{r}, i]" for r in range(nf)]
    faces += ["        " + line for line in face_lines]
    faces += [f"        fv[{k}, i] = {val}" for k, val in enumerate(face_vals)]
    cells = [f"        u{r} = u[{r}, i]" for r in range(nf)]
    cells += ["        " + line for line in cell_lines]
    cells += [f"        cv[{k}, i] = {val}" for k, val in enumerate(cell_vals)]
    cells += [f"        divs[{k}, i] = div_{name}" for k, name in enumerate(flux_names)]
    for k, (lines, expr) in enumerate(weights):
        cells += ["        " + line for line in lines] + [f"        weights[{k}, i] = {expr}"]
    L += body[:cell_at] + (faces if face else []) + body[cell_at:] + cells
    L.append("    local = out")
    L.append("    forced = local.copy()")
    if family.forcing is not None:
        L.append(f"    _c.{family.forcing.__name__}(u, forced, prm)")
    L.append(f"    return forced, local, {ret}")
    return L


def _face_state_lines(family, j, uf, ua) -> list[str]:
    """Bindings of the symbols ``ua{r}`` in a face loop at index ``j``: the averaged face values (the
    ``ua`` array for the upwind rows, ``uf`` holds the others), or the cell values for a flux on the cells.
    (A family has flux terms of one kind besides the reconstructed ones: checked.)"""
    kinds = {term.faces for term in family.flux_terms} - {"reconstructed"}
    if not kinds:
        return []
    if len(kinds) > 1:
        raise ValueError(f"flux terms on more than one kind of face state besides the reconstructed one: {sorted(kinds)}")
    nf = len(family.fields)
    if kinds == {"cells"}:
        return [f"        ua{r} = u[{r}, {j}]" for r in range(nf)]
    return [f"        ua{r} = {ua if r in family.upwind_faces else uf}[{r}, {j}]" for r in range(nf)]


# ----------------------------------------------- the scatter, compiled once
@njit(cache=True)
def _face_weights(u, vel, upwind, W):
    """``W[j, q]`` = d(face value on face j + 1/2)/d(cell j + q - 1), q = 0 .. 3 (offsets -1 .. 2).

    ``upwind = False``: face_average; ``True``: face_upwind3 (upwind of vel),
    with its clip to [0, 2 u_i]: a clipped value is 0 (no derivative) or
    2 u_i (derivative 2 on the upwind cell).
    """
    n = u.size
    for j in range(n):
        W[j, 0] = W[j, 1] = W[j, 2] = W[j, 3] = 0.0
        if not upwind:
            W[j, 1] = W[j, 2] = 0.5
            continue
        if vel[j] >= 0.0:
            ui, ci = u[j], 1
            f = (-u[j - 1] + 5.0 * ui + 2.0 * u[(j + 1) % n]) / 6.0
        else:
            ui, ci = u[(j + 1) % n], 2
            f = (2.0 * u[j] + 5.0 * ui - u[(j + 2) % n]) / 6.0
        hi = 2.0 * ui if ui > 0.0 else 0.0
        if f < 0.0:
            continue
        if f > hi:
            if ui > 0.0:
                W[j, ci] = 2.0
            continue
        if vel[j] >= 0.0:
            W[j, 0], W[j, 1], W[j, 2] = -1.0 / 6.0, 5.0 / 6.0, 2.0 / 6.0
        else:
            W[j, 1], W[j, 2], W[j, 3] = 2.0 / 6.0, 5.0 / 6.0, -1.0 / 6.0


@njit(cache=True, inline="always")
def _cell_terms(blk, j, cell, cv, divs, vel, inv, half, inv2, du_scheme):
    """Cell j's terms of :func:`scatter` (the ``cell`` operators) added to ``blk[j]``."""
    for k in range(cell.shape[0]):
        op, i, r = cell[k, 0], cell[k, 1], cell[k, 2]
        val = cv[k, j]
        if op == 0:
            blk[j, i, r, 2] += val
        elif op == 4:
            blk[j, i, r, 2] -= divs[cell[k, 3], j] * val
        elif op == 3:
            h = val * inv2
            blk[j, i, r, 3] += h
            blk[j, i, r, 2] -= 2.0 * h
            blk[j, i, r, 1] += h
        elif op == 1 or du_scheme == 0:
            h = val * half
            blk[j, i, r, 3] += h
            blk[j, i, r, 1] -= h
        elif du_scheme == 1:
            h = val * inv
            if vel[j] >= 0.0:
                blk[j, i, r, 2] += h
                blk[j, i, r, 1] -= h
            else:
                blk[j, i, r, 3] += h
                blk[j, i, r, 2] -= h
        else:
            h = val * half
            if vel[j] >= 0.0:
                blk[j, i, r, 2] += 3.0 * h
                blk[j, i, r, 1] -= 4.0 * h
                blk[j, i, r, 0] += h
            else:
                blk[j, i, r, 2] -= 3.0 * h
                blk[j, i, r, 3] += 4.0 * h
                blk[j, i, r, 4] -= h


@njit(cache=True)
def scatter(u, face_vel, dz, src, rest, blk, data, cell, cv, divs, face, fv, weights, upwind, du_scheme):
    """Chain rule through the difference operators of :mod:`granpde.stencils`; fills ``data``.

    ``cell[k] = (op, i, r, flux)`` with the partial ``cv[k]`` (per cell):
    ``OP_LOCAL`` d/du_r, ``OP_D1``/``OP_DU``/``OP_D2`` d/d(op u_r) through
    d1_centred, the advective derivative (``du_scheme`` 0 centred, 1
    d1_upwind1, 2 d1_upwind2, upwind of v; the switch is piecewise constant)
    and d2_centred, ``OP_WEIGHT`` a flux term's d(weight)/du_r times
    ``-divs[flux]``.  ``face[k] = (i, r, weight)`` with dF/d(uf_r) =
    ``fv[2k]``, dF/d(gf_r) = ``fv[2k+1]`` on face j + 1/2, in the cell
    update ``-w (F_j - F_{j-1})/dz`` (``weights[weight]``, or 1 for -1);
    ``face[k, 3]`` the face value (``FACE_AVERAGE``, ``FACE_UPWIND``: the weights of
    ``face_upwind3`` of row r, or ``FACE_CELLS``: ``fv[2k]`` is the partial on cell j, and the
    face flux the average of the two cells').

    The sums go to the cell blocks ``blk[j, i, r, off + 2]`` = J[(i, j), (r,
    j + off)] (a work array (N, n_fields, n_fields, 5): every write of cell j
    lands in blk[j] or blk[j + 1], where the CSC positions of the earlier
    version were ~1.5 MB apart at N = 4096), then ``data[p] = blk.flat[src[p]]``
    (:func:`block_layout`).  Returns the largest magnitude in the slots
    ``rest`` outside the pattern.
    """
    nf, n = u.shape
    blk[:] = 0.0
    inv, half, inv2 = 1.0 / dz, 0.5 / dz, 1.0 / (dz * dz)
    vel = u[I_V]
    for j in range(n):
        _cell_terms(blk, j, cell, cv, divs, vel, inv, half, inv2, du_scheme)
    if face.shape[0]:
        W = np.empty((nf, n, 4))
        for r in range(nf):
            _face_weights(u[r], face_vel, upwind[r] != 0, W[r])
        for j in range(n):
            j1 = (j + 1) % n
            for k in range(face.shape[0]):
                i, r, w, kind = face[k, 0], face[k, 1], face[k, 2], face[k, 3]
                alpha, beta = fv[2 * k, j], fv[2 * k + 1, j]
                wj, wj1 = (weights[w, j], weights[w, j1]) if w >= 0 else (1.0, 1.0)
                a, b = -wj * inv, wj1 * inv
                # row j: -w_j/dz dF_j; row j + 1: +w_{j+1}/dz dF_j (a zero weight adds an exact zero)
                if kind == 2:
                    # F_j = (f(u_j) + f(u_{j+1}))/2, fv the partial of f at the cells: of cell j - 1 + q, q = 1, 2
                    for q in range(1, 3):
                        c = 0.5 * fv[2 * k, (j + q - 1) % n]
                        blk[j, i, r, q + 1] += a * c
                        blk[j1, i, r, q] += b * c
                elif alpha != 0.0:
                    # face weight q (upwind: the four of the reconstruction; else the two of the average, 1/2)
                    # of cell j - 1 + q: slot q + 1 of row j, slot q of row j + 1 (each slot gets one term)
                    q0, q1 = (0, 4) if kind == 1 else (1, 3)
                    for q in range(q0, q1):
                        c = alpha * W[r, j, q] if kind == 1 else alpha * 0.5
                        blk[j, i, r, q + 1] += a * c
                        blk[j1, i, r, q] += b * c
                if beta != 0.0:
                    g = beta * inv
                    blk[j, i, r, 3] += a * g
                    blk[j, i, r, 2] -= a * g
                    blk[j1, i, r, 2] += b * g
                    blk[j1, i, r, 1] -= b * g
    flat = blk.reshape(blk.size)
    for p in range(data.size):
        data[p] = flat[src[p]]
    out = 0.0
    for q in range(rest.size):
        a = abs(flat[rest[q]])
        if a > out:
            out = a
    return out


@njit(cache=True, parallel=True)
def scatter_parallel(u, face_vel, dz, src, rest, blk, data, cell, cv, divs, face, fv, weights, upwind, du_scheme):
    """:func:`scatter` on numba's threads (``solver.threads > 1``), the same sums in the same order per entry.

    Cell j's loop iteration writes only ``blk[j]``: the cell terms as in :func:`scatter`; the face
    terms of faces j - 1/2 (the right-hand neighbour's part of face j - 1) and j + 1/2, in the order
    in which :func:`scatter`'s face loop reaches them (face j - 1 before face j, except in cell 0,
    whose left face is the last one).
    """
    nf, n = u.shape
    inv, half, inv2 = 1.0 / dz, 0.5 / dz, 1.0 / (dz * dz)
    vel = u[I_V]
    for j in prange(n):
        blk[j] = 0.0
        _cell_terms(blk, j, cell, cv, divs, vel, inv, half, inv2, du_scheme)
    nk = face.shape[0]
    if nk:
        W = np.empty((nf, n, 4))
        for r in range(nf):
            _face_weights(u[r], face_vel, upwind[r] != 0, W[r])
        for jp in prange(n):
            j = np.int64(jp)  # (the prange index may be unsigned: j - 1 and n - 1 would unify to a float)
            for side in range(2):
                # this pass adds face j - 1/2's terms (left) or face j + 1/2's
                left = (side == 0) == (j > 0)
                fc = j
                if left:
                    fc = j - 1 if j > 0 else n - 1
                for k in range(nk):
                    i, r, w, kind = face[k, 0], face[k, 1], face[k, 2], face[k, 3]
                    alpha, beta = fv[2 * k, fc], fv[2 * k + 1, fc]
                    wt = weights[w, j] if w >= 0 else 1.0
                    a = wt * inv if left else -wt * inv
                    if kind == 2:
                        for q in range(1, 3):
                            c = 0.5 * fv[2 * k, (fc + q - 1) % n]
                            blk[j, i, r, q if left else q + 1] += a * c
                    elif alpha != 0.0:
                        q0, q1 = (0, 4) if kind == 1 else (1, 3)
                        for q in range(q0, q1):
                            c = alpha * W[r, fc, q] if kind == 1 else alpha * 0.5
                            blk[j, i, r, q if left else q + 1] += a * c
                    if beta != 0.0:
                        g = beta * inv
                        if left:
                            blk[j, i, r, 2] += a * g
                            blk[j, i, r, 1] -= a * g
                        else:
                            blk[j, i, r, 3] += a * g
                            blk[j, i, r, 2] -= a * g
    flat = blk.reshape(blk.size)
    for p in prange(data.size):
        data[p] = flat[src[p]]
    out = 0.0
    for q in range(rest.size):
        a = abs(flat[rest[q]])
        if a > out:
            out = a
    return out


def _source_hash() -> str:
    h = hashlib.sha1()
    for mod in ("closures.py", "stencils.py", "jacobian.py", "kernels.py"):  # kernels.py: rhs_split_jacobian's rhs
        h.update((_HERE / mod).read_bytes())
    return h.hexdigest()[:12]


def module_name(family: closures.Family, scheme: str, parallel: bool = False) -> str:
    """Name of the generated module of a family and scheme: a hash of what its source depends on."""
    name = lambda fn: None if fn is None else fn.__name__  # noqa: E731
    key = repr((family.fields, [(t.field, name(t.kernel), t.needs, name(t.weight)) for t in family.terms],
                [(t.field, name(t.flux), name(t.weight), t.faces) for t in family.flux_terms], family.upwind_faces, scheme))
    return ("granpde_ajacp_" if parallel else "granpde_ajac_") + hashlib.sha1((key + _source_hash()).encode()).hexdigest()[:16]


def compile_jacobian_kernels(family: closures.Family, scheme: str, parallel: bool = False):
    """The generated analytic-Jacobian module of a family and scheme (compiled once, cached on disk).

    The module is named by a hash of what the source depends on (the
    enabled terms' kernels, fluxes and weights, the scheme, and the sources
    of the physics and of this generator), so that a process finding it in
    the cache loads it without running sympy (~4 s).  ``parallel``: the
    module whose loops run on numba's threads (``solver.threads > 1``).
    """
    why = supported(family, scheme)
    if why:
        raise ValueError(f"no analytic Jacobian: {why}")
    module = module_name(family, scheme, parallel)
    path = cache_dir() / f"{module}.py"
    if path.exists():
        src = path.read_text()
    else:
        with _AST_LOCK:  # the generator parses (ast) one thread at a time: kernels._AST_LOCK
            src = _jacobian_source(family, scheme, parallel)
    return load_generated(module, src)


def block_layout(pattern, shape):
    """``(src, rest)``: where the CSC values of the pattern lie in the cell blocks of :func:`scatter`.

    ``blk[j, i, r, off + 2]`` (flat index ``((j nf + i) nf + r) 5 + off + 2``)
    is the entry (field i, cell j; field r, cell j + off), off = -2 .. 2;
    ``src[p]`` the block slot of CSC entry p, ``rest`` the slots that are not
    in the pattern (:func:`jacobian_local` returns the largest magnitude
    there: 0 when the pattern is complete).
    """
    import scipy.sparse as sp

    nf, n = shape
    csc = sp.csc_matrix(pattern)
    csc.sort_indices()
    rows = csc.indices.astype(np.int64)
    cols = np.repeat(np.arange(nf * n), np.diff(csc.indptr))
    i, j = rows // n, rows % n
    r, col_cell = cols // n, cols % n
    off = (col_cell - j + n // 2) % n - n // 2
    if np.any(np.abs(off) > 2):
        raise ValueError("the pattern reaches beyond two cells: not the analytic Jacobian's")
    src = (((j * nf + i) * nf + r) * 5 + off + 2).astype(np.int64)
    used = np.zeros(n * nf * nf * 5, dtype=bool)
    used[src] = True
    return src, np.flatnonzero(~used).astype(np.int64)


def reachable(rest, module, shape) -> np.ndarray:
    """The slots of ``rest`` (:func:`block_layout`) that a term of the generated ``module`` can write.

    A superset of what :func:`scatter` writes, from the module's ``CELL`` and
    ``FACE`` tables (a pointwise partial: offset 0; d1: -1 and 1; d2: -1 .. 1;
    the advective derivative and an upwind face value: -2 .. 2; other face
    values and gradients: -1 .. 1); the other slots stay exactly zero, so
    checking only these leaves the returned magnitude unchanged and, when the
    pattern is complete, costs nothing.
    """
    nf, n = shape
    can = np.zeros((nf, nf, 5), dtype=bool)
    reach = {OP_LOCAL: (0,), OP_WEIGHT: (0,), OP_D1: (-1, 1), OP_D2: (-1, 0, 1), OP_DU: (-2, -1, 0, 1, 2)}
    for op, i, r, _ in module.CELL:
        for off in reach[int(op)]:
            can[i, r, off + 2] = True
    for i, r, _, kind in module.FACE:
        for off in range(-2, 3) if kind == FACE_UPWIND else (-1, 0, 1):
            can[i, r, off + 2] = True
    return rest[can.reshape(-1)[rest % (nf * nf * 5)]].astype(np.int64)
