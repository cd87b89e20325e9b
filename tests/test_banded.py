"""The banded LU with its bordered block (granpde/solvers/banded.py) against dense algebra."""

import numpy as np
import pytest
import scipy.sparse as sp

from granpde.solvers.banded import BandedSystem, band_lu, band_lu_compact, band_solve, compact_solve


def periodic_pattern(nf, n, w):
    idx = np.arange(n)
    cols = np.concatenate([(idx + off) % n for off in range(-w, w + 1)])
    band = sp.csr_matrix((np.ones(cols.size), (np.tile(idx, 2 * w + 1), cols)), shape=(n, n))
    return sp.csc_matrix(sp.kron(np.ones((nf, nf)), band))


def random_values(pattern, rng, scale=1.0):
    p = sp.csc_matrix(pattern)
    p.sort_indices()
    return p, scale * rng.standard_normal(p.nnz)


def dense(p, data):
    return sp.csc_matrix((data, p.indices, p.indptr), shape=p.shape).toarray()


@pytest.mark.parametrize("nf,n,w", [(3, 16, 2), (3, 40, 2), (2, 31, 1), (1, 12, 3)])
def test_periodic_band_solves_like_dense(nf, n, w):
    """A periodic stencil pattern: band in the cell-major ordering, the first w cells as the separator."""
    rng = np.random.default_rng(n)
    p, data = random_values(periodic_pattern(nf, n, w), rng)
    system = BandedSystem(p, (nf, n))
    if n >= 16:  # (tiny systems may go to the border entirely: cheaper)
        assert system.kl == (w + 1) * nf - 1 and system.rank == w * nf
    for shift in (0.3, 50.0):  # 0.3: far from diagonally dominant, pivoting needed
        M = shift * np.eye(nf * n) - dense(p, data)
        r = rng.standard_normal(nf * n)
        x = system.factor(shift, data)(r)
        np.testing.assert_allclose(M @ x, r, atol=1e-9 * np.abs(r).max() * np.linalg.cond(M))
        np.testing.assert_allclose(x, np.linalg.solve(M, r), rtol=0, atol=1e-10 * np.abs(x).max() * np.linalg.cond(M))


def test_open_band_with_border_rows_and_columns():
    """No corners, plus extra unknowns after the cells that read and are read far from the band
    (the open tube's accumulators): they become the border, whatever their position."""
    nf, n_cells, extra = 3, 30, 2
    n = n_cells + extra
    idx = np.arange(n_cells)
    rows, cols = [], []
    for f in range(nf):
        for g in range(nf):
            for off in range(-2, 3):
                ok = (idx + off >= 0) & (idx + off < n_cells)
                rows.append(f * n + idx[ok])
                cols.append(g * n + idx[ok] + off)
            # accumulators read cells 0..2 and the last three; cells 0, 1 read the first extra column
            for e in range(extra):
                for c in (0, 1, 2, n_cells - 3, n_cells - 2, n_cells - 1):
                    rows.append([f * n + n_cells + e])
                    cols.append([g * n + c])
            rows.append([f * n + 0, f * n + 1])
            cols.append([g * n + n_cells, g * n + n_cells])
    r_, c_ = np.concatenate(rows), np.concatenate(cols)
    pattern = sp.csc_matrix((np.ones(r_.size), (r_, c_)), shape=(nf * n, nf * n))
    pattern.data[:] = 1.0
    rng = np.random.default_rng(1)
    p, data = random_values(pattern, rng)
    system = BandedSystem(p, (nf, n))
    assert system.rank == nf * extra  # the accumulators: no corners
    shift = 2.0
    M = shift * np.eye(nf * n) - dense(p, data)
    r = rng.standard_normal(nf * n)
    np.testing.assert_allclose(system.factor(shift, data)(r), np.linalg.solve(M, r), atol=1e-9)


def test_band_lu_pivots_and_reports_a_zero_pivot():
    m, kl, ku = 7, 2, 1
    rng = np.random.default_rng(5)
    A = np.zeros((m, m))
    for i in range(m):
        for j in range(max(0, i - kl), min(m, i + ku + 1)):
            A[i, j] = rng.standard_normal()
    A[0, 0] = 0.0  # forces a row interchange at the first column
    ab = np.zeros((m, 2 * kl + ku + 1))
    for i in range(m):
        for j in range(m):
            if A[i, j]:
                ab[j, kl + ku + i - j] = A[i, j]
    ipiv = np.zeros(m, dtype=np.int64)
    assert band_lu(ab, kl, ku, ipiv) == -1
    assert ipiv[0] != 0
    b = rng.standard_normal(m)
    x = b.copy()
    band_solve(ab, kl, ku, ipiv, x)
    np.testing.assert_allclose(A @ x, b, atol=1e-10)
    assert band_lu(np.zeros((m, 2 * kl + ku + 1)), kl, ku, ipiv) == 0


def test_compact_factors_solve_like_the_band_to_the_bit():
    """band_lu_compact + compact_solve (the solves' copy of the factors) give band_lu + band_solve's result exactly,
    with the pivoting's fill-in above U's band (a random band pivots everywhere) and without (a dominant diagonal)."""
    rng = np.random.default_rng(11)
    m, kl, ku = 60, 3, 2
    for dominant in (False, True):
        ab = np.zeros((m, 2 * kl + ku + 1))
        for j in range(m):
            for i in range(max(0, j - ku), min(m, j + kl + 1)):
                ab[j, kl + ku + i - j] = rng.standard_normal() + (10.0 if dominant and i == j else 0.0)
        ref, ipiv = ab.copy(), np.zeros(m, dtype=np.int64)
        assert band_lu(ref, kl, ku, ipiv) == -1
        Lc, Uc, fptr = np.zeros((m, kl)), np.zeros((m, ku + 1)), np.zeros(m + 1, dtype=np.int64)
        frow, fval, ipiv2 = np.zeros(m * kl, dtype=np.int64), np.zeros(m * kl), np.zeros(m, dtype=np.int64)
        assert band_lu_compact(ab, kl, ku, ipiv2, Lc, Uc, fptr, frow, fval) == -1
        assert np.array_equal(ab, ref) and np.array_equal(ipiv, ipiv2)
        assert (fptr[-1] > 0) != dominant  # fill-in only where rows were swapped
        b = rng.standard_normal(m)
        x, y = b.copy(), b.copy()
        band_solve(ref, kl, ku, ipiv, x)
        compact_solve(Lc, Uc, kl, ku, ipiv2, fptr, frow, fval, y)
        assert np.array_equal(x, y)


def test_not_a_band_is_refused():
    pattern = sp.csc_matrix(np.ones((40, 40)))
    with pytest.raises(ValueError, match="not a narrow band"):
        BandedSystem(pattern, (2, 20), max_rank=8)


def test_negligible_run_is_the_longest_run_between_interleaved_zeros():
    """A Schur column with one field exactly zero (every third entry) still has its decayed middle skipped."""
    from granpde.solvers.banded import NEGLIGIBLE, _negligible_run

    i = np.arange(300)
    z = np.exp(-np.minimum(i, 299 - i) * 1.0)  # 1 at the ends, e^-150 ~ 7e-66 in the middle
    z[::3] = 0.0
    lo, hi = _negligible_run(z)
    small = np.abs(z) < NEGLIGIBLE * np.abs(z).max()
    assert hi - lo > 100 and small[lo:hi].all()
    assert not small[lo - 1] and not small[hi]  # the run reaches the big entries on both sides
    assert _negligible_run(np.ones(10)) == (0, 0)


def test_solves_that_skip_negligible_schur_runs_agree_with_dense():
    """A long periodic, diagonally dominant system: the Schur columns B^-1 E decay from the band's two ends
    below 1e-30 of their largest, the factorisation marks those runs (Zr) and the solves skip them; the
    solution is still the dense one to rounding."""
    nf, n, w = 3, 600, 2
    rng = np.random.default_rng(7)
    p, data = random_values(periodic_pattern(nf, n, w), rng, scale=0.1)
    system = BandedSystem(p, (nf, n))
    shift = 20.0
    solve = system.factor(shift, data)
    assert (system.Zr[:, 1] > system.Zr[:, 0]).any()  # something is skipped
    M = shift * np.eye(nf * n) - dense(p, data)
    for _ in range(3):
        r = rng.standard_normal(nf * n)
        x = solve(r)
        np.testing.assert_allclose(x, np.linalg.solve(M, r), rtol=0, atol=1e-12 * np.abs(x).max())


@pytest.mark.slow  # compiles factor_parts / solve_parts (numba parallel), which no default test needs
@pytest.mark.parametrize("nf,n,w", [(3, 40, 2), (2, 31, 1), (3, 600, 2)])
def test_parts_solve_like_dense(nf, n, w):
    """B in two independent parts (solver.threads = 2): the cells at the cut join the separator, no entry of
    B joins the parts, and the solves agree with the dense ones, with pivoting (shift 0.3) and with Schur
    columns that decay below 1e-30 of their largest (n = 600, shift 50: cut off and skipped)."""
    rng = np.random.default_rng(n + 1)
    p, data = random_values(periodic_pattern(nf, n, w), rng)
    one, two = BandedSystem(p, (nf, n)), BandedSystem(p, (nf, n), parts=2)
    assert two.parts == 2 and two.rank == one.rank + w * nf and two.plo.size == 3
    assert list(two.sgrp) == [0, one.rank, two.rank]  # the corner's group, the cut's group
    for shift in (0.3, 50.0):
        M = shift * np.eye(nf * n) - dense(p, data)
        solve = two.factor(shift, data)
        assert (two.ipiv[: two.plo[1]] != np.arange(two.plo[1])).any() or shift > 1  # rows were swapped
        for _ in range(2):
            r = rng.standard_normal(nf * n)
            x = solve(r)
            tol = 1e-10 * np.abs(x).max() * (np.linalg.cond(M) if shift < 1 else 1.0)
            np.testing.assert_allclose(x, np.linalg.solve(M, r), rtol=0, atol=tol)
            np.testing.assert_allclose(x, one.factor(shift, data)(r), rtol=0, atol=tol)
            solve = two.factor(shift, data)
        if n == 600 and shift > 1:
            run = two.Zr[:, :, 1] - two.Zr[:, :, 0]
            assert (run > (two.plo[1] - two.plo[0]) // 2).all()  # most of every column is cut off and skipped


@pytest.mark.slow
def test_parts_refused_when_the_band_is_too_short():
    p = periodic_pattern(3, 12, 2)
    with pytest.raises(ValueError, match="independent bands"):
        BandedSystem(p, (3, 12), parts=2)


def test_the_copy_for_one_band_is_the_generic_code_to_the_bit():
    """banded_module(kl, ku): banded.py with the half-widths as constants (the loops numba compiles with
    constant trip counts) factors and solves a periodic 3-field system exactly as the generic functions,
    with and without row swaps, and like the dense solve."""
    from granpde.solvers import banded
    from granpde.solvers.rodas4 import banded_module

    nf, n, w = 3, 40, 2
    rng = np.random.default_rng(7)
    p, data = random_values(periodic_pattern(nf, n, w), rng)
    system = BandedSystem(p, (nf, n))
    assert (system.kl, system.ku) == (8, 8)
    copy = banded_module(system.kl, system.ku)
    assert (copy.KL, copy.KU) == (8, 8) and (banded.KL, banded.KU) == (0, 0)
    other = system.copy()
    for shift in (0.3, 50.0):  # 0.3: rows swapped; 50: none
        M = shift * np.eye(nf * n) - dense(p, data)
        r = rng.standard_normal(nf * n)
        got = []
        for mod, s in ((banded, system), (copy, other)):
            args = (s.pos, s.kind, s.ab, s.ipiv, s.E_val, s.F_val, s.G, s.Z, s.Sinv, s.E_row, s.E_col, s.F_row, s.F_col,
                    s.kl, s.ku, s.Zr, s.Lc, s.Uc, s.fptr, s.frow, s.fval, s.plo, s.sgrp)
            assert mod.factor_system(data, shift, *args) == -1
            x = mod.solve_system(s.Lc, s.Uc, s.kl, s.ku, s.ipiv, s.fptr, s.frow, s.fval, s.F_row, s.F_col, s.F_val, s.Z,
                                 s.Sinv, s.band_index, s.sep_index, r, s.Zr, s.plo, np.empty(s.Lc.shape[0]),
                                 np.empty(r.size))
            got.append((x, s.Lc.copy(), s.Uc.copy(), s.ipiv.copy()))
        assert (np.any(got[0][3] != np.arange(got[0][3].size))) == (shift == 0.3)
        for a, b in zip(got[0], got[1]):
            assert np.array_equal(a, b)
        x = got[1][0]
        np.testing.assert_allclose(x, np.linalg.solve(M, r), rtol=0, atol=1e-10 * np.abs(x).max() * np.linalg.cond(M))


@pytest.mark.parametrize("m", [17, 18, 19, 26, 200])
def test_the_solves_window_for_kl_8_is_the_loops_to_the_bit(m):
    """compact_solve of banded_module(8, 8), whose full rows keep the rows they update in registers
    (_forward8, _backward8; bands of more than 17 rows), against the generic loops to the bit and against
    band_solve and the dense solve: with row swaps and the pivoting's fill-in, and without (a dominant
    diagonal), from the shortest band that takes the window (18 rows; 17 takes the loops) up."""
    from granpde.solvers.rodas4 import banded_module

    copy = banded_module(8, 8)
    kl = ku = 8
    rng = np.random.default_rng(m)
    for dominant in (False, True):
        A = np.zeros((m, m))
        for i in range(m):
            for j in range(max(0, i - kl), min(m, i + ku + 1)):
                A[i, j] = rng.standard_normal() + (20.0 if dominant and i == j else 0.0)
        ab = np.zeros((m, 2 * kl + ku + 1))
        for j in range(m):
            for i in range(max(0, j - ku), min(m, j + kl + 1)):
                ab[j, kl + ku + i - j] = A[i, j]
        ref, ipiv = ab.copy(), np.zeros(m, dtype=np.int64)
        assert band_lu(ref, kl, ku, ipiv) == -1
        Lc, Uc, fptr = np.zeros((m, kl)), np.zeros((m, ku + 1)), np.zeros(m + 1, dtype=np.int64)
        frow, fval = np.zeros(m * kl, dtype=np.int64), np.zeros(m * kl)
        assert band_lu_compact(ab, kl, ku, np.zeros(m, dtype=np.int64), Lc, Uc, fptr, frow, fval) == -1
        assert (fptr[-1] > 0) != dominant and (ipiv != np.arange(m)).any() != dominant
        for _ in range(3):
            b = rng.standard_normal(m)
            x, y, z = b.copy(), b.copy(), b.copy()
            band_solve(ref, kl, ku, ipiv, x)
            compact_solve(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, y)
            copy.compact_solve(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, z)
            assert np.array_equal(y, z) and np.array_equal(x, z)
            np.testing.assert_allclose(A @ z, b, rtol=0, atol=1e-9 * np.abs(b).max() * np.linalg.cond(A))
