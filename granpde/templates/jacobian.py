"""Coloured finite-difference Jacobian of ``rhs_local``, compiled next to a model's kernel module.

Template: :func:`granpde.kernels.template` uses the text after the marker
line, prefixed with the import of ``rhs_local`` from the model's kernel module (:func:`granpde.kernels.load_companion`).  The lines above the marker only name, for linters and editors,
what the generated module provides.
"""

import numpy as np
from numba import njit

rhs_local = None  # generated: the model's kernel module

# --- template ---
@njit(cache=True)
def jacobian_data(u, prm, mult, dz, colour, n_colours, rows, colptr, typical, data, central):
    """CSC values of the Jacobian of rhs_local by coloured central (or forward) differences."""
    nf, n = u.shape
    m = nf * n
    x = u.copy().reshape(m)
    h = np.empty(m)
    for j in range(m):
        # eps^(1/3) (central) or eps^(1/2) (forward): the step that balances
        # truncation and round-off
        h[j] = (6e-6 if central else 1.5e-8) * max(abs(x[j]), typical[j])
    xp = x.copy()
    xm = x.copy()
    f0 = rhs_local(u, prm, mult, dz).reshape(m)
    for g in range(n_colours):
        for j in range(m):
            if colour[j] == g:
                xp[j] = x[j] + h[j]
                if central:
                    xm[j] = x[j] - h[j]
        fp = rhs_local(xp.reshape(nf, n), prm, mult, dz).reshape(m)
        fm = rhs_local(xm.reshape(nf, n), prm, mult, dz).reshape(m) if central else f0
        for j in range(m):
            if colour[j] == g:
                xp[j] = x[j]
                xm[j] = x[j]
                inv = (0.5 if central else 1.0) / h[j]
                for p in range(colptr[j], colptr[j + 1]):
                    data[p] = (fp[rows[p]] - fm[rows[p]]) * inv
    return data
