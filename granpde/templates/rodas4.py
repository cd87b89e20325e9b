"""One RODAS4 try (factorisation, six stages, error norm) in compiled code, next to a model's kernel module.

Template: :func:`granpde.kernels.template` uses the text after the marker
line, prefixed (:func:`granpde.solvers.rodas4.compiled_step_module`) with the
imports of ``rhs`` and ``problem_code`` from the model's kernel module and of
the banded system's ``factor_system`` and ``solve_system``
(:mod:`granpde.solvers.banded`; with ``PARALLEL``, for ``solver.threads > 1``:
the parallel kernel module's ``rhs`` and ``factor_parts``, ``solve_parts``
under those names, and the stage sums as ``prange`` loops, which are plain
loops without ``PARALLEL``).  The lines above the marker only name, for
linters and editors, what the generated module provides.

The scheme is that of :func:`granpde.solvers.rodas4.rodas4_step` (the
reference, in Python, used with SuperLU); this version exists because at a few
hundred unknowns the Python glue of a step (about 40 calls into compiled code
and numpy per step) cost as much as the arithmetic.
"""

import numpy as np
from numba import njit

rhs = problem_code = factor_system = solve_system = None  # generated: the imports named above
PARALLEL = False  # generated: solver.threads > 1 (then the banded functions are factor_parts, solve_parts)
prange = range

# --- template ---
@njit(cache=True)
def _dot(a, b):
    """a . b as a loop: numba's np.dot calls BLAS, whose threads (OpenBLAS, above ~10^4 entries)
    made a try at N = 4096 twice as slow as its parts on a busy machine."""
    acc = 0.0
    for q in range(a.size):
        acc += a[q] * b[q]
    return acc


@njit(cache=True)
def _all_finite(a):
    """np.all(np.isfinite(a)) without the temporary boolean array (one per stage of every try)."""
    for q in range(a.size):
        if not np.isfinite(a[q]):
            return False
    return True


@njit(cache=True, parallel=PARALLEL)
def _stage_sum(out, base, K, coef, div, i, js, cs):
    """out = base + sum_{j < i} (coef[j] / div) K[j]; ``div`` is 1 for the stage states (A) and h for the
    right-hand sides (C / h); zero coefficients are skipped.

    One thread: one pass over ``out`` per coefficient, contiguous loops that vectorise.  ``PARALLEL``:
    the same passes over 16 contiguous chunks of ``out``, the chunks in ``prange`` (``js``, ``cs``:
    unused).  Each entry gets the same additions in the same order either way (the same bits).  An
    entry-at-a-time sum is a chain through strided K rows: a Rodas5P try's stage sums took 33 -> 7 us
    at 768 unknowns and 506 -> 203 us at 12288 with one pass per coefficient (docs/benchmarks.md,
    issue 17 session 5).
    """
    m = out.size
    if not PARALLEL:
        for q in range(m):
            out[q] = base[q]
        for j in range(i):
            c = coef[j] / div
            if c != 0.0:
                for q in range(m):
                    out[q] += c * K[j, q]
        return
    nch = 16  # contiguous chunks on the threads, each summed as above (the same bits as one thread's)
    for ch in prange(nch):
        lo, hi = ch * m // nch, (ch + 1) * m // nch
        for q in range(lo, hi):
            out[q] = base[q]
        for j in range(i):
            c = coef[j] / div
            if c != 0.0:
                for q in range(lo, hi):
                    out[q] += c * K[j, q]


@njit(cache=True)
def rodas4_try(u, f0, h, A, C, Mw, E, gam, rtol, atol, data, pos, kind, ab, ipiv, E_val, F_val, G, Z, Sinv,
               E_row, E_col, F_row, F_col, kl, ku, band_index, sep_index, g, ev, K, u_new, prm, mult, dz, Zr,
               Lc, Uc, fptr, frow, fval, plo, sgrp):
    """One RODAS4 try of size h from u (n_fields, N) with J's CSC values ``data`` (banded layout).

    ``(I/(h gamma) - J_loc - e_v g^T) K_i = f(u + sum_j a_ij K_j) + sum_j (c_ij/h) K_j``
    (the rank one by Sherman-Morrison when ``g.size``), ``u_new = u + sum_j m_j K_j``.

    Returns ``(status, err)``: status 0 with u_new (n_fields, N) the new state and err the
    embedded error norm ``||E K / (atol_f + rtol max(|u|, |u_new|))||_rms`` (``atol`` (n_fields,): the
    absolute part of each field's scale, :meth:`granpde.solvers.rodas4.StepController.tolerances`); 1 when a stage value
    or the result is not a physical state (``problem_code``) or its rhs is not finite (u_new then
    holds that state); 2 when the banded LU met a zero pivot.
    """
    nf, n = u.shape
    m = nf * n
    x0 = u.reshape(m)
    out = u_new.reshape(m)
    bad = factor_system(data, 1.0 / (h * gam), pos, kind, ab, ipiv, E_val, F_val, G, Z, Sinv, E_row, E_col,
                        F_row, F_col, kl, ku, Zr, Lc, Uc, fptr, frow, fval, plo, sgrp)
    if bad >= 0:
        return 2, 0.0
    held = g.size > 0
    z = np.zeros(0)
    denom = 1.0
    yw = np.empty(Lc.shape[0])  # the solves' work array
    if held:
        z = solve_system(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, F_row, F_col, F_val, Z, Sinv, band_index, sep_index,
                         ev, Zr, plo, yw, np.empty(m))
        denom = 1.0 - _dot(g, z)
    s = Mw.size
    Y = np.empty(m)
    r = np.empty(m)
    js = np.empty(s, dtype=np.int64)
    cs = np.empty(s)
    for i in range(s):
        if i == 0:
            f0m = f0.reshape(m)
            for q in range(m):  # element loops, as below: a slice assignment compiles a shape-error path
                r[q] = f0m[q]
        else:
            _stage_sum(Y, x0, K, A[i], 1.0, i, js, cs)
            Y2 = Y.reshape(nf, n)
            if problem_code(Y2, prm):
                for q in range(m):
                    out[q] = Y[q]
                return 1, 0.0
            fi = rhs(Y2, prm, mult, dz).reshape(m)
            if not _all_finite(fi):
                for q in range(m):
                    out[q] = Y[q]
                return 1, 0.0
            _stage_sum(r, fi, K, C[i], h, i, js, cs)
        xs = solve_system(Lc, Uc, kl, ku, ipiv, fptr, frow, fval, F_row, F_col, F_val, Z, Sinv, band_index, sep_index,
                          r, Zr, plo, yw, K[i])  # into K's row
        if held:
            w = _dot(g, xs) / denom
            for q in range(m):
                xs[q] += z[q] * w
    # u_new = u + sum_j m_j K_j and the error E K.  A stiffly accurate tableau in the transformed form (RODAS4,
    # Rodas5P: M = A[s - 1] + e_{s-1}, E = e_{s-1}) has u_new = Y + K[s - 1], Y the last stage's state (the same
    # additions in the same order: M's zero entries add +-0, M[s - 1] = 1), and E K = K[s - 1]: one pass
    # instead of 2 s (~8 us of a Rodas5P try at 768 unknowns)
    last = s - 1
    stiff = s > 1 and Mw[last] == 1.0 and E[last] == 1.0
    for j in range(last):
        if Mw[j] != A[last, j] or E[j] != 0.0:
            stiff = False
    if stiff:
        for q in range(m):
            out[q] = Y[q] + K[last, q]
        err_vec = K[last]
    else:
        # one contiguous pass per stage (the same sums in the same order as entry by entry: see _stage_sum)
        for q in range(m):
            out[q] = x0[q]
            r[q] = 0.0
        for j in range(s):
            mj = Mw[j]
            ej = E[j]
            for q in range(m):
                out[q] += mj * K[j, q]
                r[q] += ej * K[j, q]
        err_vec = r
    acc = 0.0
    for f in range(nf):  # (the entries in their order: a field's atol without an integer division per entry)
        af = atol[f]
        for q in range(f * n, (f + 1) * n):
            sc = af + rtol * max(abs(x0[q]), abs(out[q]))
            acc += (err_vec[q] / sc) ** 2
    if not np.isfinite(acc) or problem_code(u_new, prm):
        return 1, 0.0
    return 0, np.sqrt(acc / m)
