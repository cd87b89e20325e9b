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
from scipy.optimize import brentq, minimize_scalar

from . import closures, stencils

__all__ = [
    "LinearisedCase",
    "dispersion",
    "fastest_mode",
    "grid_eigenvalues",
    "grid_jacobian",
    "laurent_matrix",
    "matrix",
    "numerical_jacobian",
    "open_tube_mode",
    "pinch_point",
    "polynomial_matrix",
    "semidiscrete_convergence",
    "semidiscrete_dispersion",
    "spatial_branches",
    "spatial_roots",
    "temporal_bound",
    "term_linearisation",
    "top_growth",
    "unstable_band",
]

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


def flux_linearisation(term: closures.FluxTerm, u0: np.ndarray, prm: np.ndarray) -> dict:
    """Partial derivatives of a flux-form term at the uniform state ``u0``.

    Returns
    -------
    dict
        ``{"uf": (nf,), "gf": (nf,)}``: partials of the face flux with respect
        to the face values and face gradients, times the weight at ``u0``.
        (The weight's own partials multiply div F = 0 at a uniform state.)
    """
    nf = u0.size
    u = u0[:, None].astype(float)
    zero = np.zeros_like(u)
    scale = np.maximum(np.abs(u0), 1.0)
    f = term.flux.py_func
    w0 = 1.0 if term.weight is None else float(term.weight.py_func(u, prm)[0])
    args = [u, zero, prm]
    return {
        name: np.array([w0 * _complex_step(f, args, which, j, scale[j])[0] for j in range(nf)])
        for which, name in enumerate(("uf", "gf"))
    }


def _flux_matrix(model, k, dz, A) -> None:
    """Add the flux-form terms' symbols to A (in place).

    The symbol of ``-w div F(uf, gf)`` is ``-(divergence) * sum_j
    (dF/duf_j face_j + dF/dgf_j gradient) w``, with the face-value symbol of
    each row (upwind-reconstructed or averaged) from
    :func:`granpde.stencils.face_symbol`; continuous when ``dz`` is None.
    """
    fam = model.family
    u0 = fam.basic_state(model.case)
    nf = u0.size
    sign = np.sign(u0[closures.I_V]) or 1.0
    div = stencils.face_symbol("divergence", k, dz)
    grad = stencils.face_symbol("gradient", k, dz)
    face = [
        stencils.face_symbol("upwind3" if j in fam.upwind_faces else "average", k, dz, sign) for j in range(nf)
    ]
    average = stencils.face_symbol("average", k, dz)
    for term in fam.flux_terms:
        lin = flux_linearisation(term, u0, model.prm)
        for j in range(nf):
            # faces = "average" or "cells" (FluxTerm.faces): the face average of the values or of the
            # flux on the cells, whose linearisations at the uniform state coincide
            fj = face[j] if term.faces == "reconstructed" else average
            A[:, term.field, j] -= div * (lin["uf"][j] * fj + lin["gf"][j] * grad)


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
    sign = np.sign(u0[closures.I_V]) or 1.0
    sym = {op: stencils.symbol(op, model.scheme, k, dz, sign) for op in ("d1", "du", "d2")}
    filt = np.exp(-model.case.physics.plug_length_a * np.abs(k))
    A = np.zeros((k.size, nf, nf), dtype=complex)
    for term in fam.terms:
        lin = term_linearisation(term, u0, model.prm)
        e = filt if term.filtered else 1.0
        for j in range(nf):
            local = lin["u"][j] + lin["d1"][j] * sym["d1"] + lin["du"][j] * sym["du"] + lin["d2"][j] * sym["d2"]
            A[:, term.field, j] += e * local + lin["w"][j]
    if getattr(fam, "flux_terms", None):
        _flux_matrix(model, k, dz, A)
    if fam.holds_mean:
        A[k == 0, closures.I_V, :] = 0.0
    return A


def _sorted_eig(A):
    lam, vec = np.linalg.eig(A)  # (nk, nf), (nk, nf, nf)
    omega = 1j * lam
    order = np.argsort(-omega.imag, axis=1, kind="stable")
    omega = np.take_along_axis(omega, order, axis=1)
    vec = np.take_along_axis(vec, order[:, None, :], axis=2)
    return omega.T, np.transpose(vec, (2, 1, 0))


class LinearisedCase:
    """What :func:`matrix` needs of a model, without compiling its right-hand side.

    The linearisation reads the family's terms, the constants, the scheme and
    the grid spacing; the kernels' Python source is differentiated, so the
    continuous and semi-discrete dispersion of a case need no numba compile.
    (The forcing's constant ``force`` is left 0: it does not depend on the
    state, so it has no linearisation.)
    """

    def __init__(self, case):
        self.case = case
        self.family = closures.family(case)
        self.scheme = case.numerics.scheme
        self.dz = case.dz
        self.prm = closures.constants(case)

    @property
    def fields(self) -> tuple[str, ...]:
        return self.family.fields


def _as_model(case_or_model):
    """A model (anything with ``family``, ``prm``, ``scheme``, ``dz``, ``case``) or a Case."""
    if hasattr(case_or_model, "family") and hasattr(case_or_model, "prm"):
        return case_or_model
    return LinearisedCase(case_or_model)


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
    return _sorted_eig(matrix(_as_model(case_or_model), k, discrete=discrete))


def semidiscrete_dispersion(case_or_model):
    """Dispersion of the discretised model on the case's grid wavenumbers.

    Returns
    -------
    k : ndarray, shape (N//2 + 1,)
    omega, eigenvectors : as :func:`dispersion`
    """
    model = _as_model(case_or_model)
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


# ------------------------------------------------------- discrete Jacobians
def grid_jacobian(model) -> np.ndarray:
    """The Jacobian of the discretised right-hand side at the basic state, from A(k).

    The Jacobian is block-circulant: block (f', f) is the circulant matrix
    whose first column is the inverse DFT of A(k_m)[f', f] over the grid
    wavenumbers k_m (A(-k) = conj A(k)).  Rows and columns are ordered as
    ``model.rhs(u).ravel()`` and ``u.ravel()``: field-major.

    Returns
    -------
    ndarray, shape (n_fields * N, n_fields * N), 1/s (in the state's units)
    """
    n = model.case.domain.points
    k = 2.0 * np.pi * np.fft.fftfreq(n, d=model.dz)
    A = matrix(model, np.abs(k), discrete=True)
    A = np.where((k < 0)[:, None, None], np.conj(A), A)
    col = np.fft.ifft(A, axis=0).real  # (N, nf, nf): first columns of the circulant blocks
    nf = A.shape[1]
    idx = (np.arange(n)[:, None] - np.arange(n)[None, :]) % n
    J = np.empty((nf * n, nf * n))
    for a in range(nf):
        for b in range(nf):
            J[a * n : (a + 1) * n, b * n : (b + 1) * n] = col[idx, a, b]
    return J


def numerical_jacobian(model, rel_step: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of the compiled ``model.rhs`` at the basic state.

    Independent of :func:`matrix`: it perturbs the state the simulator
    integrates, one grid value at a time.

    Parameters
    ----------
    rel_step : float
        Step relative to the field's scale (1 for p, v_0 for v, c_0 for c).

    Returns
    -------
    ndarray, shape (n_fields * N, n_fields * N)
    """
    u0 = model.uniform_state()
    nf, n = u0.shape
    scale = model.basic_state_scale()
    J = np.empty((nf * n, nf * n))
    for a in range(nf):
        h = rel_step * scale[a]
        for i in range(n):
            up, um = u0.copy(), u0.copy()
            up[a, i] += h
            um[a, i] -= h
            J[:, a * n + i] = ((model.rhs(up) - model.rhs(um)) / (2.0 * h)).ravel()
    return J


# ------------------------------------------------------ band, fastest mode
def top_growth(case_or_model, k, discrete: bool = False) -> np.ndarray:
    """Largest growth rate max_branch omega_i(k), 1/s, shape (len(k),)."""
    lam = np.linalg.eigvals(matrix(_as_model(case_or_model), k, discrete=discrete))
    return lam.real.max(axis=1)


def unstable_band(case_or_model, k, discrete: bool = False) -> list[tuple[float, float]]:
    """Intervals of k (1/m) where some branch grows, edges refined by root finding.

    Parameters
    ----------
    k : array_like
        Increasing sample wavenumbers, 1/m; k = 0 is skipped (its growth is
        the mean-flow mode, set by the forcing).  A band open at the first
        sample starts at ``k[0]`` (reported as 0 when the grid begins at 0);
        one open at the last sample ends at ``k[-1]``.

    Returns
    -------
    list of (k_low, k_high), 1/m
    """
    model = _as_model(case_or_model)
    k = np.asarray(k, dtype=float)
    starts_at_zero = k.size > 0 and k[0] == 0.0
    k = k[k > 0]
    if k.size == 0:
        return []
    g = top_growth(model, k, discrete)
    f = lambda x: float(top_growth(model, [x], discrete)[0])  # noqa: E731
    pos = g > 0
    bands, lo = [], None
    if pos[0]:
        lo = 0.0 if starts_at_zero else float(k[0])
    for i in range(1, k.size):
        if pos[i] and not pos[i - 1]:
            lo = brentq(f, k[i - 1], k[i], xtol=1e-12 * k[i], rtol=1e-12)
        elif pos[i - 1] and not pos[i]:
            bands.append((lo, brentq(f, k[i - 1], k[i], xtol=1e-12 * k[i], rtol=1e-12)))
            lo = None
    if lo is not None:
        bands.append((lo, float(k[-1])))
    return bands


def fastest_mode(case_or_model, k, discrete: bool = False) -> dict:
    """The fastest-growing mode over the sample wavenumbers k > 0.

    Returns
    -------
    dict
        ``k`` (1/m), ``omega`` (complex, rad/s), ``growth`` (omega_i, 1/s),
        ``celerity`` (omega_r/k, m/s), ``wavelength`` (2 pi/k, m),
        ``at_long_wave_end`` (the maximum is at the smallest k sampled: the
        growth rate increases towards k -> 0, no interior maximum) and then
        ``long_wave_limit``: the top growth rate at k = 1e-6 k_min, 1/s.
    """
    model = _as_model(case_or_model)
    k = np.asarray(k, dtype=float)
    k = k[k > 0]
    g = top_growth(model, k, discrete)
    i = int(np.argmax(g))
    edge = i == 0 or i == k.size - 1
    kbest = float(k[i])
    if not edge:
        res = minimize_scalar(
            lambda x: -float(top_growth(model, [x], discrete)[0]),
            bounds=(k[i - 1], k[i + 1]),
            method="bounded",
            options={"xatol": 1e-10 * k[i]},
        )
        if -res.fun >= g[i]:
            kbest = float(res.x)
    omega, _ = dispersion(model, [kbest], discrete)
    w = complex(omega[0, 0])
    out = {
        "k": kbest,
        "omega": w,
        "growth": w.imag,
        "celerity": w.real / kbest,
        "wavelength": 2.0 * np.pi / kbest,
        "at_long_wave_end": i == 0,
    }
    if i == 0:
        out["long_wave_limit"] = float(top_growth(model, [1e-6 * k[0]], discrete)[0])
    return out


# ------------------------------------------------------------- convergence
def semidiscrete_convergence(case, k, points=(64, 128, 256, 512), branch: int | None = None) -> dict:
    """Error of the semi-discrete dispersion against the continuous one as N doubles.

    Parameters
    ----------
    case : granpde.Case
        Its domain length is kept; ``domain.points`` takes each value.
    k : array_like
        Wavenumbers, 1/m: multiples of 2 pi/length so that they are grid modes.
    points : sequence of int
    branch : int, optional
        Compare only this branch (0: the fastest-growing one); default all.

    Returns
    -------
    dict
        ``points``, ``dz`` (m), ``error`` (max over k and branches of
        |omega_discrete - omega|, rad/s), ``growth_error`` (same for omega_i),
        ``order`` (log2 of successive error ratios, len(points) - 1).
    """
    k = np.atleast_1d(np.asarray(k, dtype=float))
    sel = slice(None) if branch is None else slice(branch, branch + 1)
    exact = dispersion(case, k)[0][sel]
    err, gerr, dzs = [], [], []
    for n in points:
        c = case.with_overrides({"domain.points": int(n)})
        om = dispersion(c, k, discrete=True)[0][sel]
        err.append(float(np.max(np.abs(om - exact))))
        gerr.append(float(np.max(np.abs(om.imag - exact.imag))))
        dzs.append(c.dz)
    err, gerr = np.array(err), np.array(gerr)
    ratio = np.array(dzs[:-1]) / np.array(dzs[1:])
    with np.errstate(divide="ignore", invalid="ignore"):
        order = np.log(err[:-1] / err[1:]) / np.log(ratio)
        gorder = np.log(gerr[:-1] / gerr[1:]) / np.log(ratio)
    return {"points": list(points), "dz": dzs, "error": err, "growth_error": gerr, "order": order, "growth_order": gorder}


# ---------------------------------------------------------- spatial stability
# The open tube imposes a real frequency omega at the inlet; the response
# travels with complex wavenumbers k(omega).  With continuous symbols every
# entry of A(k) is a polynomial of degree <= 2 in k (ik, -k^2, and the flux
# terms' ik (a + ik b)); with the stencils' symbols a Laurent polynomial in
# e = exp(i k dz) of degrees -2 ... 2.  det(A + i omega I) = 0 is then a
# polynomial eigenproblem, solved by companion linearisation.


def polynomial_matrix(case_or_model):
    """Coefficients of the continuous A(k) = A_0 + k A_1 + k^2 A_2.

    Returns
    -------
    list of three complex ndarrays (nf, nf): A_0, A_1, A_2

    Raises
    ------
    ValueError
        When A(k) is not a quadratic polynomial in k (the spectral plug-length
        filter exp(-a|k|) with a > 0, or a held mean that singles out k = 0).
    """
    model = _as_model(case_or_model)
    _check_polynomial(model)
    s = 1.0 / model.case.D
    Am, A0, Ap = matrix(model, [-s, 0.0, s])
    A1 = (Ap - Am) / (2.0 * s)
    A2 = (Ap + Am - 2.0 * A0) / (2.0 * s**2)
    for k in (2.7 * s, -4.1 * s):  # a higher degree would show here
        ref = matrix(model, [k])[0]
        if np.abs(A0 + k * A1 + k**2 * A2 - ref).max() > 1e-9 * np.abs(ref).max():
            raise ValueError("spatial theory: A(k) is not a quadratic polynomial in k for this case")
    return [A0, A1, A2]


def _check_polynomial(model):
    if model.family.holds_mean:
        raise ValueError("spatial theory: forcing.mode = flow_rate acts on k = 0 only (not a polynomial in k); use gravity")
    if model.case.physics.plug_length_a > 0 and any(t.filtered for t in model.family.terms):
        raise ValueError("spatial theory: the plug-length filter exp(-a|k|) is not a polynomial in k (set "
                         "physics.plug_length_a = 0 or closure.plug_length = fixed)")


def laurent_matrix(case_or_model):
    """Semi-discrete A = sum_{m=-2}^{2} B_m e^m, e = exp(i k dz), on the case's grid.

    The coefficients are the discrete Fourier transform of the semi-discrete
    A on 8 equally spaced k dz in [0, 2 pi), exact for the stencils' symbols;
    checked at another k.

    Returns
    -------
    list of five complex ndarrays (nf, nf): B_-2 ... B_2
    """
    model = _as_model(case_or_model)
    _check_polynomial(model)
    if model.scheme == "spectral":
        raise ValueError("spatial theory: the spectral scheme has no finite stencil (use discrete=False)")
    dz, M = model.dz, 8
    theta = 2.0 * np.pi * np.arange(M) / M
    A = matrix(model, theta / dz, discrete=True)
    powers = np.arange(-2, 3)
    coef = [np.tensordot(np.exp(-1j * m * theta), A, axes=(0, 0)) / M for m in powers]
    th = 0.731
    ref = matrix(model, [th / dz], discrete=True)[0]
    rebuilt = sum(c * np.exp(1j * m * th) for c, m in zip(coef, powers, strict=True))
    if np.abs(rebuilt - ref).max() > 1e-9 * np.abs(ref).max():
        raise ValueError("spatial theory: the semi-discrete A(k) reaches beyond exp(+-2 i k dz)")
    return coef


def _roots(coef, omega, dz=None, shift=0):
    """Roots of (sum_m coef[m] x^m + i omega I [x^shift]) y = 0: x = k, or x = e and k = -i log(e)/dz."""
    import scipy.linalg as sl

    coef = [np.asarray(c, dtype=complex) for c in coef]
    d, nf = len(coef) - 1, coef[0].shape[0]
    R = np.eye(d * nf, dtype=complex)
    R[-nf:, -nf:] = coef[-1]
    out = []
    for w in np.atleast_1d(np.asarray(omega, dtype=complex)):
        L = np.zeros((d * nf, d * nf), dtype=complex)
        L[: (d - 1) * nf, nf:] = np.eye((d - 1) * nf)
        for m in range(d):
            L[-nf:, m * nf : (m + 1) * nf] = -(coef[m] + (1j * w * np.eye(nf) if m == shift else 0.0))
        x = sl.eigvals(L, R)
        if dz is None:
            k = x[np.isfinite(x) & (np.abs(x) < 1e12)]
        else:
            x = x[np.isfinite(x) & (np.abs(x) > 1e-12) & (np.abs(x) < 1e12)]
            k = -1j * np.log(x) / dz
        out.append(np.sort_complex(k))
    n = min(len(k) for k in out)
    if any(len(k) != n for k in out):
        raise ValueError("spatial theory: the number of finite roots changes with omega")
    return np.array(out).T


def spatial_roots(case_or_model, omega, discrete: bool = False) -> np.ndarray:
    """Every complex wavenumber k(omega) of the dispersion relation det(A(k) + i omega I) = 0.

    Parameters
    ----------
    omega : complex or array_like
        Angular frequencies, rad/s (real for the signalling problem).
    discrete : bool
        The stencils' symbols on the case's grid (roots with Re k dz in
        (-pi, pi]) instead of the continuous ones.

    Returns
    -------
    complex ndarray, shape (n_roots, len(omega)), 1/m
    """
    model = _as_model(case_or_model)
    if discrete:
        return _roots(laurent_matrix(model), omega, dz=model.dz, shift=2)
    return _roots(polynomial_matrix(model), omega)


def _match(prev, new):
    """Reorder ``new`` to follow ``prev`` (nearest assignment)."""
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(np.abs(prev[:, None] - new[None, :]))
    return new[cols[np.argsort(rows)]]


def _follow(roots_at, r, s0, s1, steps):
    """Follow the roots ``r`` = roots_at(s0) continuously to s1.

    The step is halved until every root moves by less than a third of its
    distance to the nearest other root, so that roots passing close to each
    other (near a branch point) are not swapped.
    """
    h = (s1 - s0) / steps
    s = s0
    while (s1 - s) * np.sign(s1 - s0) > 0:
        h = np.sign(h) * min(abs(h), abs(s1 - s))
        new = _match(r, roots_at(s + h))
        gap = np.abs(r[:, None] - r[None, :]) + np.diag(np.full(r.size, np.inf))
        if np.all(np.abs(new - r) < gap.min(axis=1) / 3.0) or abs(h) < 1e-14 * max(abs(s0), 1.0):
            r, s = new, s + h
            h *= 1.5
        else:
            h /= 2.0
    return r


def temporal_bound(case_or_model) -> float:
    """Largest temporal growth rate over real k (sampled 1e-4 <= kD <= 1e3), 1/s."""
    model = _as_model(case_or_model)
    kD = np.concatenate([[0.0], np.logspace(-4, 3, 1401)])
    return float(top_growth(model, kD / model.case.D).max())


def spatial_branches(case_or_model, omega, discrete: bool = False, steps: int = 400) -> dict:
    """Complex wavenumbers k(omega), sorted into downstream (k+) and upstream (k-) branches.

    Briggs-Bers: for Im(omega) above every temporal growth rate no root is
    real; those with Im k > 0 carry the response downstream of a source
    (z > z_s, down the tube: k+), the others upstream (k-).  Each root is
    followed as Im(omega) is lowered to the given real omega.

    Returns
    -------
    dict
        ``omega`` (n_omega,), ``k`` (n_roots, n_omega) 1/m, ``downstream``
        (bool, same shape), ``spatial_growth`` (n_omega,): the largest -Im k
        over the k+ branches (1/m; > 0: an inlet signal grows down the
        tube), ``k_growing``: that root, ``sigma_max`` (1/s) where the
        classification was made.
    """
    model = _as_model(case_or_model)
    coef = laurent_matrix(model) if discrete else polynomial_matrix(model)
    dz, shift = (model.dz, 2) if discrete else (None, 0)
    sigma_max = 2.0 * max(temporal_bound(model), 0.0) + 1.0
    return _branches(coef, omega, sigma_max, dz, shift, steps)


def _branches(coef, omega, sigma_max, dz=None, shift=0, steps=400) -> dict:
    """:func:`spatial_branches` on the coefficients of A (continuous: dz None; Laurent: dz, shift 2)."""
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    ks, side = [], []
    for w in omega:
        r = _roots(coef, w + 1j * sigma_max, dz, shift)[:, 0]
        ks.append(_follow(lambda sg, w=w: _roots(coef, w + 1j * sg, dz, shift)[:, 0], r, sigma_max, 0.0, steps))
        side.append(r.imag > 0)
    k, down = np.array(ks).T, np.array(side).T
    growth = np.where(down, -k.imag, -np.inf)
    best = np.argmax(growth, axis=0)
    cols = np.arange(omega.size)
    return {"omega": omega, "k": k, "downstream": down, "spatial_growth": growth[best, cols],
            "k_growing": k[best, cols], "sigma_max": sigma_max}


def _branch_derivative(A, k, lam_ref):
    """Eigenvalue of A(k) nearest lam_ref and its d/dk (left and right eigenvectors)."""
    M = A[0] + k * A[1] + k * k * A[2]
    lam, X = np.linalg.eig(M)
    j = int(np.argmin(np.abs(lam - lam_ref)))
    lamL, Y = np.linalg.eig(M.conj().T)
    jl = int(np.argmin(np.abs(lamL.conj() - lam[j])))
    x, y = X[:, j], Y[:, jl]
    return lam[j], (y.conj() @ (A[1] + 2.0 * k * A[2]) @ x) / (y.conj() @ x)


def pinch_point(case_or_model, steps: int = 200) -> dict:
    """Absolute frequency omega_0 = omega(k_0) with d omega/dk (k_0) = 0: convective or absolute.

    The saddle is followed from the temporal maximum k_max, which is the
    saddle of omega(k) - V k for V the group velocity there, to V = 0 (the
    laboratory frame; Huerre & Monkewitz 1990), by Newton's method on
    d omega/dk = V.  The pinch is checked: the two roots k(omega) that merge
    at k_0 must come from opposite half-planes as Im(omega) grows (the
    criterion of :func:`spatial_branches`).  The continuation can end on a
    saddle that does not pinch, or on a pinch below the highest one; the
    multi-start saddle search of :func:`open_tube_mode` (every saddle, each
    checked by Briggs-Bers) then gives the pinch of highest Im omega, which
    is the absolute growth rate.  Continuous symbols.

    Returns
    -------
    dict
        ``k0`` (1/m), ``omega0`` (rad/s), ``absolute_growth`` (Im omega_0,
        1/s), ``temporal_growth`` (the maximum over real k), ``k_max`` (1/m),
        ``group_velocity`` (m/s, at k_max), ``pinch`` (bool: k_0 is a checked
        pinch), ``character``: ``stable``, ``convective`` (omega_0,i < 0 <
        temporal growth, or no pinch found) or ``absolute`` (a pinch with
        omega_0,i > 0), ``k_continued`` (where the continuation ended, 1/m).
    """
    model = _as_model(case_or_model)
    D = model.case.D
    A = polynomial_matrix(model)
    top = _temporal(A, D)
    kmax, vg, temporal, lam = top["k_max"], top["group_velocity"], top["temporal_growth"], top["lam_max"]
    k = kmax + 0j
    for V in np.linspace(vg, 0.0, steps + 1)[1:]:
        for _ in range(50):
            lam, dl = _branch_derivative(A, k, lam)
            h = 1e-7 * max(abs(k), 1.0 / D)
            _, dl2 = _branch_derivative(A, k + h, lam)
            step = (1j * dl - V) / (1j * (dl2 - dl) / h)
            k = k - step
            if abs(step) < 1e-12 * max(abs(k), 1.0 / D):
                break
    lam, _ = _branch_derivative(A, k, lam)
    omega0 = complex(1j * lam)
    sigma_max = 2.0 * max(temporal_bound(model), 0.0) + 1.0 + abs(omega0.imag)
    s0 = omega0.imag + 1e-6 * max(1.0, abs(omega0))
    r = _roots(A, omega0.real + 1j * s0)[:, 0]
    pair = np.argsort(np.abs(r - k))[:2]
    r = _follow(lambda sg: _roots(A, omega0.real + 1j * sg)[:, 0], r, s0, sigma_max, steps)
    pinch = bool(np.sign(r[pair[0]].imag) != np.sign(r[pair[1]].imag))
    continued = complex(k)
    # the continuation can end on a saddle that does not pinch, or on a pinch below
    # the highest one (which sets the absolute growth): the multi-start search decides
    best = _absolute(A, D, temporal, full=True) if temporal > 0 else None
    if best is not None and (not pinch or best[1].imag > omega0.imag + 1e-9 * max(1.0, abs(omega0))):
        k, omega0, pinch = best[0], complex(best[1]), True
    character = "stable" if temporal <= 0 else ("absolute" if pinch and omega0.imag > 0 else "convective")
    return {"k0": complex(k), "omega0": omega0, "absolute_growth": omega0.imag, "temporal_growth": temporal,
            "k_max": kmax, "group_velocity": vg, "pinch": pinch, "character": character,
            "k_continued": continued}


# -------------------------------------------------- the open tube's selected wave
# A tube fed at the top is not a periodic box: the wave it develops is selected
# by its response to the inlet, not by the fastest temporal mode.  Absolutely
# unstable (Im omega_0 > 0): the disturbance grows in place and the tube's
# global mode, a front held at the inlet, oscillates at the absolute frequency
# Re omega_0 (Huerre & Monkewitz 1990; Chomaz 2005; Pier & Huerre 2001);
# convectively unstable: the tube amplifies the inlet's noise, and the most
# amplified real frequency wins downstream.  docs/plugs.md, *The open-tube
# predictor*, gives the choices and their checks.


def _poly_eigvals(A, k) -> np.ndarray:
    """Eigenvalues of A_0 + k A_1 + k^2 A_2 at each k, shape (len(k), nf) (vectorised)."""
    k = np.atleast_1d(np.asarray(k, dtype=complex))
    M = A[0][None] + k[:, None, None] * A[1][None] + (k * k)[:, None, None] * A[2][None]
    return np.linalg.eigvals(M)


def _temporal(A, D: float) -> dict:
    """The temporal maximum over real k (the kD sampling and refinement of :func:`pinch_point`), vectorised."""
    kD = np.logspace(-4, 3, 1401)
    lam_grid = _poly_eigvals(A, kD / D)
    g = lam_grid.real.max(axis=1)
    i = int(np.argmax(g))
    lo, hi = kD[max(i - 1, 0)] / D, kD[min(i + 1, kD.size - 1)] / D
    res = minimize_scalar(lambda x: -float(_poly_eigvals(A, [x])[0].real.max()), bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-12 * hi})
    kmax = float(res.x)
    lam = _poly_eigvals(A, [kmax])[0]
    lam, dl = _branch_derivative(A, kmax + 0j, lam[np.argmax(lam.real)])
    top = lam_grid[np.arange(kD.size), np.argmax(lam_grid.real, axis=1)]
    g0 = float(_poly_eigvals(A, [0.0])[0].real.max())
    return {"temporal_growth": float(lam.real), "k_max": kmax, "group_velocity": float((1j * dl).real),
            "lam_max": complex(lam), "kD": kD, "omega_top": 1j * top, "bound": max(float(g.max()), g0)}


def _lam_dlam(A, k):
    """Eigenvalues of A(k) and their derivatives d lambda/dk at each k (stacked eig; X^-1 A'(k) X)."""
    M = A[0][None] + k[:, None, None] * A[1][None] + (k * k)[:, None, None] * A[2][None]
    Mp = A[1][None] + 2.0 * k[:, None, None] * A[2][None]
    lam, X = np.linalg.eig(M)
    dl = np.einsum("nij,njk,nki->ni", np.linalg.inv(X), Mp, X)
    return lam, dl


#: starting points of the saddle search, k D = re + i im
_SADDLE_STARTS = (np.concatenate([[0.0], np.geomspace(0.02, 20.0, 9)])[:, None]
                  + 1j * np.array([-8.0, -2.0, -0.5, 0.0, 0.5, 2.0, 8.0])[None, :]).ravel()


def _saddles(A, D: float, iterations: int = 60) -> list[tuple[complex, complex]]:
    """Every saddle d omega/dk = 0 of every branch that Newton finds from the grid ``_SADDLE_STARTS`` (times 1/D).

    Each start follows each eigenvalue branch of A(k) (the nearest eigenvalue
    from one step to the next); Newton on d lambda/dk = 0, the second
    derivative by a complex difference, steps limited to the size of k.  The
    converged points, deduplicated, are the double roots k(omega) at which a
    pinch can happen.  Returns [(k, omega)], omega = i lambda.
    """
    nf = A[0].shape[0]
    k = np.repeat(_SADDLE_STARTS / D, nf).astype(complex)
    lam0, _ = _lam_dlam(A, _SADDLE_STARTS / D + 0j)
    lam = lam0.ravel()
    done = np.zeros(k.size, dtype=bool)
    live = np.arange(k.size)
    for _ in range(iterations):
        kl, rows = k[live], np.arange(live.size)
        lk, dk = _lam_dlam(A, kl)
        j = np.argmin(np.abs(lk - lam[live][:, None]), axis=1)
        ll, d1 = lk[rows, j], dk[rows, j]
        h = 1e-6 * np.maximum(np.abs(kl), 1.0 / D)
        lh, dh = _lam_dlam(A, kl + h)
        jh = np.argmin(np.abs(lh - ll[:, None]), axis=1)
        d2 = (dh[rows, jh] - d1) / h
        with np.errstate(all="ignore"):
            step = np.where(d2 != 0, d1 / d2, 0.0)
            cap = 0.5 * np.maximum(np.abs(kl), 1.0 / D)
            big = np.abs(step) > cap
            step = np.where(big, step / np.abs(step) * cap, step)
        step = np.where(np.isfinite(step), step, 0.0)
        k[live], lam[live] = kl - step, ll
        conv = np.abs(step) < 1e-11 * np.maximum(np.abs(kl), 1.0 / D)
        done[live[conv]] = True
        live = live[~conv & (np.abs(kl) * D < 1e4)]
        if live.size == 0:
            break
    k = k[done & (np.abs(k) * D <= 1e3)]
    out = []
    if k.size == 0:
        return out
    lk, dk = _lam_dlam(A, k)
    jj = np.argmin(np.abs(dk), axis=1)
    rows = np.arange(k.size)
    lam, d1 = lk[rows, jj], dk[rows, jj]
    for kk, ll, dd in zip(k, lam, d1, strict=True):
        if abs(dd) * (1.0 / D) > 1e-6 * max(abs(ll), 1.0):
            continue
        if not any(abs(kk - o[0]) < 1e-6 * max(abs(kk), 1.0 / D) for o in out):
            out.append((complex(kk), complex(1j * ll)))
    return out


def _pinches(A, k0: complex, omega0: complex, sigma_max: float, D: float) -> bool:
    """Briggs-Bers: do the two roots k(omega) that meet at (k0, omega0) come from opposite half-planes?"""
    s0 = omega0.imag + 1e-6 * max(1.0, abs(omega0))
    r = _roots(A, omega0.real + 1j * s0)[:, 0]
    pair = np.argsort(np.abs(r - k0))[:2]
    if abs(r[pair[1]] - k0) > 1e-2 * max(abs(k0), 1.0 / D):
        return False
    r = _follow(lambda sg: _roots(A, omega0.real + 1j * sg)[:, 0], r, s0, sigma_max, 20)
    return bool(np.sign(r[pair[0]].imag) != np.sign(r[pair[1]].imag))


def _absolute(A, D: float, bound: float, candidates: int = 8, full: bool = True):
    """The pinch point of highest Im omega among the saddles (:func:`_saddles`): (k0, omega0) or None.

    Of each mirror pair (k, omega), (-conj k, -conj omega) the one with Re k >= 0 is
    kept.  ``full = False`` checks only the saddles with Im omega > 0 (enough to
    tell absolute from convective).
    """
    found = []
    for k0, w0 in _saddles(A, D):
        if k0.real < 0:
            k0, w0 = -k0.conjugate(), -w0.conjugate()
        if not any(abs(k0 - o[0]) < 1e-6 * max(abs(k0), 1.0 / D) for o in found):
            found.append((k0, w0))
    found.sort(key=lambda t: -t[1].imag)
    for k0, w0 in found[:candidates]:
        if not full and w0.imag <= 0:
            break
        if _pinches(A, k0, w0, 2.0 * max(bound, 0.0) + 1.0 + abs(w0.imag), D):
            return k0, w0
    return None


def _spatial_newton(A, omega: float, k, lam, D: float, maxit: int = 40):
    """The root k of lambda(k) = -i omega on the branch of A(k) through (k, lam), by Newton; None if it fails."""
    target = -1j * omega
    for _ in range(maxit):
        lam, dl = _branch_derivative(A, k, lam)
        if dl == 0 or not np.isfinite(dl):
            return None
        step = (lam - target) / dl
        k = k - step
        if not np.isfinite(k):
            return None
        if abs(step) < 1e-13 * max(abs(k), 1.0 / D):
            return complex(k)
    return None


def _most_amplified(A, D: float, s: dict, omega_points: int):
    """Real omega of the largest spatial growth -Im k on the temporal top branch's spatial continuation.

    Gaster's start k_max - i omega_i/v_g at omega_r(k_max), then continuation in
    omega over the frequencies of the temporally unstable band (``omega_points``
    samples, each Newton started from its neighbour's root) and a bounded Brent
    refinement around the best sample.  Returns (omega, k, at_edge) or None.
    """
    om = s["omega_top"]
    band = om.imag > 0
    wr = om.real[band]
    lam_max = s["lam_max"]
    w_start = float((1j * lam_max).real)
    w_lo, w_hi = min(wr.min(), w_start), max(wr.max(), w_start)
    pad = 1e-3 * max(abs(w_hi - w_lo), abs(w_start), 1.0)
    grid = np.linspace(w_lo - pad, w_hi + pad, omega_points)
    j0 = int(np.argmin(np.abs(grid - w_start)))
    k_start = s["k_max"] - 1j * s["temporal_growth"] / s["group_velocity"] if s["group_velocity"] != 0 else s["k_max"] + 0j
    k0 = _spatial_newton(A, grid[j0], k_start, lam_max, D)
    if k0 is None:
        return None
    ks = np.full(grid.size, np.nan + 0j)
    ks[j0] = k0
    for order in (range(j0 + 1, grid.size), range(j0 - 1, -1, -1)):
        prev = k0
        for j in order:
            lam = _poly_eigvals(A, [prev])[0]
            lam = lam[np.argmin(np.abs(lam + 1j * grid[j]))]
            kj = _spatial_newton(A, grid[j], prev, lam, D)
            if kj is None:
                break
            ks[j], prev = kj, kj
    growth = np.where(np.isfinite(ks), -ks.imag, -np.inf)
    jb = int(np.argmax(growth))
    at_edge = jb in (0, grid.size - 1) or not (np.isfinite(growth[jb - 1]) and np.isfinite(growth[jb + 1]))
    wbest, kbest = float(grid[jb]), complex(ks[jb])
    if not at_edge:
        memo = {}

        def neg(w):
            lam = _poly_eigvals(A, [kbest])[0]
            kk = _spatial_newton(A, w, kbest, lam[np.argmin(np.abs(lam + 1j * w))], D)
            memo[w] = kk
            return np.inf if kk is None else kk.imag

        res = minimize_scalar(neg, bounds=(grid[jb - 1], grid[jb + 1]), method="bounded",
                              options={"xatol": 1e-10 * max(abs(grid[jb]), pad)})
        kk = memo.get(res.x)
        if kk is not None and -kk.imag >= growth[jb]:
            wbest, kbest = float(res.x), kk
    return wbest, kbest, at_edge


def _open_tube_mode(A, D: float, omega_points: int = 24, check: bool = True, full: bool = True) -> dict:
    """:func:`open_tube_mode` on the coefficients A_0, A_1, A_2 of A(k); D the length scale of the k grid."""
    s = _temporal(A, D)
    s["sigma_max"] = 2.0 * max(s["bound"], 0.0) + 1.0
    pinch = _absolute(A, D, s["bound"], full=full)
    k0, omega0 = pinch if pinch is not None else (complex(np.nan, np.nan), complex(np.nan, np.nan))
    out = {"k0": k0, "omega0": omega0, "absolute_growth": omega0.imag, "temporal_growth": s["temporal_growth"],
           "k_max": s["k_max"], "group_velocity": s["group_velocity"], "at_edge": False, "method": None}
    nan = {"omega": np.nan, "k": complex(np.nan, np.nan), "wavelength": np.nan, "celerity": np.nan,
           "spatial_growth": np.nan, "oscillating": False}
    if s["temporal_growth"] <= 0:
        out.update(character="stable", **nan)
        return out
    if pinch is not None and omega0.imag > 0:
        # the global mode of the tube: a front held at the inlet, at the absolute frequency and the
        # saddle's own wavenumber (the k+ root at real Re omega_0 is not defined: it jumps there)
        out["character"] = "absolute"
        w, k, method = float(omega0.real), k0, "pinch"
    else:
        out["character"] = "convective"
        found = _most_amplified(A, D, s, omega_points)
        method = "continuation"
        if found is not None:
            w, k, out["at_edge"] = found
        if check or found is None:
            # the root found must be the most amplified downstream (k+) root of spatial_branches there
            ok = False
            if found is not None:
                br = _branches(A, [w], s["sigma_max"])
                j = int(np.argmin(np.abs(br["k"][:, 0] - k)))
                ok = bool(br["downstream"][j, 0]) and abs(br["k_growing"][0] - k) <= 1e-7 * max(abs(k), 1.0 / D)
            if not ok:
                w, k, out["at_edge"] = _most_amplified_by_branches(A, s, omega_points)
                method = "branches"
    # a wave with Re k = 0 (to round-off: |Re k| D < 1e-6) does not oscillate: no train, no phase speed
    wave = abs(k.real) * D >= 1e-6
    out.update(omega=w, k=k, spatial_growth=-k.imag, method=method, oscillating=bool(wave),
               wavelength=2.0 * np.pi / abs(k.real) if wave else np.inf,
               celerity=w / k.real if wave else np.nan)
    return out


def _most_amplified_by_branches(A, s: dict, omega_points: int):
    """The slow, safe path: the largest spatial growth of :func:`spatial_branches` over the band's frequencies."""
    om = s["omega_top"]
    wr = om.real[om.imag > 0]
    pad = 1e-3 * max(np.ptp(wr), abs(wr).max(), 1.0)
    grid = np.linspace(wr.min() - pad, wr.max() + pad, omega_points)
    br = _branches(A, grid, s["sigma_max"])
    jb = int(np.argmax(br["spatial_growth"]))
    at_edge = jb in (0, grid.size - 1)
    wbest, kbest = float(grid[jb]), complex(br["k_growing"][jb])
    if not at_edge:
        res = minimize_scalar(lambda w: -float(_branches(A, [w], s["sigma_max"])["spatial_growth"][0]),
                              bounds=(grid[jb - 1], grid[jb + 1]), method="bounded")
        b = _branches(A, [float(res.x)], s["sigma_max"])
        if b["spatial_growth"][0] >= br["spatial_growth"][jb]:
            wbest, kbest = float(res.x), complex(b["k_growing"][0])
    return wbest, kbest, at_edge


def open_tube_mode(case_or_model, omega_points: int = 24, check: bool = True, full: bool = True) -> dict:
    """The wave an open tube fed at the top develops, by the local spatio-temporal theory.

    - **absolute** (a pinch point with Im omega_0 > 0): the tube's global mode, a
      front held at the inlet, oscillates at the absolute frequency Re omega_0
      with the saddle's wavenumber k_0 (Huerre & Monkewitz 1990; Chomaz 2005);
    - **convective** (every pinch point has Im omega_0 <= 0, some k grows): the
      tube is a noise amplifier; the real omega of the largest spatial growth
      -Im k over the downstream (k+) roots of :func:`spatial_branches`, and k
      that root;
    - **stable**: NaN.

    The two rules agree where the character changes (the pinch point reaches the
    real omega axis).  The wavelength is 2 pi/|Re k|, the celerity the phase
    speed omega/Re k (m/s, positive down the tube).  A selected k with Re k = 0
    (|Re k| D < 1e-6: a non-oscillating absolute mode, growing in place) is no
    train: wavelength inf, celerity NaN, ``oscillating`` False.  Continuous symbols.

    The absolute frequency is the pinch of highest Im omega among the saddles
    d omega/dk = 0 that a multi-start Newton search finds (each checked by
    Briggs-Bers, as :func:`pinch_point` checks its own), not a continuation from
    the temporal maximum, which can land on another saddle.

    Parameters
    ----------
    omega_points : int
        Frequencies sampled across the temporally unstable band (convective).
    check : bool
        Confirm the convective root against :func:`spatial_branches` (that it is
        the most amplified k+ root at its frequency); if it is not, the answer
        is taken from :func:`spatial_branches` over the frequency samples.
    full : bool
        Find omega_0 also where it is convective (False: only tell absolute
        from convective; omega_0 is then NaN for a convective case; faster).

    Returns
    -------
    dict
        ``character``, ``omega`` (rad/s, real), ``k`` (complex, 1/m),
        ``wavelength`` (m), ``celerity`` (m/s), ``spatial_growth`` (-Im k, 1/m),
        ``temporal_growth`` (1/s), ``k_max`` (1/m), ``group_velocity`` (m/s, at
        k_max), ``omega0``, ``k0``, ``absolute_growth`` (the pinch point of
        highest Im omega; NaN if none is found), ``at_edge`` (the convective
        maximum lies at an end of the sampled frequencies), ``method``
        (``pinch``, ``continuation`` or ``branches``), ``oscillating``.
    """
    model = _as_model(case_or_model)
    return _open_tube_mode(polynomial_matrix(model), model.case.D, omega_points, check, full)
