"""The Jacobian of the discrete right-hand side: its pattern, column colouring, and values.

:func:`jacobian_sparsity` is the structural pattern (scipy's BDF takes it as
``jac_sparsity``); :class:`SparseJacobian` fills it by coloured finite
differences of the compiled ``rhs_local`` (template ``granpde/templates/jacobian.py``)
and adds the held flow rate's rank-one term (rodas4, the eigenvalues of
:mod:`granpde.solvers.limits`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit, prange
from scipy.sparse.linalg import splu

from ..closures import I_V
from ..jacobian import block_layout, compile_jacobian_kernels, reachable, supported
from ..kernels import load_companion
from .banded import BandedSystem

__all__ = ["SparseJacobian", "colour_columns", "stencil_colouring", "compile_jacobian", "jacobian_sparsity"]


#: cells a derivative at cell j reads, per scheme (upwind ones: either direction)
_STENCIL_REACH = {
    "upwind2": {"d1": {-1, 1}, "du": {-2, -1, 0, 1, 2}, "d2": {-1, 0, 1}},
    "upwind1": {"d1": {-1, 1}, "du": {-1, 0, 1}, "d2": {-1, 0, 1}},
    "centred": {"d1": {-1, 1}, "du": {-1, 1}, "d2": {-1, 0, 1}},
}


def _reads_field(term, row, u0, prm, arg="u") -> bool:
    """Whether ``term`` reads field ``row`` of its argument ``arg`` at a generic state.

    ``arg``: ``"u"``, ``"d1"``, ``"du"``, ``"d2"`` (a pointwise term's kernel
    or weight), ``"uf"``, ``"gf"`` (a flux) or ``"weight"`` (a flux term's
    weight).  Evaluated at a random state near ``u0`` (a partial derivative
    can vanish at the uniform state only, e.g. d(P_z/c)/dc there): a
    function that does not read the input returns the same bits.
    """
    rng = np.random.default_rng(12345)
    nf, k = u0.size, 6
    u = u0[:, None] * (1.0 + 0.1 * rng.random((nf, k))) + 0.01 * rng.random((nf, k))
    d1, du, d2, gf = (0.1 * rng.standard_normal((nf, k)) for _ in range(4))
    if arg in ("uf", "gf"):
        fn, args, pos = term.flux.py_func, [u, gf, prm], {"uf": 0, "gf": 1}[arg]
    elif arg == "weight":
        fn, args, pos = term.weight.py_func, [u, prm], 0
    else:
        kern = term.kernel.py_func
        weight = term.weight.py_func if term.weight is not None else None

        def fn(u, d1, du, d2, prm):
            out = kern(u, d1, du, d2, prm)
            return out * weight(u, prm) if weight is not None else out

        args, pos = [u, d1, du, d2, prm], {"u": 0, "d1": 1, "du": 2, "d2": 3}[arg]
    base = np.asarray(fn(*args), dtype=float)
    moved = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    moved[pos][row] *= 1.0 + 1e-3
    moved[pos][row] += 1e-3
    return bool(np.any(np.asarray(fn(*moved), dtype=float) != base))


def jacobian_sparsity(model, forcing: bool = True):
    """Structural sparsity of the discrete Jacobian, a scipy sparse matrix.

    From what each term reads (which fields, through which stencil:
    :func:`_reads_field`, ``_STENCIL_REACH``); spectral derivatives, spectral
    filters and the held flow rate (a mean) couple a whole row.
    ``forcing=False``: without the held flow rate's dense rows (the pattern of
    ``rhs_local``).  The open tube (:func:`open_sparsity`) has no periodic
    corners.
    """
    if getattr(model, "boundary", "periodic") == "open":
        return open_sparsity(model)
    fam = model.family
    n = model.case.domain.points
    nf = len(fam.fields)
    u0 = fam.basic_state(model.case)
    idx = np.arange(n)

    def band(offsets):
        cols = np.concatenate([(idx + off) % n for off in offsets])
        rows = np.tile(idx, len(offsets))
        return sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))

    def merge(a, b):
        return b if a is None else a.maximum(b)

    def dense():  # built only where needed: O(N^2)
        return sp.csr_matrix(np.ones((n, n)))

    blocks = [[None] * nf for _ in range(nf)]
    reach = _STENCIL_REACH[model.scheme] if model.scheme in _STENCIL_REACH else _STENCIL_REACH["upwind2"]
    for term in fam.terms:
        i = term.field
        for j in range(nf):
            offsets = {0} if _reads_field(term, j, u0, model.prm) else set()
            for name in ("d1", "du", "d2"):
                if _reads_field(term, j, u0, model.prm, name):
                    offsets |= reach[name]
            if not offsets:
                continue
            if term.filtered or model.scheme == "spectral":
                blocks[i][j] = dense()
                continue
            blocks[i][j] = merge(blocks[i][j], band(sorted(offsets)))
    for term in fam.flux_terms or ():
        # cell j: weight(u_j) (F_{j+1/2} - F_{j-1/2}); a face value reaches
        # cells j-1 .. j+1, an upwind one (either direction) j-2 .. j+2
        i = term.field
        for j in range(nf):
            offsets = set()
            if term.weight is not None and _reads_field(term, j, u0, model.prm, "weight"):
                offsets.add(0)
            if _reads_field(term, j, u0, model.prm, "uf"):
                upwind = j in fam.upwind_faces and getattr(term, "faces", "reconstructed") == "reconstructed"
                offsets |= set(range(-2, 3)) if upwind else {-1, 0, 1}
            if _reads_field(term, j, u0, model.prm, "gf"):
                offsets |= {-1, 0, 1}
            if offsets:
                blocks[i][j] = merge(blocks[i][j], band(sorted(offsets)))
    if fam.holds_mean and forcing:
        for j in range(nf):
            if blocks[I_V][j] is not None and blocks[I_V][j].nnz:
                blocks[I_V][j] = dense()
    for i in range(nf):
        for j in range(nf):
            if blocks[i][j] is None:
                blocks[i][j] = sp.csr_matrix((n, n))
    out = sp.csr_matrix(sp.bmat(blocks))
    out.data[:] = 1.0
    return out


def open_sparsity(model):
    """Pattern of the open tube's Jacobian (granpde.boundary), a scipy sparse matrix.

    Cells: every field on every field through a band of half-width 2 (the
    variable-c families' flux differences), without wrap-around.  The ghosts
    read cells 0, 1 and N-2, N-1 only (and the porous plug the last two
    cells of every field), so they stay inside that band, except the inlet
    clock tau (column N of the v row), read by the first two cells.  The
    flux-integral rows read the cells next to their face and tau.
    """
    nf = len(model.fields)
    n, m = model.n_cells, model.n_state
    rows, cols = [], []
    idx = np.arange(n)
    for off in range(-2, 3):
        keep = (idx + off >= 0) & (idx + off < n)
        rows.append(idx[keep])
        cols.append(idx[keep] + off)
    r1, c1 = np.concatenate(rows), np.concatenate(cols)
    R, C = [], []
    for a in range(nf):
        for b in range(nf):
            R.append(a * m + r1)
            C.append(b * m + c1)
    tau = I_V * m + n
    near = np.r_[0:3, n - 3:n]
    for a in range(nf):
        R.append(a * m + np.arange(2))
        C.append(np.full(2, tau))
        for col in (n, n + 1):
            for b in range(nf):
                R.append(np.full(near.size, a * m + col))
                C.append(b * m + near)
            R.append(np.array([a * m + col]))
            C.append(np.array([tau]))
    R, C = np.concatenate(R), np.concatenate(C)
    out = sp.csr_matrix((np.ones(R.size), (R, C)), shape=(nf * m, nf * m))
    out.data[:] = 1.0
    return out


def colour_columns(pattern) -> np.ndarray:
    """Greedy colouring of the columns of a sparsity pattern.

    Two columns get different colours when they have a non-zero in a common
    row, so all columns of one colour can be perturbed together.

    Parameters
    ----------
    pattern : scipy sparse matrix, shape (m, m)

    Returns
    -------
    ndarray of int, shape (m,)
        Colour of each column (0 ... n_colours - 1).
    """
    csc = sp.csc_matrix(pattern)
    csr = sp.csr_matrix(pattern)
    csc.sort_indices()
    csr.sort_indices()
    return _greedy_colours(csc.indptr.astype(np.int64), csc.indices.astype(np.int64),
                           csr.indptr.astype(np.int64), csr.indices.astype(np.int64), csc.shape[1])


def stencil_colouring(pattern, shape) -> np.ndarray:
    """The fewest colours greedy colouring finds over a few column orders of a stencil pattern.

    Orders: the state's own (field-major), and cell by cell with the cells
    taken in classes j mod q (q = 5 ... 10: a colouring periodic in the
    cells).  On the plug train's pattern this gives 13 colours at N = 256 ...
    8192 against 14-16 for the field-major order alone.
    """
    nf, n = shape
    pattern = sp.csc_matrix(pattern)
    best = colour_columns(pattern)
    for q in range(5, 11):
        cells = np.lexsort((np.arange(n), np.arange(n) % q))
        order = (np.arange(nf)[None, :] * n + cells[:, None]).ravel()
        got = colour_columns(pattern[order][:, order])
        if got.max() < best.max():
            best = np.empty_like(got)
            best[order] = got
    return best


@njit(cache=True, parallel=True)
def _csc_rmatvec_parallel(indptr, indices, data, a):
    """:func:`_csc_rmatvec` with the columns on numba's threads (``solver.threads > 1``), the same sums."""
    m = indptr.size - 1
    out = np.zeros(m)
    for j in prange(m):
        acc = 0.0
        for p in range(indptr[j], indptr[j + 1]):
            acc += data[p] * a[indices[p]]
        out[j] = acc
    return out


@njit(cache=True)
def _csc_rmatvec(indptr, indices, data, a):
    """J^T a for J in CSC (without building the transpose)."""
    m = indptr.size - 1
    out = np.zeros(m)
    for j in range(m):
        acc = 0.0
        for p in range(indptr[j], indptr[j + 1]):
            acc += data[p] * a[indices[p]]
        out[j] = acc
    return out


@njit(cache=True)
def _held_shift(a, u, u_new, e_v):
    """-(a . (u_new - u)) / (a . e_v) as loops (no temporaries; no BLAS threads); 0 when a . e_v = 0."""
    num = 0.0
    den = 0.0
    for q in range(a.size):
        num += a[q] * (u_new[q] - u[q])
        den += a[q] * e_v[q]
    return -num / den if den != 0.0 else 0.0


@njit(cache=True)
def perturbation_rms(U, S):
    """rms over fields and cells of (U_f - <U_f>)/S_f, U (n_fields, N)."""
    nf, n = U.shape
    acc = 0.0
    for f in range(nf):
        m = 0.0
        for j in range(n):
            m += U[f, j]
        m /= n
        for j in range(n):
            w = (U[f, j] - m) / S[f]
            acc += w * w
    return np.sqrt(acc / (nf * n))


@njit(cache=True)
def _greedy_colours(col_ptr, col_rows, row_ptr, row_cols, m):
    """Greedy colouring loop (compiled: at N = 4096 the Python version took 2 s)."""
    colour = np.full(m, -1, dtype=np.int64)
    # stamp[c] == j marks colour c as taken by a neighbour of column j
    stamp = np.full(m + 1, -1, dtype=np.int64)
    for j in range(m):
        for p in range(col_ptr[j], col_ptr[j + 1]):
            i = col_rows[p]
            for q in range(row_ptr[i], row_ptr[i + 1]):
                c = colour[row_cols[q]]
                if c >= 0:
                    stamp[c] = j
        c = 0
        while stamp[c] == j:
            c += 1
        colour[j] = c
    return colour





def compile_jacobian(model):
    """The cached Jacobian module of a model's kernel module (generated, numba ``cache=True``)."""
    return load_companion(model, "granpde_jac", "rhs_local", "jacobian")


_LAYOUTS: dict = {}
_POSITIONS: dict = {}


def _per_model(memo: dict, model, shape, make):
    """``make()`` once per process for each (kernel module, state shape)."""
    key = (model.kernels.__name__, shape)
    if key not in memo:
        memo[key] = make()
    return memo[key]


def _positions(model, shape, pattern):
    """:func:`granpde.jacobian.block_layout` of a model's pattern, kept per process."""
    return _per_model(_POSITIONS, model, shape, lambda: block_layout(pattern, shape))


def _layout(model, shape, parts=1):
    """(pattern, banded layout or None, SuperLU layout or None) of a model's J_loc, kept per process.

    The structure depends only on the generated kernel module (the enabled
    terms and the scheme) and the grid, so repeated solves of one scene
    (a sweep, the benchmark) build it once.
    """
    key = (model.kernels.__name__, shape, parts)
    if key in _LAYOUTS:
        return _LAYOUTS[key]
    nf, n = shape
    if parts > 1:  # the banded layout split into parts (ValueError when it does not split)
        pattern = _layout(model, shape)[0]
        _LAYOUTS[key] = (pattern, BandedSystem(pattern, shape, max_rank=max(64, nf * n // 8), parts=parts), None)
        return _LAYOUTS[key]
    pattern = sp.csc_matrix(jacobian_sparsity(model, forcing=False) + sp.identity(nf * n))
    pattern.sort_indices()
    # The LU works on the cell-major ordering (all fields of cell 0, then
    # cell 1, ...), where a stencil of w cells is a band of half-width
    # (w + 1) n_fields - 1 apart from a few entries (the periodic corners):
    # banded LU with those unknowns as a bordered block (banded.py).  Patterns
    # that are not narrow bands (spectral schemes, filters) keep SuperLU,
    # which on the cell-major ordering without column reordering fills least.
    try:
        banded, lu = BandedSystem(pattern, shape, max_rank=max(64, nf * n // 8), parts=parts), None
    except ValueError:
        banded = None
        perm = np.arange(nf * n).reshape(nf, n).T.ravel()
        tagged = sp.csc_matrix((np.arange(1.0, pattern.nnz + 1), pattern.indices, pattern.indptr), shape=pattern.shape)
        cell = sp.csc_matrix(tagged[perm][:, perm])
        cell.sort_indices()
        col = np.repeat(np.arange(nf * n), np.diff(cell.indptr))
        lu = (cell.data.astype(np.int64) - 1, cell.indices, cell.indptr, np.flatnonzero(cell.indices == col))
    _LAYOUTS[key] = (pattern, banded, lu)
    return _LAYOUTS[key]


_COLOURS: dict = {}


def _colours(model, shape, pattern):
    """:func:`stencil_colouring` of a model's pattern (finite differences only), kept per process."""
    return _per_model(_COLOURS, model, shape, lambda: stencil_colouring(pattern, shape))


class SparseJacobian:
    """The Jacobian of a model's right-hand side: sparse local part plus the forcing's rank one.

    ``J = J_loc + e_v g^T`` (see the module notes).

    Parameters
    ----------
    model : GranularFlowPDE
    central : bool
        Central differences (error ~1e-11 relative; two evaluations per
        colour) or forward ones (~1e-8; one per colour).
    method : {"analytic", "forward", "central", "auto"}, optional
        Overrides ``central``: ``"analytic"`` fills J_loc from the kernels'
        symbolic derivatives (:mod:`granpde.jacobian`, exact to rounding,
        a few rhs evaluations); ``"auto"``: analytic where
        :func:`granpde.jacobian.supported`, else forward differences.

    parts : int
        The banded system's independent parts (:class:`granpde.solvers.banded.BandedSystem`;
        ``solver.threads``); patterns that do not split keep one.

    Attributes
    ----------
    method : str
        The method in use (``"analytic"``, ``"forward"`` or ``"central"``).
    """

    def __init__(self, model, central: bool = True, method: str | None = None, parts: int = 1):
        self.model = model
        if method is None:
            method = "central" if central else "forward"
        nf = len(model.fields)
        # the state's columns (an open tube carries extra unknowns after the cells)
        n = int(getattr(model, "n_state", model.case.domain.points))
        if method in ("auto", "analytic"):
            why = supported(model.family, model.scheme, getattr(model, "boundary", "periodic"), n)
            if why and method == "analytic":
                raise ValueError(f"solver.jacobian = 'analytic': {why}")
            method = "forward" if why else "analytic"
        if method not in ("analytic", "forward", "central"):
            raise ValueError(f"unknown Jacobian method {method!r}")
        self.method = method
        self.central = method == "central"
        self.shape = (nf, n)
        layout = _layout(model, self.shape)
        if parts > 1 and layout[1] is not None:
            try:
                layout = _layout(model, self.shape, parts)
            except ValueError:  # too small to split (the parts would overlap): one part
                pass
        self.pattern, banded, lu = layout
        self.typical = np.repeat(np.abs(model.basic_state_scale()), n).astype(float)
        if method == "analytic":
            self.colour, self.n_colours = None, 0
            # the banded system in parts (solver.threads > 1): the Jacobian's loops on the threads too
            parallel = banded is not None and banded.parts > 1
            self.module = compile_jacobian_kernels(model.family, model.scheme, parallel)
            self.src, rest = _positions(model, self.shape, self.pattern)
            self.rest = reachable(rest, self.module, self.shape)  # the slots outside the pattern a term can write
            self.block = np.zeros((n, nf, nf, 5))  # the cell blocks (granpde.jacobian.scatter), one per solver
        else:
            self.colour = _colours(model, self.shape, self.pattern)
            self.n_colours = int(self.colour.max()) + 1
            self.module = compile_jacobian(model)
        self.gradient = model.family.forcing_gradient
        self.e_v = np.zeros(nf * n)
        self.e_v[I_V * n : (I_V + 1) * n] = 1.0
        self.v_rows = slice(I_V * n, (I_V + 1) * n)
        self.data = np.zeros(self.pattern.nnz)
        #: analytic: the largest magnitude that fell outside the pattern (0 when the pattern is complete)
        self.outside = 0.0
        self.banded = banded.copy() if banded is not None else None
        self.perm = np.arange(nf * n).reshape(nf, n).T.ravel()
        self.iperm = np.argsort(self.perm)
        if lu is not None:
            self.lu_map, self.lu_indices, self.lu_indptr, self.lu_diag = lu

    def evaluate(self, u: np.ndarray) -> np.ndarray:
        """Fill :attr:`data` (J_loc's CSC values) at state u (n_fields, N); returns it."""
        m = self.model
        u = np.ascontiguousarray(u, dtype=float)
        if self.method == "analytic":
            got = self.module.jacobian_local(u, m.prm, m.mult, m.dz, self.src, self.rest, self.block, self.data)
            self.outside = max(self.outside, abs(got))
            return self.data
        self.module.jacobian_data(
            u, m.prm, m.mult, m.dz, self.colour, self.n_colours,
            self.pattern.indices, self.pattern.indptr, self.typical, self.data, self.central,
        )
        return self.data

    def local(self, u: np.ndarray) -> sp.csc_matrix:
        """J_loc at state u (n_fields, N), CSC with the pattern's structure."""
        self.evaluate(u)
        return sp.csc_matrix((self.data.copy(), self.pattern.indices, self.pattern.indptr), shape=self.pattern.shape)

    def factor(self, shift: float):
        """LU of ``shift I - J_loc`` at the last :meth:`local` state; returns ``solve(r)``.

        Banded LU with the bordered block (:mod:`granpde.solvers.banded`) when the pattern is a narrow band
        in the cell-major ordering, SuperLU otherwise.  A banded ``solve`` is
        valid until the next ``factor``.
        """
        if self.banded is not None:
            return self.banded.factor(shift, self.data)
        data = -self.data[self.lu_map]
        data[self.lu_diag] += shift
        perm, iperm = self.perm, self.iperm
        lu = splu(sp.csc_matrix((data, self.lu_indices, self.lu_indptr), shape=self.pattern.shape), permc_spec="NATURAL")

        def solve(r):
            return lu.solve(r[perm])[iperm]

        return solve

    def solver(self, shift: float, g: np.ndarray | None = None):
        """``r -> (shift I - J_loc - e_v g^T)^{-1} r`` at the last :meth:`local` state.

        One LU of ``shift I - J_loc`` (:meth:`factor`) and, for the forcing's
        rank one ``g`` (:meth:`forcing_row`), Sherman-Morrison:
        ``x = y + z (g.y)/(1 - g.z)``, ``y = M0^{-1} r``, ``z = M0^{-1} e_v``.
        """
        lu_solve = self.factor(shift)
        if g is None:
            return lu_solve
        z = lu_solve(self.e_v)
        # (not g @ z: BLAS's threads cost more than they give at these sizes on a busy machine)
        denom = 1.0 - float(np.sum(g * z))

        def solve(r):
            x = lu_solve(r)
            x += z * (float(np.sum(g * x)) / denom)
            return x

        return solve

    def forcing_row(self, u: np.ndarray, J_loc=None, f_loc: np.ndarray | None = None) -> np.ndarray | None:
        """g, the Jacobian row of the forcing (length n_fields N), or None when F is constant.

        ``J_loc``: a sparse J_loc, or None for the last :meth:`evaluate`;
        ``f_loc``: ``rhs_local(u)`` if already at hand.
        """
        if self.gradient is None:
            return None
        m = self.model
        u = np.ascontiguousarray(u, dtype=float).reshape(self.shape)
        if f_loc is None:
            f_loc = m.kernels.rhs_local(u, m.prm, m.mult, m.dz)
        a, b = self.gradient(u, np.asarray(f_loc).reshape(self.shape), m.prm)
        if J_loc is None:
            return _csc_rmatvec(self.pattern.indptr, self.pattern.indices, self.data, a.ravel()) + b.ravel()
        return J_loc.T @ a.ravel() + b.ravel()

    def hold(self, u: np.ndarray, u_new: np.ndarray) -> np.ndarray:
        """u_new (flat, changed in place and returned) moved along e_v so that the mean the forcing holds keeps its value at u.

        Restated in ``templates/rodas_loop.py`` (``_held_shift``) for the compiled loop.

        A held-mean forcing is ``F = -(n . f)/(n . e_v)`` with n the gradient
        of the held quantity Phi (the grain flux <c v> of the plug train, <v>
        of the paper's model), so ``a = dF/df`` (the closure's
        ``forcing_gradient``) is parallel to n: the correction
        ``u_new + d e_v``, ``d = -a(u_m).(u_new - u)/(a(u_m).e_v)`` at the
        midpoint ``u_m``, restores Phi exactly when Phi is bilinear in the
        fields (the midpoint rule is exact for the change of a quadratic) and
        its derivative along e_v is conserved (<c> is: the grain mass is in
        flux form).  Returns u_new itself when nothing is held (F constant, or
        an open tube's extra unknowns).
        """
        if self.gradient is None or self.shape[1] != self.model.case.domain.points:
            return u_new
        mid = (0.5 * (u + u_new)).reshape(self.shape)
        a, _ = self.gradient(mid, mid, self.model.prm)  # a does not depend on f (the second argument)
        d = _held_shift(a.ravel(), u, u_new, self.e_v)
        if d != 0.0:
            u_new[self.v_rows] += d
        return u_new

    def dense(self, u: np.ndarray) -> np.ndarray:
        """The full Jacobian as a dense array (for tests and small problems)."""
        J = self.local(u).toarray()
        g = self.forcing_row(u, sp.csc_matrix(J))
        if g is not None:
            J += np.outer(self.e_v, g)
        return J
