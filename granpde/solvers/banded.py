"""Banded LU with a low-rank border for ``(shift I - J) x = r``.

The Jacobian of a 1D stencil problem is a band in the cell-major ordering
(all fields of cell 0, then of cell 1, ...) of half-width
``(w + 1) n_fields - 1`` for a stencil reaching w cells, apart from a few
rows: the periodic corners (the first and last w cells), or the border rows
and columns of extra unknowns.  Those rows R go into a low-rank correction,

    M = B + E_R C,     M^{-1} r = y - Z S^{-1} C y,   y = B^{-1} r,
    Z = B^{-1} E_R,    S = I + C Z                       (Woodbury),

with B the in-band part (LU with partial pivoting inside the band, the
algorithm of LAPACK's ``dgbtf2``, compiled) and C the out-of-band entries
of the rows R.  Cost: O(m w^2) per factorisation plus rank(R) solves, O(m
(w + rank)) per solve, m = n_fields N.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit


@njit(cache=True)
def band_lu(ab, kl, ku, ipiv):
    """In-place banded LU with partial pivoting (LAPACK ``dgbtf2``), row-of-columns storage.

    ``ab[j, kl + ku + i - j] = A[i, j]`` (column j contiguous; the first kl
    slots of each column receive the fill-in of the pivoting).  Returns the
    index of the first zero pivot, or -1.
    """
    m = ab.shape[0]
    kv = kl + ku
    ju = 0
    bad = -1
    for j in range(m):
        km = min(kl, m - 1 - j)
        jp = 0
        big = abs(ab[j, kv])
        for i in range(1, km + 1):
            a = abs(ab[j, kv + i])
            if a > big:
                big = a
                jp = i
        ipiv[j] = j + jp
        if big == 0.0:
            if bad < 0:
                bad = j
            continue
        ju = max(ju, min(j + ku + jp, m - 1))
        if jp != 0:
            for c in range(j, ju + 1):
                a = ab[c, kv + j - c]
                ab[c, kv + j - c] = ab[c, kv + j + jp - c]
                ab[c, kv + j + jp - c] = a
        if km > 0:
            inv = 1.0 / ab[j, kv]
            for i in range(1, km + 1):
                ab[j, kv + i] *= inv
            for c in range(j + 1, ju + 1):
                t = ab[c, kv + j - c]
                if t != 0.0:
                    for i in range(1, km + 1):
                        ab[c, kv + j + i - c] -= ab[j, kv + i] * t
    return bad


@njit(cache=True)
def band_solve(ab, kl, ku, ipiv, b):
    """Solve with the factors of :func:`band_lu`, in place on b (m,) ."""
    m = ab.shape[0]
    kv = kl + ku
    for j in range(m - 1):
        lm = min(kl, m - 1 - j)
        p = ipiv[j]
        bj = b[p]
        if p != j:
            b[p] = b[j]
            b[j] = bj
        for i in range(1, lm + 1):
            b[j + i] -= ab[j, kv + i] * bj
    for j in range(m - 1, -1, -1):
        bj = b[j] / ab[j, kv]
        b[j] = bj
        for i in range(max(0, j - kv), j):
            b[i] -= ab[j, kv + i - j] * bj


@njit(cache=True)
def factor_system(data, shift, band_pos, diag_pos, out_pos, out_row, out_col, border, ab, ipiv, out_val, Z, Sinv, kl, ku):
    """Scatter ``shift I - J`` (CSC values ``data``) into band and border, LU, Woodbury set-up.

    Returns the first zero pivot or -1.
    """
    ab[:] = 0.0
    flat = ab.reshape(ab.size)
    for p in range(data.size):
        q = band_pos[p]
        if q >= 0:
            flat[q] = -data[p]
        else:
            out_val[out_pos[p]] = -data[p]
    for q in diag_pos:
        flat[q] += shift
    bad = band_lu(ab, kl, ku, ipiv)
    if bad >= 0:
        return bad
    rank = border.size
    if rank:
        m = ab.shape[0]
        col = np.empty(m)
        S = np.eye(rank)
        for k in range(rank):
            col[:] = 0.0
            col[border[k]] = 1.0
            band_solve(ab, kl, ku, ipiv, col)
            Z[k] = col
            for e in range(out_row.size):
                S[out_row[e], k] += out_val[e] * col[out_col[e]]
        Sinv[:] = np.linalg.inv(S)
    return -1


@njit(cache=True)
def solve_system(ab, kl, ku, ipiv, out_row, out_col, out_val, Z, Sinv, cm, r):
    """x = (shift I - J)^{-1} r for the factors of :func:`factor_system`; r, x field-major."""
    m = r.size
    y = np.empty(m)
    for i in range(m):
        y[cm[i]] = r[i]
    band_solve(ab, kl, ku, ipiv, y)
    rank = Z.shape[0]
    if rank:
        w = np.zeros(rank)
        for e in range(out_row.size):
            w[out_row[e]] += out_val[e] * y[out_col[e]]
        c = Sinv @ w
        for k in range(rank):
            ck = c[k]
            zk = Z[k]
            for i in range(m):
                y[i] -= zk[i] * ck
    x = np.empty(m)
    for i in range(m):
        x[i] = y[cm[i]]
    return x


def choose_halfwidth(ri, ci, nf, max_cells=8):
    """Band half-width (in the cell-major ordering) that minimises band plus border work."""
    d = np.abs(ci - ri)
    best = None
    for w in range(max_cells + 1):
        bw = (w + 1) * nf - 1
        rank = np.unique(ri[d > bw]).size
        cost = 2 * bw * bw + 4 * rank * bw + 8 * (3 * bw + 2 * rank)
        if best is None or cost < best[0]:
            best = (cost, bw)
    return best[1]


class BandedSystem:
    """``shift I - J`` for a fixed pattern: factor from CSC values, then solve.

    Parameters
    ----------
    pattern : scipy sparse matrix (m, m)
        Structure of J in the field-major ordering of a state (n_fields, n)
        (``u.ravel()``); J's values are given in its sorted CSC order.
    shape : (n_fields, n)
    max_rank : int, optional
        Refuse (``ValueError``) a pattern whose border would have more rows
        (not a narrow band: spectral schemes, filters).
    """

    def __init__(self, pattern, shape, max_rank: int | None = None):
        nf, n = shape
        m = nf * n
        csc = sp.csc_matrix(pattern)
        csc.sort_indices()
        self.pattern = csc
        rows = csc.indices.astype(np.int64)
        cols = np.repeat(np.arange(m), np.diff(csc.indptr))
        cm = ((np.arange(m) % n) * nf + np.arange(m) // n).astype(np.int64)
        ri, ci = cm[rows], cm[cols]
        bw = choose_halfwidth(ri, ci, nf)
        self.kl = self.ku = kl = ku = int(bw)
        ldab = 2 * kl + ku + 1
        outside = np.abs(ci - ri) > bw
        border = np.unique(ri[outside]).astype(np.int64)
        if max_rank is not None and (border.size > max_rank or 4 * bw >= m):
            raise ValueError(f"not a narrow band: half-width {bw}, {border.size} border rows of {m}")
        rank_of = -np.ones(m, dtype=np.int64)
        rank_of[border] = np.arange(border.size)
        self.band_pos = np.where(outside, -1, ci * ldab + (kl + ku + ri - ci)).astype(np.int64)
        self.out_pos = -np.ones(rows.size, dtype=np.int64)
        self.out_pos[outside] = np.arange(int(outside.sum()))
        self.out_row = rank_of[ri[outside]].astype(np.int64)
        self.out_col = ci[outside].astype(np.int64)
        self.out_val = np.zeros(int(outside.sum()))
        self.diag_pos = (np.arange(m) * ldab + kl + ku).astype(np.int64)
        self.border = border
        self.ab = np.zeros((m, ldab))
        self.ipiv = np.zeros(m, dtype=np.int64)
        self.Z = np.zeros((border.size, m))
        self.Sinv = np.zeros((border.size, border.size))
        self.cm = cm
        self.rank = border.size

    def factor(self, shift: float, data: np.ndarray):
        """Factor ``shift I - J`` (J's CSC values ``data``); returns ``solve(r)``."""
        bad = factor_system(data, float(shift), self.band_pos, self.diag_pos, self.out_pos, self.out_row, self.out_col,
                            self.border, self.ab, self.ipiv, self.out_val, self.Z, self.Sinv, self.kl, self.ku)
        if bad >= 0:
            raise np.linalg.LinAlgError(f"singular matrix: zero pivot in row {bad} of the banded LU")
        return self.solve

    def solve(self, r: np.ndarray) -> np.ndarray:
        return solve_system(self.ab, self.kl, self.ku, self.ipiv, self.out_row, self.out_col, self.out_val,
                            self.Z, self.Sinv, self.cm, np.ascontiguousarray(r, dtype=float))
