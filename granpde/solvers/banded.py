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
from numba import njit, prange

#: the band's half-widths as compile-time constants: 0 here (the kl, ku arguments are used); a copy of
#: this module generated for one band (:func:`granpde.solvers.rodas4.banded_module`) sets them, so that
#: numba compiles the LU's and the solves' inner loops with constant trip counts (unrolled, vectorised:
#: at kl = ku = 8, N = 256, the LU 43 -> 30 us and a solve 13.3 -> 10.2 us, the same bits;
#: docs/benchmarks.md, issue 17 session 5)
KL = 0
KU = 0

#: numba's fastmath flags of the solves: multiply-adds fused (one rounding, and the latency of one
#: instruction on the solves' chain of dependent rows: a solve at N = 256 14.5 -> 10.7 us with the
#: diagonal's reciprocal; docs/benchmarks.md, issue 17 session 6).  Not for the LU and the Schur
#: columns, which it made slower.
CONTRACT = {"contract"}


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
    (q < ku; ``Uc[j, ku]`` = 1/U[j, j], the diagonal's reciprocal, 0 for a zero pivot), and the pivoting's fill-in above U's band (rows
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


# Unsigned indices: an index that LLVM cannot prove non-negative (``kv + j - c``, a position read from an
# array) gets numba's negative-index check (wrap-around) on every access, which also keeps a loop from
# vectorising.  The LU's updates, the factorisation's scatter and the Schur columns' backward pass index
# with ``np.uint64`` (no check) where the index is known to be >= 0: the same operations, the same bits;
# at N = 256 the LU 37 -> 29 us, the scatter 8.9 -> 7.5 us, band_solve_many 32 -> 30 us (docs/benchmarks.md,
# issue 17 session 8).  (Slices as views instead cost an NRT reference count each: the LU 82 us.)
@njit(cache=True, inline="always")
def _pivot(ab, j, km, kv):
    """The largest |entry| of column j on and below the diagonal (km rows below) and its offset."""
    jp = 0
    big = abs(ab[j, kv])
    for i in range(1, km + 1):
        a = abs(ab[j, kv + i])
        if a > big:
            big = a
            jp = i
    return jp, big


@njit(cache=True, inline="always")
def _eliminate(ab, j, km, ju, kv):
    """Column j's multipliers (km of them) and their update of columns j + 1 .. ju."""
    inv = 1.0 / ab[j, kv]
    for i in range(1, km + 1):
        ab[j, kv + i] *= inv
    for c in range(j + 1, ju + 1):
        o = np.uint64(kv + j - c)  # >= 0 (unsigned: see above _pivot)
        t = ab[c, o]
        if t != 0.0:
            for i in range(1, km + 1):
                ab[c, o + np.uint64(i)] -= ab[j, kv + i] * t


@njit(cache=True)
def _band_lu(ab, kl, ku, ipiv, compact, Lc, Uc, fptr, frow, fval):
    if KL:  # a copy of this module for one band: the widths as constants
        kl, ku = KL, KU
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
        # (the full columns with kl itself: a constant trip count where kl is one)
        jp, big = _pivot(ab, j, kl, kv) if km == kl else _pivot(ab, j, km, kv)
        ipiv[j] = j + jp
        if big == 0.0:
            if bad < 0:
                bad = j
        else:
            ju = max(ju, min(j + ku + jp, m - 1))
            if jp != 0:
                swapped = True
                for c in range(j, ju + 1):
                    o, q = np.uint64(kv + j - c), np.uint64(kv + j + jp - c)  # >= 0 (unsigned: see above _pivot)
                    a = ab[c, o]
                    ab[c, o] = ab[c, q]
                    ab[c, q] = a
            if km == kl and km > 0:
                _eliminate(ab, j, kl, ju, kv)
            elif km > 0:
                _eliminate(ab, j, km, ju, kv)
        if compact:
            for i in range(kl):
                Lc[j, i] = ab[j, kv + 1 + i]
            for q in range(ku):
                Uc[j, q] = ab[j, kl + q]
            # the diagonal's reciprocal: the solves multiply (a division was on their critical path)
            Uc[j, ku] = 1.0 / ab[j, kv] if ab[j, kv] != 0.0 else 0.0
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


@njit(cache=True, fastmath=CONTRACT)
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
        bj = b[j] * (1.0 / ab[j, kv])  # as compact_solve's (the stored reciprocal)
        b[j] = bj
        for i in range(max(0, j - uw), j):
            b[i] -= ab[j, kv + i - j] * bj


@njit(cache=True, fastmath=CONTRACT)
def compact_solve(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, b):
    """:func:`band_solve` with the factors of :func:`band_lu_compact`, in place on b (m,).

    The same operations in the same order on every entry (the fill-in's
    zeros skipped), so the same result to the bit.  The rows a full band
    away from the ends loop over kl and ku themselves (constants in a copy
    of this module for one band: :data:`KL`); for kl = ku = 8 those rows
    keep the rows they update in registers (:func:`_forward8`,
    :func:`_backward8`).
    """
    if KL:
        kl, ku = KL, KU
    m = Lc.shape[0]
    window = KL == 8 and KU == 8 and m > 2 * KL + 1  # the band of three fields and a two-cell stencil
    j0 = _forward8(Lc, ipiv, b) if window else 0  # the full rows in registers: rows j0 .. on as loops
    for j in range(j0, m - 1):
        p = ipiv[j]
        bj = b[p]
        if p != j:
            b[p] = b[j]
            b[j] = bj
        if j < m - 1 - kl:
            for i in range(kl):
                b[j + 1 + i] -= Lc[j, i] * bj
        else:
            for i in range(m - 1 - j):
                b[j + 1 + i] -= Lc[j, i] * bj
    j1 = _backward8(Uc, fptr, frow, fval, b) if window else m - 1  # rows j1 .. 0 as loops
    for j in range(j1, -1, -1):
        bj = b[j] * Uc[j, ku]
        b[j] = bj
        for p in range(fptr[j], fptr[j + 1]):
            b[frow[p]] -= fval[p] * bj
        if j >= ku:
            for i in range(ku):
                b[j - ku + i] -= Uc[j, i] * bj
        else:
            for i in range(j):
                b[i] -= Uc[j, ku + i - j] * bj


# The solves' passes for kl = ku = 8 with the nine rows a step reads and updates held in locals
# (registers), not re-read from b: a pass over b is a chain of dependent rows (row j + 1 needs b[j + 1]
# from row j's update), which through memory costs a store and its reload on every row (~10 cycles
# a row), in registers one fused multiply-add.  The same operations on every entry in the same order
# as the loops of compact_solve, so the same bits (tests); 6.5 -> 4.4 us a solve at N = 256
# (docs/benchmarks.md, issue 17 session 8).
@njit(cache=True, fastmath=CONTRACT)
def _forward8(Lc, ipiv, b):
    """The forward pass of :func:`compact_solve` (kl = 8) over its full rows 0 .. m - 10; returns m - 9,
    the first row left to the loops.  A row swap spills the window to b, swaps there and reloads it."""
    m = Lc.shape[0]
    J = m - 9
    x0, x1, x2, x3, x4, x5, x6, x7, x8 = b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8]
    for j in range(J):
        p = ipiv[j]
        if p != j:
            b[j], b[j + 1], b[j + 2], b[j + 3], b[j + 4], b[j + 5], b[j + 6], b[j + 7], b[j + 8] = \
                x0, x1, x2, x3, x4, x5, x6, x7, x8
            t = b[p]
            b[p] = b[j]
            b[j] = t
            x0, x1, x2, x3, x4, x5, x6, x7, x8 = \
                b[j], b[j + 1], b[j + 2], b[j + 3], b[j + 4], b[j + 5], b[j + 6], b[j + 7], b[j + 8]
        bj = x0
        b[j] = bj
        L = Lc[j]
        x0 = x1 - L[0] * bj
        x1 = x2 - L[1] * bj
        x2 = x3 - L[2] * bj
        x3 = x4 - L[3] * bj
        x4 = x5 - L[4] * bj
        x5 = x6 - L[5] * bj
        x6 = x7 - L[6] * bj
        x7 = x8 - L[7] * bj
        x8 = b[j + 9]
    b[J], b[J + 1], b[J + 2], b[J + 3], b[J + 4], b[J + 5], b[J + 6], b[J + 7], b[J + 8] = \
        x0, x1, x2, x3, x4, x5, x6, x7, x8
    return J


@njit(cache=True, fastmath=CONTRACT)
def _backward8(Uc, fptr, frow, fval, b):
    """The backward pass of :func:`compact_solve` (ku = 8) over its full rows m - 1 .. 8; returns 7, the
    first row left to the loops.  The window is rows j - 8 .. j; the pivoting's fill-in (rows j - 16 ..
    j - 9, below the window) goes to b, before its rows enter the window."""
    m = Uc.shape[0]
    x0, x1, x2, x3, x4, x5, x6, x7, x8 = b[m - 9], b[m - 8], b[m - 7], b[m - 6], b[m - 5], b[m - 4], b[m - 3], \
        b[m - 2], b[m - 1]
    for j in range(m - 1, 7, -1):
        U = Uc[j]
        bj = x8 * U[8]
        b[j] = bj
        for p in range(fptr[j], fptr[j + 1]):
            b[frow[p]] -= fval[p] * bj
        x8 = x7 - U[7] * bj
        x7 = x6 - U[6] * bj
        x6 = x5 - U[5] * bj
        x5 = x4 - U[4] * bj
        x4 = x3 - U[3] * bj
        x3 = x2 - U[2] * bj
        x2 = x1 - U[1] * bj
        x1 = x0 - U[0] * bj
        if j > 8:
            x0 = b[j - 9]
    b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7] = x1, x2, x3, x4, x5, x6, x7, x8
    return 7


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
        inv = Uc[j, ku]
        for c in range(k):
            x = b[j, c] * inv
            b[j, c] = x if abs(x) >= TINY else 0.0
        for q in range(fptr[j], fptr[j + 1]):
            a = fval[q]
            i = np.uint64(frow[q])  # >= 0 (unsigned: see above _pivot)
            for c in range(k):
                b[i, c] -= a * b[j, c]
        for i in range(max(0, j - ku), j):
            a = Uc[j, np.uint64(ku + i - j)]
            if a != 0.0:
                for c in range(k):
                    b[i, c] -= a * b[j, c]


@njit(cache=True)
def factor_system(data, shift, pos, kind, ab, ipiv, E_val, F_val, G, Z, Sinv, E_row, E_col, F_row, F_col, kl, ku, Zr,
                  Lc, Uc, fptr, frow, fval, plo, sgrp):
    """Scatter ``shift I - J`` (J's CSC values ``data``) into B, E, F, G; LU of B; Schur complement.

    ``kind[p]``: 0 band (``pos`` a flat index of ``ab``), 1 E, 2 F (``pos``
    the entry's slot), 3 G (``pos`` = row * s + col).  Returns the first
    zero pivot of B or -1.  ``Zr[k] = (lo, hi)``: Z[k, lo:hi] is zero
    (:func:`_negligible_run`), which :func:`solve_system` skips.  ``Lc``, ``Uc``, ``fptr``,
    ``frow``, ``fval``: B's factors for the solves (:func:`band_lu_compact`).  ``plo``, ``sgrp``: unused
    here (one part); the signature of :func:`factor_parts`, so that the compiled try calls either.
    """
    ab[:] = 0.0
    G[:] = 0.0
    flat = ab.reshape(ab.size)
    gflat = G.reshape(G.size)
    nb = ab.shape[0]
    for p in range(data.size):
        k = kind[p]
        q = np.uint64(pos[p])  # >= 0 (unsigned: see above _pivot)
        if k == 0:
            flat[q] = -data[p]
        elif k == 1:
            E_val[q] = -data[p]
        elif k == 2:
            F_val[q] = -data[p]
        else:
            gflat[q] = -data[p]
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
        zk = Z[k]
        big = small = abs(cols[0, k]) if nb else 0.0
        for i in range(nb):
            a = cols[i, k]
            zk[i] = a
            a = abs(a)
            if a > big:
                big = a
            if a < small:
                small = a
        # a column without a negligible entry (the periodic corners' at N = 256) has no run to look for: the
        # copy finds that (a factorisation 79 -> 73 us at N = 256; docs/benchmarks.md, issue 17 session 6)
        lo, hi = _negligible_run(zk) if small < NEGLIGIBLE * big else (0, 0)
        Zr[k, 0], Zr[k, 1] = lo, hi
        for i in range(lo, hi):
            Z[k, i] = 0.0
            cols[i, k] = 0.0
    for e in range(F_row.size):
        for k in range(s):
            S[F_row[e], k] -= F_val[e] * cols[F_col[e], k]
    Si = np.linalg.inv(S)
    for i in range(s):  # element loops: a slice assignment compiles a shape-error path (string formatting)
        for k in range(s):
            Sinv[i, k] = Si[i, k]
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


@njit(cache=True, fastmath=CONTRACT, inline="always")
def _axpy_tail(y, z, c):
    """y -= z c over two views of the same length, indexed from 0 (a loop that vectorises)."""
    for i in range(y.size):
        y[i] -= z[i] * c


@njit(cache=True, fastmath=CONTRACT)
def solve_system(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, F_row, F_col, F_val, Z, Sinv, band_index, sep_index, r, Zr, plo,
                 y, x):
    """x = M^{-1} r with the factors of :func:`factor_system`; r and x in the state's (field-major) order.

    ``y`` (nb,): work; ``x`` (r.size,): the result, returned (the caller's arrays: at N = 256 the two
    allocations per solve, the copy of the result and the BLAS call for ``Sinv w`` were ~1.5 us of a
    10.7 us solve; docs/benchmarks.md, issue 17 session 6).  ``plo`` unused (one part; the signature of
    :func:`solve_parts`)."""
    nb = Lc.shape[0]
    s = Sinv.shape[0]
    for i in range(nb):
        y[i] = r[band_index[i]]
    compact_solve(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, y)
    if s:
        w = np.empty(s)
        for k in range(s):
            w[k] = r[sep_index[k]]
        for e in range(F_row.size):
            w[F_row[e]] -= F_val[e] * y[F_col[e]]
        xs = np.empty(s)
        for k in range(s):
            t = 0.0
            for q in range(s):
                t += Sinv[k, q] * w[q]
            xs[k] = t
        for k in range(s):
            x[sep_index[k]] = xs[k]
        # one contiguous pass over y per Schur column, around its negligible run (a pass over y with
        # the columns' sum per entry, kept while no column had a run, was the same subtractions in the
        # same order but 2.6 against 1.0 us at N = 256, 61 against 15 us at N = 4096: a chain per entry).
        # The pass after the run goes over views that start at the run's end: a loop from a start that
        # LLVM cannot prove non-negative keeps numba's negative-index check on every entry and is not
        # vectorised (2.65 against 0.51 us for the six columns at N = 256, the same bits;
        # docs/benchmarks.md, issue 17 session 8)
        for k in range(s):
            c = xs[k]
            zk = Z[k]
            lo = Zr[k, 0]
            for i in range(lo):
                y[i] -= zk[i] * c
            hi = Zr[k, 1] if Zr[k, 1] > lo else lo
            _axpy_tail(y[hi:], zk[hi:], c)
    for i in range(nb):
        x[band_index[i]] = y[i]
    return x



# ------------------------------------------------------------ parts (solver.threads)
# B split into independent bands ("parts") by taking a few more unknowns into the separator (the
# cells at each cut): the parts' LUs, their Schur columns and their solves are independent, run
# in parallel (numba prange; compiled only when called, i.e. for solver.threads > 1).  One part is
# the functions above, unchanged.
@njit(cache=True)
def _schur_columns(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, b, grp, first, last, rows):
    """:func:`band_solve_many` for one part's rows ``b`` (m, s) of the Schur columns B^{-1} E, a column group at a time.

    Group g is the columns ``grp[g]:grp[g + 1]`` (the unknowns of one cut or corner), nonzero on
    entry only in rows ``first[g] .. last[g]`` (``first[g] >= m``: none).  Entries below ``max(TINY,
    NEGLIGIBLE big)`` (big: the largest magnitude of that column so far) are set to zero as they
    are reached.  A part's columns are nonzero near the end of the part next to their cut and decay
    away from it, so each pass works on a group only from its first row to where its last live
    (not all-zero) row reaches, instead of carrying the negligible middle through the whole part
    (the change is below 1e-30 of the column's largest entry, as for the negligible run of
    :func:`_negligible_run`, which the solves skip anyway).  ``rows[g] = (lo, hi)``: group g's
    columns are zero outside rows lo .. hi - 1 (``(0, 0)``: everywhere).
    """
    m = Lc.shape[0]
    big = np.zeros(b.shape[1])
    for g in range(grp.size - 1):
        c0, c1 = grp[g], grp[g + 1]
        rows[g, 0] = rows[g, 1] = 0
        if first[g] >= m:
            continue
        start = first[g]
        for j in range(max(0, start - kl), start):  # a row swap may bring a nonzero row up
            if ipiv[j] >= first[g]:
                start = j
                break
        reach = last[g]  # no row below this one can be nonzero yet
        j = start
        while j < m and j <= reach:
            p = ipiv[j]
            if p != j:
                for c in range(c0, c1):
                    t = b[p, c]
                    b[p, c] = b[j, c]
                    b[j, c] = t
                reach = max(reach, p)
            live = False
            for c in range(c0, c1):
                a = abs(b[j, c])
                if a > big[c]:
                    big[c] = a
                if a < TINY or a < NEGLIGIBLE * big[c]:
                    b[j, c] = 0.0
                else:
                    live = True
            if live:
                lm = min(kl, m - 1 - j)
                for i in range(lm):
                    a = Lc[j, i]
                    if a != 0.0:
                        for c in range(c0, c1):
                            b[j + 1 + i, c] -= a * b[j, c]
                reach = max(reach, j + lm)
            j += 1
        lowest = start  # no row above this one can be nonzero yet
        j = min(reach, m - 1)
        while j >= 0 and j >= lowest:
            inv = Uc[j, ku]
            live = False
            for c in range(c0, c1):
                x = b[j, c] * inv
                a = abs(x)
                if a > big[c]:
                    big[c] = a
                if a < TINY or a < NEGLIGIBLE * big[c]:
                    x = 0.0
                else:
                    live = True
                b[j, c] = x
            if live:
                for q in range(fptr[j], fptr[j + 1]):
                    a = fval[q]
                    i = frow[q]
                    lowest = min(lowest, i)
                    for c in range(c0, c1):
                        b[i, c] -= a * b[j, c]
                for i in range(max(0, j - ku), j):
                    a = Uc[j, ku + i - j]
                    if a != 0.0:
                        for c in range(c0, c1):
                            b[i, c] -= a * b[j, c]
                lowest = min(lowest, max(0, j - ku))
            j -= 1
        rows[g, 0], rows[g, 1] = lowest, min(reach, m - 1) + 1


@njit(cache=True, parallel=True)
def factor_parts(data, shift, pos, kind, ab, ipiv, E_val, F_val, G, Z, Sinv, E_row, E_col, F_row, F_col, kl, ku, Zr,
                 Lc, Uc, fptr, frow, fval, plo, sgrp):
    """:func:`factor_system` for B made of independent parts (rows ``plo[p]:plo[p + 1]``), in parallel.

    Part p's factors are the rows of its part of ``Lc``, ``Uc``, ``ipiv`` (pivot rows counted from
    the part's start), ``fptr[plo[p] + p : plo[p + 1] + p + 1]`` and ``frow``, ``fval`` from
    ``kl plo[p]`` (the fill-in's rows counted from the part's start).  ``Zr[p, k] = (lo, hi)``:
    Z[k, lo:hi] (within part p) is zero.  The Schur columns by :func:`_schur_columns` with the
    column groups ``sgrp``.  Returns the first zero pivot of B or -1.
    """
    nb, ldab = ab.shape
    P = plo.size - 1
    s = G.shape[0]
    for i in prange(nb):
        for q in range(ldab):
            ab[i, q] = 0.0
    G[:] = 0.0
    flat = ab.reshape(ab.size)
    gflat = G.reshape(G.size)
    for p in prange(data.size):  # every entry has its own slot
        k = kind[p]
        if k == 0:
            flat[pos[p]] = -data[p]
        elif k == 1:
            E_val[pos[p]] = -data[p]
        elif k == 2:
            F_val[pos[p]] = -data[p]
        else:
            gflat[pos[p]] = -data[p]
    for i in range(nb):
        flat[i * ldab + kl + ku] += shift
    for k in range(s):
        G[k, k] += shift
    cols = np.empty((nb, s))
    bads = np.full(P, -1, dtype=np.int64)
    for p in prange(P):
        lo, hi = plo[p], plo[p + 1]
        bad = band_lu_compact(ab[lo:hi], kl, ku, ipiv[lo:hi], Lc[lo:hi], Uc[lo:hi], fptr[lo + p:hi + p + 1],
                              frow[kl * lo:kl * hi], fval[kl * lo:kl * hi])
        if bad >= 0:
            bads[p] = lo + bad
        for i in range(lo, hi):
            for k in range(s):
                cols[i, k] = 0.0
    for p in range(P):
        if bads[p] >= 0:
            return bads[p]
    for e in range(E_row.size):
        cols[E_row[e], E_col[e]] = E_val[e]
    ng = sgrp.size - 1
    first = np.full((P, ng), nb, dtype=np.int64)  # the rows of E's entries per part and column group (local)
    last = np.full((P, ng), -1, dtype=np.int64)
    for e in range(E_row.size):
        i = E_row[e]
        p = np.searchsorted(plo, i, side="right") - 1
        g = np.searchsorted(sgrp, E_col[e], side="right") - 1
        first[p, g] = min(first[p, g], i - plo[p])
        last[p, g] = max(last[p, g], i - plo[p])
    rows = np.zeros((P, ng, 2), dtype=np.int64)
    for p in prange(P):
        lo, hi = plo[p], plo[p + 1]
        _schur_columns(Lc[lo:hi], Uc[lo:hi], kl, ku, ipiv[lo:hi], fptr[lo + p:hi + p + 1], frow[kl * lo:kl * hi],
                       fval[kl * lo:kl * hi], cols[lo:hi], sgrp, first[p], last[p], rows[p])
        for g in range(ng):
            # the columns are zero outside rows a .. b - 1 of the part: the solves skip the longer of the
            # zero stretches before and after (the other, short one next to the part's end, they do)
            a, b = lo + rows[p, g, 0], lo + rows[p, g, 1]
            for k in range(sgrp[g], sgrp[g + 1]):
                for i in range(lo, a):
                    Z[k, i] = 0.0
                for i in range(a, b):
                    Z[k, i] = cols[i, k]
                for i in range(b, hi):
                    Z[k, i] = 0.0
                if b <= a:
                    Zr[p, k, 0], Zr[p, k, 1] = lo, hi
                elif a - lo >= hi - b:
                    Zr[p, k, 0], Zr[p, k, 1] = lo, a
                else:
                    Zr[p, k, 0], Zr[p, k, 1] = b, hi
    S = G.copy()
    for e in range(F_row.size):
        for k in range(s):
            S[F_row[e], k] -= F_val[e] * cols[F_col[e], k]
    Si = np.linalg.inv(S)
    for i in range(s):  # element loops: a slice assignment compiles a shape-error path (string formatting)
        for k in range(s):
            Sinv[i, k] = Si[i, k]
    return -1


@njit(cache=True, parallel=True)
def solve_parts(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, F_row, F_col, F_val, Z, Sinv, band_index, sep_index, r, Zr, plo,
                y, x):
    """:func:`solve_system` with the factors of :func:`factor_parts`, the parts in parallel."""
    s = Sinv.shape[0]
    P = plo.size - 1
    for p in prange(P):  # (one parallel region per pass: each region wakes the workers)
        lo, hi = plo[p], plo[p + 1]
        for i in range(lo, hi):
            y[i] = r[band_index[i]]
        compact_solve(Lc[lo:hi], Uc[lo:hi], kl, ku, ipiv[lo:hi], fptr[lo + p:hi + p + 1], frow[kl * lo:kl * hi],
                      fval[kl * lo:kl * hi], y[lo:hi])
    w = np.empty(s)
    for k in range(s):
        w[k] = r[sep_index[k]]
    for e in range(F_row.size):
        w[F_row[e]] -= F_val[e] * y[F_col[e]]
    xs = np.empty(s)
    for k in range(s):
        t = 0.0
        for q in range(s):
            t += Sinv[k, q] * w[q]
        xs[k] = t
        x[sep_index[k]] = t
    for p in prange(P):
        lo, hi = plo[p], plo[p + 1]
        for k in range(s):
            c = xs[k]
            zk = Z[k]
            a, b = Zr[p, k, 0], Zr[p, k, 1]
            _axpy_tail(y[lo:a], zk[lo:a], c)  # (views: see solve_system)
            _axpy_tail(y[b:hi], zk[b:hi], c)
        for i in range(lo, hi):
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
    parts : int
        Split B into this many independent bands (1: the functions
        :func:`factor_system`, :func:`solve_system`): the separator also takes
        the cells at ``parts - 1`` equally spaced cuts (as many cells as the
        stencil reaches), and :func:`factor_parts`, :func:`solve_parts`
        factor and solve the parts in parallel (``solver.threads``).

    Attributes
    ----------
    kl, ku : int
        Band half-widths of B.
    rank : int
        Size of the separator S.
    plo : ndarray (parts + 1,)
        Part p is B's rows ``plo[p]:plo[p + 1]``.
    sgrp : ndarray
        Column groups of the separator (one per cut or corner), :func:`_schur_columns`.
    """

    def __init__(self, pattern, shape, max_rank: int = 64, parts: int = 1):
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
        parts = int(parts)
        if parts > 1:
            reach = (bw + 1) // nf - 1  # cells
            cuts = [nf * (k * n // parts + c) + f for k in range(1, parts) for c in range(reach) for f in range(nf)]
            sep = np.union1d(sep, np.array(cuts, dtype=np.int64)).astype(np.int64)
            if sep.size > max_rank:
                raise ValueError(f"{parts} parts need a separator of {sep.size} > {max_rank} unknowns")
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
        nb = m - s
        # the parts: B's rows between two cuts; no entry of B may join two of them
        if parts > 1:
            first = [int(bpos[nf * (k * n // parts + reach)]) for k in range(1, parts)]
            self.plo = np.array([0, *first, nb], dtype=np.int64)
            part = np.searchsorted(self.plo, np.arange(nb), side="right") - 1
            if np.any(np.diff(self.plo) <= 2 * bw) or np.any(part[bpos[ri[b]]] != part[bpos[ci[b]]]):
                raise ValueError(f"the pattern does not split into {parts} independent bands")
        else:
            self.plo = np.array([0, nb], dtype=np.int64)
        self.parts = parts
        gaps = np.flatnonzero(np.diff(sep) > 1) + 1
        self.sgrp = np.array([0, *gaps, s], dtype=np.int64)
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
        self.Zr = np.zeros((s, 2) if parts == 1 else (parts, s, 2), dtype=np.int64)
        self.Lc, self.Uc = np.zeros((m - s, kl)), np.zeros((m - s, ku + 1))
        self.fptr = np.zeros(m - s + parts, dtype=np.int64)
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
        fn = factor_system if self.parts == 1 else factor_parts
        bad = fn(data, float(shift), self.pos, self.kind, self.ab, self.ipiv, self.E_val,
                 self.F_val, self.G, self.Z, self.Sinv, self.E_row, self.E_col, self.F_row, self.F_col,
                 self.kl, self.ku, self.Zr, self.Lc, self.Uc, self.fptr, self.frow, self.fval, self.plo, self.sgrp)
        if bad >= 0:
            raise np.linalg.LinAlgError(f"singular matrix: zero pivot in row {bad} of the banded LU")
        return self.solve

    def solve(self, r: np.ndarray) -> np.ndarray:
        fn = solve_system if self.parts == 1 else solve_parts
        r = np.ascontiguousarray(r, dtype=float)
        return fn(self.Lc, self.Uc, self.kl, self.ku, self.ipiv, self.fptr, self.frow, self.fval, self.F_row, self.F_col,
                  self.F_val, self.Z, self.Sinv, self.band_index, self.sep_index, r, self.Zr, self.plo,
                  np.empty(self.Lc.shape[0]), np.empty(r.size))
