"""Linear stability of the uniform basic state, derived from the running closures.

The normal-mode matrix is not typed in: it is obtained by differentiating the
kernels of :mod:`granpde.closures` (complex step on their Python source) about
the basic state and replacing each derivative array by its Fourier symbol,
continuous (ik, -k^2) or that of the grid's stencils (:mod:`granpde.stencils`).

For a perturbation u~ = u^ exp(i(kz - omega t)) the linearised model reads
``d u^/dt = A(k) u^``, so ``omega = i lambda`` for each eigenvalue ``lambda`` of
``A(k)``: ``omega_i = Re(lambda)`` is the growth rate, ``omega_r = -Im(lambda)``
the angular frequency and ``omega_r/k`` the phase speed (m/s, positive
downwards, the direction of the grain flow).
"""

from __future__ import annotations

import numpy as np

from . import closures, stencils

__all__ = ["term_linearisation", "matrix", "dispersion", "semidiscrete_dispersion", "grid_eigenvalues"]

_H = 1e-30  # complex step


def _complex_step(func, args, which: int, row: int, scale: float):
    """d func / d args[which][row] at the (real) point ``args`` by complex step."""
    args = [np.array(a, dtype=complex) for a in args]
    h = _H * scale
    args[which][row] += 1j * h
    return np.imag(func(*args)) / h


def term_linearisation(term: closures.Term, u0: np.ndarray, prm: np.ndarray) -> dict:
    """Partial derivatives of one term at the uniform state ``u0``.

    Returns
    -------
    dict
        ``{"u": (nf,), "d1": (nf,), "du": (nf,), "d2": (nf,)}`` of the kernel's
        partials, times the weight; and ``"w"``: (nf,) partials of the weight
        times the kernel value (outside the filter).
    """
    nf = u0.size
    u = u0[:, None].astype(float)
    zero = np.zeros_like(u)
    scale = np.maximum(np.abs(u0), 1.0)
    f = term.kernel.py_func
    args = [u, zero, zero, zero, prm]
    w0 = 1.0
    if term.weight is not None:
        w0 = float(term.weight.py_func(u, prm)[0])
    out = {}
    for which, name in enumerate(("u", "d1", "du", "d2")):
        out[name] = np.array([w0 * _complex_step(f, args, which, j, scale[j])[0] for j in range(nf)])
    dw = np.zeros(nf)
    if term.weight is not None:
        f0 = float(f(u, zero, zero, zero, prm)[0])
        g = term.weight.py_func
        dw = np.array([f0 * _complex_step(lambda uu, p: g(uu, p), [u, prm], 0, j, scale[j])[0] for j in range(nf)])
    out["w"] = dw
    return out


def matrix(model, k, discrete: bool = False) -> np.ndarray:
    """The linear operator A(k), shape (len(k), nf, nf), with du^/dt = A u^.

    Parameters
    ----------
    model : granpde.model.GranularFlowPDE
        Supplies the family (terms), constants, basic state and scheme.
    k : array_like
        Wavenumbers, 1/m.
    discrete : bool
        Use the symbols of the model's stencils on its grid (semi-discrete
        theory) instead of the continuous ones.
    """
    k = np.atleast_1d(np.asarray(k, dtype=float))
    fam = model.family
    u0 = fam.basic_state(model.case)
    nf = u0.size
    dz = model.dz if discrete else None
    sign = np.sign(u0[closures.V]) or 1.0
    sym = {op: stencils.symbol(op, model.scheme, k, dz, sign) for op in ("d1", "du", "d2")}
    filt = np.exp(-model.case.physics.plug_length_a * np.abs(k))
    A = np.zeros((k.size, nf, nf), dtype=complex)
    for term in fam.terms:
        lin = term_linearisation(term, u0, model.prm)
        e = filt if term.filtered else 1.0
        for j in range(nf):
            local = lin["u"][j] + lin["d1"][j] * sym["d1"] + lin["du"][j] * sym["du"] + lin["d2"][j] * sym["d2"]
            A[:, term.field, j] += e * local + lin["w"][j]
    if fam.holds_mean:
        A[k == 0, closures.V, :] = 0.0
    return A


def _sorted_eig(A):
    lam, vec = np.linalg.eig(A)  # (nk, nf), (nk, nf, nf)
    omega = 1j * lam
    order = np.argsort(-omega.imag, axis=1, kind="stable")
    omega = np.take_along_axis(omega, order, axis=1)
    vec = np.take_along_axis(vec, order[:, None, :], axis=2)
    return omega.T, np.transpose(vec, (2, 1, 0))


def dispersion(case_or_model, k, discrete: bool = False):
    """Every branch omega(k) of the linearised model, by growth rate, descending.

    Parameters
    ----------
    case_or_model : granpde.Case or GranularFlowPDE
    k : array_like
        Wavenumbers, 1/m.
    discrete : bool
        Semi-discrete (the grid's stencils) instead of continuous symbols.

    Returns
    -------
    omega : complex ndarray, shape (n_branches, len(k))
        omega_r + i omega_i, rad/s.
    eigenvectors : complex ndarray, shape (n_branches, n_fields, len(k))
        Normalised eigenvectors (p, v[, c]) of each branch.
    """
    from .model import GranularFlowPDE

    model = case_or_model if isinstance(case_or_model, GranularFlowPDE) else GranularFlowPDE(case_or_model)
    return _sorted_eig(matrix(model, k, discrete=discrete))


def semidiscrete_dispersion(case_or_model):
    """Dispersion of the discretised model on the case's grid wavenumbers.

    Returns
    -------
    k : ndarray, shape (N//2 + 1,)
    omega, eigenvectors : as :func:`dispersion`
    """
    from .model import GranularFlowPDE

    model = case_or_model if isinstance(case_or_model, GranularFlowPDE) else GranularFlowPDE(case_or_model)
    k = stencils.grid_wavenumbers(model.case.domain.points, model.dz)
    omega, vec = dispersion(model, k, discrete=True)
    return k, omega, vec


def grid_eigenvalues(model) -> np.ndarray:
    """All eigenvalues lambda of the discrete Jacobian at the basic state (1/s).

    The discrete Jacobian is block-circulant, so its spectrum is the union of
    the eigenvalues of A(k) over the grid wavenumbers, k and -k alike.
    """
    n = model.case.domain.points
    k = 2.0 * np.pi * np.fft.fftfreq(n, d=model.dz)
    lam = np.linalg.eigvals(matrix(model, np.abs(k), discrete=True))
    # A(-k) = conj(A(k)) for a real operator
    lam = np.where((k < 0)[:, None], np.conj(lam), lam)
    return lam.ravel()
