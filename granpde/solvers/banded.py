"""Banded LU with a bordered (Schur) block for ``(shift I - J) x = r``.

The Jacobian of a 1D stencil problem is a band in the cell-major ordering
(all fields of cell 0, then of cell 1, ...) of half-width
``(w + 1) n_fields - 1`` for a stencil reaching w cells, apart from a few
entries: the periodic corners (cells 0 .. w-1 against the last w cells), or
the rows and columns of extra unknowns (an open tube's accumulators).  A
small set S of unknowns covers every such entry (greedy vertex cover; the
periodic case: the first w cells, |S| = w n_fields).  Ordering S last,

    M = [[B, E], [F, G]],   B banded,
    x_S = (G - F B^{-1} E)^{-1} (r_S - F B^{-1} r_B),   x_B = B^{-1} r_B - (B^{-1} E) x_S,

with B's LU by partial pivoting inside the band (the algorithm of LAPACK's
``dgbtf2``, compiled so that the scatter, the LU and the Schur block are one
call; at N = 256 it took 0.6x the time of scipy's ``dgbtrf`` and 0.85x of
``dgbtrs``, and 0.12-0.14x of SuperLU on the periodic matrix:
docs/benchmarks.md).  Cost: O(m w^2) plus |S| banded
solves per factorisation, O(m (w + |S|)) per solve, m = n_fields n.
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
    z = np.zeros((0, 0))
    zi = np.zeros(0, dtype=np.int64)
    return _band_lu(ab, kl, ku, ipiv, False, z, z, zi, zi, np.zeros(0))


@njit(cache=True)
def band_lu_compact(ab, kl, ku, ipiv, Lc, Uc, fptr, frow, fval):
    """:func:`band_lu`, each finished column also copied into the compact factors of :func:`compact_solve`.

    ``Lc[j, i - 1]`` = L[j + i, j] (i = 1 .. kl), ``Uc[j, q]`` = U[j - ku + q, j]
    (q = ku: the diagonal), and the pivoting's fill-in above U's band (rows
    j - kl - ku .. j - ku - 1 of column j) as a list per column: the
    nonzeros of column j are ``frow[fptr[j]:fptr[j + 1]]``, ``fval[...]``.
    ``ab`` holds 2 kl + ku + 1 slots per column, of which a solve without
    fill reads kl + ku + 1; the forward and the backward pass of a solve
    then each stream one contiguous array of kl or ku + 1 per row instead
    of the whole band (at N = 4096, 2.5 MB: more than this machine's L2).
    Column j is final after step j of the elimination (later steps change
    only columns > j), so it is copied while it is in cache.
    """
    return _band_lu(ab, kl, ku, ipiv, True, Lc, Uc, fptr, frow, fval)


@njit(cache=True)
def _band_lu(ab, kl, ku, ipiv, compact, Lc, Uc, fptr, frow, fval):
    m = ab.shape[0]
    kv = kl + ku
    ju = 0
    bad = -1
    swapped = False  # a row swap so far: only then can a column hold fill-in above U's band
    nfill = 0
    if compact:
        fptr[0] = 0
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
        else:
            ju = max(ju, min(j + ku + jp, m - 1))
            if jp != 0:
                swapped = True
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
        if compact:
            for i in range(kl):
                Lc[j, i] = ab[j, kv + 1 + i]
            for q in range(ku + 1):
                Uc[j, q] = ab[j, kl + q]
            if swapped:
                for q in range(kl):
                    a = ab[j, q]
                    if a != 0.0 and j - kv + q >= 0:
                        frow[nfill] = j - kv + q
                        fval[nfill] = a
                        nfill += 1
            fptr[j + 1] = nfill
    return bad


@njit(cache=True)
def upper_width(kl, ku, ipiv):
    """Band width of U above the diagonal: ku when no row was swapped (U is then the LU without
    pivoting, whose band is A's), else kl + ku (the pivoting's fill-in)."""
    for j in range(ipiv.size):
        if ipiv[j] != j:
            return kl + ku
    return ku


@njit(cache=True)
def band_solve(ab, kl, ku, ipiv, b):
    """Solve with the factors of :func:`band_lu`, in place on b (m,) ."""
    m = ab.shape[0]
    kv = kl + ku
    uw = upper_width(kl, ku, ipiv)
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
        for i in range(max(0, j - uw), j):
            b[i] -= ab[j, kv + i - j] * bj


@njit(cache=True)
def compact_solve(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, b):
    """:func:`band_solve` with the factors of :func:`band_lu_compact`, in place on b (m,).

    The same operations in the same order on every entry (the fill-in's
    zeros skipped), so the same result to the bit.
    """
    m = Lc.shape[0]
    for j in range(m - 1):
        lm = min(kl, m - 1 - j)
        p = ipiv[j]
        bj = b[p]
        if p != j:
            b[p] = b[j]
            b[j] = bj
        for i in range(lm):
            b[j + 1 + i] -= Lc[j, i] * bj
    for j in range(m - 1, -1, -1):
        bj = b[j] / Uc[j, ku]
        b[j] = bj
        for p in range(fptr[j], fptr[j + 1]):
            b[frow[p]] -= fval[p] * bj
        lo = max(0, j - ku)
        for i in range(lo, j):
            b[i] -= Uc[j, ku + i - j] * bj


#: magnitudes below this are set to zero in :func:`band_solve_many` (see there)
TINY = 1e-200


@njit(cache=True)
def band_solve_many(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, b):
    """:func:`compact_solve` for the columns of b (m, k) at once (one pass over the factors).

    Entries that fall below :data:`TINY` are set to zero as they are reached:
    the Schur block's columns B^{-1} E start from a few unknowns at the ends
    of the band and decay geometrically away from them, through the subnormal
    range (~100x slower arithmetic) to zero.  At N = 4096 that made the Schur
    block 3.6x the time of the LU (2.3 of 3.4 ms per factorisation).  The
    change is below 1e-200 in absolute value (the columns are O(1e-6 .. 1)).
    """
    m = Lc.shape[0]
    k = b.shape[1]
    for j in range(m - 1):
        lm = min(kl, m - 1 - j)
        p = ipiv[j]
        if p != j:
            for c in range(k):
                t = b[p, c]
                b[p, c] = b[j, c]
                b[j, c] = t
        for c in range(k):
            if abs(b[j, c]) < TINY:
                b[j, c] = 0.0
        for i in range(lm):
            a = Lc[j, i]
            if a != 0.0:
                for c in range(k):
                    b[j + 1 + i, c] -= a * b[j, c]
    for j in range(m - 1, -1, -1):
        inv = 1.0 / Uc[j, ku]
        for c in range(k):
            x = b[j, c] * inv
            b[j, c] = x if abs(x) >= TINY else 0.0
        for q in range(fptr[j], fptr[j + 1]):
            a = fval[q]
            i = frow[q]
            for c in range(k):
                b[i, c] -= a * b[j, c]
        for i in range(max(0, j - ku), j):
            a = Uc[j, ku + i - j]
            if a != 0.0:
                for c in range(k):
                    b[i, c] -= a * b[j, c]


@njit(cache=True)
def factor_system(data, shift, pos, kind, ab, ipiv, E_val, F_val, G, Z, Sinv, E_row, E_col, F_row, F_col, kl, ku, Zr,
                  Lc, Uc, fptr, frow, fval):
    """Scatter ``shift I - J`` (J's CSC values ``data``) into B, E, F, G; LU of B; Schur complement.

    ``kind[p]``: 0 band (``pos`` a flat index of ``ab``), 1 E, 2 F (``pos``
    the entry's slot), 3 G (``pos`` = row * s + col).  Returns the first
    zero pivot of B or -1.  ``Zr[k] = (lo, hi)``: Z[k, lo:hi] is zero
    (:func:`_negligible_run`), which :func:`solve_system` skips.  ``Lc``, ``Uc``, ``fptr``,
    ``frow``, ``fval``: B's factors for the solves (:func:`band_lu_compact`).
    """
    ab[:] = 0.0
    G[:] = 0.0
    flat = ab.reshape(ab.size)
    gflat = G.reshape(G.size)
    nb = ab.shape[0]
    for p in range(data.size):
        k = kind[p]
        if k == 0:
            flat[pos[p]] = -data[p]
        elif k == 1:
            E_val[pos[p]] = -data[p]
        elif k == 2:
            F_val[pos[p]] = -data[p]
        else:
            gflat[pos[p]] = -data[p]
    ldab = ab.shape[1]
    for i in range(nb):
        flat[i * ldab + kl + ku] += shift
    s = G.shape[0]
    for k in range(s):
        G[k, k] += shift
    bad = band_lu_compact(ab, kl, ku, ipiv, Lc, Uc, fptr, frow, fval)
    if bad >= 0 or s == 0:
        return bad
    S = G.copy()
    cols = np.zeros((nb, s))
    for e in range(E_row.size):
        cols[E_row[e], E_col[e]] = E_val[e]
    band_solve_many(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, cols)  # B^{-1} E, all columns in one pass
    for k in range(s):
        Z[k] = cols[:, k]
        lo, hi = _negligible_run(Z[k])
        Zr[k, 0], Zr[k, 1] = lo, hi
        for i in range(lo, hi):
            Z[k, i] = 0.0
            cols[i, k] = 0.0
    for e in range(F_row.size):
        for k in range(s):
            S[F_row[e], k] -= F_val[e] * cols[F_col[e], k]
    Sinv[:] = np.linalg.inv(S)
    return -1


#: entries of a Schur column below this fraction of its largest are negligible (:func:`_negligible_run`)
NEGLIGIBLE = 1e-30


@njit(cache=True)
def _negligible_run(z):
    """(lo, hi): the longest run of consecutive entries below NEGLIGIBLE max|z|, or (0, 0).

    A column B^{-1} E of the periodic corners is large next to the band's two
    ends and decays geometrically towards the middle (at N = 4096 and a
    step of 1e-2 s, 59 % of its entries were below 1e-30 of its largest).
    Setting that run to zero changes the solution by ~1e-30 relative (far
    below rounding) and lets each solve skip it.  The longest run, not the
    stretch from the first small entry to the last: the fields interleave
    in the band's ordering, and a field whose entries are (near) zero made
    the first small entry an early one, so that no run was found at all
    (the saturated long tube at h = 5 ms: 2200-4400 of 12282 entries per
    column above the threshold, none skipped).
    """
    n = z.size
    big = 0.0
    for i in range(n):
        a = abs(z[i])
        if a > big:
            big = a
    thr = NEGLIGIBLE * big
    lo = hi = 0
    start = -1
    for i in range(n + 1):
        if i < n and abs(z[i]) < thr:
            if start < 0:
                start = i
        elif start >= 0:
            if i - start > hi - lo:
                lo, hi = start, i
            start = -1
    return lo, hi


@njit(cache=True)
def solve_system(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, F_row, F_col, F_val, Z, Sinv, band_index, sep_index, r, Zr):
    """x = M^{-1} r with the factors of :func:`factor_system`; r and x in the state's (field-major) order."""
    nb = Lc.shape[0]
    s = Sinv.shape[0]
    y = np.empty(nb)
    for i in range(nb):
        y[i] = r[band_index[i]]
    compact_solve(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, y)
    x = np.empty(r.size)
    if s:
        w = np.empty(s)
        for k in range(s):
            w[k] = r[sep_index[k]]
        for e in range(F_row.size):
            w[F_row[e]] -= F_val[e] * y[F_col[e]]
        xs = Sinv @ w
        skips = False
        for k in range(s):
            x[sep_index[k]] = xs[k]
            skips = skips or Zr[k, 1] > Zr[k, 0]
        if not skips:  # one pass over y (the same subtractions in the same order as below)
            for i in range(nb):
                t = y[i]
                for k in range(s):
                    t -= Z[k, i] * xs[k]
                y[i] = t
        else:
            for k in range(s):
                c = xs[k]
                zk = Z[k]
                for i in range(Zr[k, 0]):
                    y[i] -= zk[i] * c
                for i in range(Zr[k, 1] if Zr[k, 1] > Zr[k, 0] else Zr[k, 0], nb):
                    y[i] -= zk[i] * c
    for i in range(nb):
        x[band_index[i]] = y[i]
    return x


def _cover(ri, ci, limit):
    """Greedy vertex cover of the entries (ri, ci) (off the diagonal): unknowns to take out of the band."""
    keep = ri != ci
    ri, ci = ri[keep], ci[keep]
    chosen = []
    while ri.size:
        if len(chosen) >= limit:
            return None
        v = int(np.argmax(np.bincount(np.concatenate([ri, ci]))))
        chosen.append(v)
        keep = (ri != v) & (ci != v)
        ri, ci = ri[keep], ci[keep]
    return np.array(sorted(chosen), dtype=np.int64)


class BandedSystem:
    """``shift I - J`` for a fixed pattern: factor from CSC values, then solve.

    Parameters
    ----------
    pattern : scipy sparse matrix (m, m)
        Structure of J in the field-major ordering of a state (n_fields, n)
        (``u.ravel()``); J's values are given in its sorted CSC order.
    shape : (n_fields, n)
    max_rank : int
        Refuse (``ValueError``) a pattern that needs a larger separator (not a
        narrow band: spectral schemes, filters).

    Attributes
    ----------
    kl, ku : int
        Band half-widths of B.
    rank : int
        Size of the separator S.
    """

    def __init__(self, pattern, shape, max_rank: int = 64):
        nf, n = shape
        m = nf * n
        csc = sp.csc_matrix(pattern)
        csc.sort_indices()
        rows = csc.indices.astype(np.int64)
        cols = np.repeat(np.arange(m), np.diff(csc.indptr))
        cm = ((np.arange(m) % n) * nf + np.arange(m) // n).astype(np.int64)
        ri, ci = cm[rows], cm[cols]
        best = None
        for w in range(9):  # stencils reach a few cells; the cost decides
            bw = (w + 1) * nf - 1
            far = np.abs(ci - ri) > bw
            # a separator unknown covers at most its row and column
            if far.sum() > min(max_rank, 64) * (2 * np.bincount(ri).max() + 2):
                continue
            sep = _cover(ri[far], ci[far], max_rank)
            if sep is None or 4 * bw >= m:
                continue
            cost = 2 * bw * bw + 4 * sep.size * bw + 8 * (3 * bw + 2 * sep.size)
            if best is None or cost < best[0]:
                best = (cost, bw, sep)
        if best is None:
            raise ValueError(f"not a narrow band: no band with a separator of <= {max_rank} unknowns")
        _, bw, sep = best
        self.kl = self.ku = kl = ku = int(bw)
        self.rank = s = sep.size
        ldab = 2 * kl + ku + 1
        in_sep = np.zeros(m, dtype=bool)
        in_sep[sep] = True
        # positions: band unknowns keep their cell-major order, separator last
        bpos = np.cumsum(~in_sep) - 1
        spos = np.cumsum(in_sep) - 1
        rs, cs = in_sep[ri], in_sep[ci]
        kind = np.where(~rs & ~cs, 0, np.where(~rs & cs, 1, np.where(rs & ~cs, 2, 3))).astype(np.int64)
        pos = np.zeros(rows.size, dtype=np.int64)
        b = kind == 0
        pos[b] = bpos[ci[b]] * ldab + (kl + ku + bpos[ri[b]] - bpos[ci[b]])
        e, f, g = kind == 1, kind == 2, kind == 3
        pos[e] = np.arange(int(e.sum()))
        pos[f] = np.arange(int(f.sum()))
        pos[g] = spos[ri[g]] * s + spos[ci[g]]
        self.kind, self.pos = kind, pos
        self.E_row, self.E_col = bpos[ri[e]].astype(np.int64), spos[ci[e]].astype(np.int64)
        self.F_row, self.F_col = spos[ri[f]].astype(np.int64), bpos[ci[f]].astype(np.int64)
        self.E_val, self.F_val = np.zeros(int(e.sum())), np.zeros(int(f.sum()))
        field_major = np.argsort(cm)  # cell-major position -> index in u.ravel()
        self.band_index = field_major[~in_sep].astype(np.int64)
        self.sep_index = field_major[in_sep].astype(np.int64)
        self.ab = np.zeros((m - s, ldab))
        self.ipiv = np.zeros(m - s, dtype=np.int64)
        self.G = np.zeros((s, s))
        self.Z = np.zeros((s, m - s))
        self.Sinv = np.zeros((s, s))
        self.Zr = np.zeros((s, 2), dtype=np.int64)
        self.Lc, self.Uc = np.zeros((m - s, kl)), np.zeros((m - s, ku + 1))
        self.fptr = np.zeros(m - s + 1, dtype=np.int64)
        self.frow, self.fval = np.zeros((m - s) * kl, dtype=np.int64), np.zeros((m - s) * kl)

    def copy(self) -> BandedSystem:
        """The same layout with work arrays of its own."""
        new = object.__new__(BandedSystem)
        new.__dict__.update(self.__dict__)
        for name in ("ab", "ipiv", "G", "Z", "Sinv", "E_val", "F_val", "Zr", "Lc", "Uc", "fptr", "frow", "fval"):
            setattr(new, name, np.zeros_like(getattr(self, name)))
        return new

    def factor(self, shift: float, data: np.ndarray):
        """Factor ``shift I - J`` (J's CSC values ``data``); returns ``solve(r)``, valid until the next call."""
        bad = factor_system(data, float(shift), self.pos, self.kind, self.ab, self.ipiv, self.E_val,
                            self.F_val, self.G, self.Z, self.Sinv, self.E_row, self.E_col, self.F_row, self.F_col,
                            self.kl, self.ku, self.Zr, self.Lc, self.Uc, self.fptr, self.frow, self.fval)
        if bad >= 0:
            raise np.linalg.LinAlgError(f"singular matrix: zero pivot in row {bad} of the banded LU")
        return self.solve

    def solve(self, r: np.ndarray) -> np.ndarray:
        return solve_system(self.Lc, self.Uc, self.kl, self.ku, self.ipiv, self.fptr, self.frow, self.fval, self.F_row, self.F_col, self.F_val, self.Z,
                            self.Sinv, self.band_index, self.sep_index, np.ascontiguousarray(r, dtype=float), self.Zr)
