"""ETDRK4 hot loop, compiled next to a model's kernel module.

Template: :func:`granpde.kernels.template` uses the text after the marker
line, prefixed with the imports of ``rhs`` and ``problem_code`` from the model's kernel module (:func:`granpde.kernels.load_companion`).  The lines above the marker only name, for linters and editors,
what the generated module provides.
"""

import numpy as np
from numba import njit

rhs = problem_code = None  # generated: the model's kernel module

# --- template ---
# Rows are written by element loops, not by slice assignment from an array: numba compiles for
# each such assignment an error path that formats the shapes with its string machinery (about 5 s
# of this module's cold compile).
@njit(cache=True)
def _physical(wh, u0, u):
    """u = u_0 + irfft(w^), in place."""
    nf, n = u.shape
    for i in range(nf):
        x = np.fft.irfft(wh[i], n)
        for j in range(n):
            u[i, j] = x[j] + u0[i]
    return u


@njit(cache=True)
def _nonlinear(u, wh, A, prm, mult, dz, out):
    """out = N^ = rfft(rhs(u)) - A w^, in place."""
    r = rhs(u, prm, mult, dz)
    nf, nk = wh.shape
    for i in range(nf):
        x = np.fft.rfft(r[i])
        for k in range(nk):
            out[i, k] = x[k]
    for k in range(nk):
        for i in range(nf):
            s = 0j
            for j in range(nf):
                s += A[k, i, j] * wh[j, k]
            out[i, k] -= s
    return out


@njit(cache=True)
def advance_etdrk4(wh, u, n_steps, E, E2, Q, F1, F2, F3, A, u0, prm, mult, dz):
    """n_steps ETDRK4 steps of (w^, u); returns (w^, u, u_prev, done, code)."""
    nf, nk = wh.shape
    wh = wh.copy()
    u = u.copy()
    prev = u.copy()
    us = np.empty_like(u)
    a = np.empty_like(wh)
    b = np.empty_like(wh)
    c = np.empty_like(wh)
    Nu = np.empty_like(wh)
    Na = np.empty_like(wh)
    Nb = np.empty_like(wh)
    Nc = np.empty_like(wh)
    for step in range(n_steps):
        for i in range(nf):
            for j in range(u.shape[1]):
                prev[i, j] = u[i, j]
        _nonlinear(u, wh, A, prm, mult, dz, Nu)
        for k in range(nk):
            for i in range(nf):
                s = 0j
                for j in range(nf):
                    s += E2[k, i, j] * wh[j, k] + Q[k, i, j] * Nu[j, k]
                a[i, k] = s
        _nonlinear(_physical(a, u0, us), a, A, prm, mult, dz, Na)
        for k in range(nk):
            for i in range(nf):
                s = 0j
                for j in range(nf):
                    s += E2[k, i, j] * wh[j, k] + Q[k, i, j] * Na[j, k]
                b[i, k] = s
        _nonlinear(_physical(b, u0, us), b, A, prm, mult, dz, Nb)
        for k in range(nk):
            for i in range(nf):
                s = 0j
                for j in range(nf):
                    s += E2[k, i, j] * a[j, k] + Q[k, i, j] * (2.0 * Nb[j, k] - Nu[j, k])
                c[i, k] = s
        _nonlinear(_physical(c, u0, us), c, A, prm, mult, dz, Nc)
        for k in range(nk):
            for i in range(nf):
                s = 0j
                for j in range(nf):
                    s += (E[k, i, j] * wh[j, k] + F1[k, i, j] * Nu[j, k]
                          + 2.0 * F2[k, i, j] * (Na[j, k] + Nb[j, k]) + F3[k, i, j] * Nc[j, k])
                a[i, k] = s  # a is free again: the new w^
        for i in range(nf):
            for k in range(nk):
                wh[i, k] = a[i, k]
        _physical(wh, u0, u)
        code = problem_code(u, prm)
        if code:
            return wh, u, prev, step, code
    return wh, u, prev, n_steps, 0


@njit(cache=True)
def to_fourier(u, u0):
    nf, n = u.shape
    wh = np.empty((nf, n // 2 + 1), dtype=np.complex128)
    row = np.empty(n)
    for i in range(nf):
        for j in range(n):
            row[j] = u[i, j] - u0[i]
        x = np.fft.rfft(row)
        for k in range(n // 2 + 1):
            wh[i, k] = x[k]
    return wh
