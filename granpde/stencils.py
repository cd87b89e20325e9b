"""Periodic 1D difference operators and their Fourier symbols.

Each operator has a numba kernel (used by the compiled right-hand side) and a
symbol ``sigma(k, dz)`` such that the operator maps ``exp(i k z_j)`` to
``sigma(k) exp(i k z_j)``.  The linear module takes its semi-discrete
dispersion relation from these symbols, so the discretisation is stated once.

Schemes (``numerics.scheme``)
-----------------------------
``centred``   all first derivatives centred, 2nd order
``upwind1``   centred, but advective derivatives 1st-order upwind
``upwind2``   centred, but advective derivatives 2nd-order upwind (default)
``spectral``  pseudo-spectral (FFT) derivatives; exact for resolved modes

The upwind direction is the sign of the local grain speed v: every advective
term of the model transports at a speed proportional to v.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def d1_centred(u, dz):
    n = u.size
    out = np.empty(n)
    inv = 0.5 / dz
    for i in range(n):
        out[i] = (u[(i + 1) % n] - u[i - 1]) * inv
    return out


@njit(cache=True)
def d2_centred(u, dz):
    n = u.size
    out = np.empty(n)
    inv = 1.0 / (dz * dz)
    for i in range(n):
        out[i] = (u[(i + 1) % n] - 2.0 * u[i] + u[i - 1]) * inv
    return out


@njit(cache=True)
def d1_upwind1(u, vel, dz):
    n = u.size
    out = np.empty(n)
    inv = 1.0 / dz
    for i in range(n):
        if vel[i] >= 0.0:
            out[i] = (u[i] - u[i - 1]) * inv
        else:
            out[i] = (u[(i + 1) % n] - u[i]) * inv
    return out


@njit(cache=True)
def d1_upwind2(u, vel, dz):
    n = u.size
    out = np.empty(n)
    inv = 0.5 / dz
    for i in range(n):
        if vel[i] >= 0.0:
            out[i] = (3.0 * u[i] - 4.0 * u[i - 1] + u[i - 2]) * inv
        else:
            out[i] = (-3.0 * u[i] + 4.0 * u[(i + 1) % n] - u[(i + 2) % n]) * inv
    return out


@njit(cache=True)
def spectral_d1_hat(uh, n, dz):
    """First derivative of the signal whose rfft is uh (n points); the Nyquist mode is dropped (no odd derivative)."""
    k = 2.0 * np.pi * np.arange(uh.size) / (n * dz)
    if n % 2 == 0:
        k[-1] = 0.0
    return np.fft.irfft(1j * k * uh, n)


@njit(cache=True)
def spectral_d2_hat(uh, n, dz):
    """Second derivative of the signal whose rfft is uh (n points)."""
    k = 2.0 * np.pi * np.arange(uh.size) / (n * dz)
    return np.fft.irfft(-(k * k) * uh, n)


@njit(cache=True)
def apply_multiplier(u, mult):
    """Apply a real Fourier multiplier given on the rfft wavenumbers."""
    return np.fft.irfft(np.fft.rfft(u) * mult, u.size)


# ---------------------------------------------------------------- symbols
def grid_wavenumbers(n: int, dz: float) -> np.ndarray:
    """Non-negative wavenumbers of the rfft of n points, 1/m."""
    return 2.0 * np.pi * np.arange(n // 2 + 1) / (n * dz)


def decay_multiplier(a: float, n: int, dz: float) -> np.ndarray:
    """exp(-a k) on :func:`grid_wavenumbers`: the spectral plug-length factor E[.] of the closure (a, m),
    as the model passes it to its kernels (``mult``) and :func:`apply_multiplier` applies it."""
    return np.exp(-a * grid_wavenumbers(n, dz))


def symbol(op: str, scheme: str, k, dz: float | None, upwind_sign: float = 1.0):
    """Fourier symbol of a derivative, or the exact one for ``dz=None``.

    Parameters
    ----------
    op : {"d1", "du", "d2"}
        Centred first derivative, advective (upwinded) first derivative,
        second derivative.
    scheme : str
        One of :data:`granpde.parameters.SCHEMES`.
    k : array_like
        Wavenumbers, 1/m.
    dz : float or None
        Grid spacing, m; ``None`` gives the continuous symbols ik and -k^2.
    upwind_sign : float
        Sign of the transporting speed (the basic-state grain speed).
    """
    k = np.asarray(k, dtype=float)
    if dz is None:
        return {"d1": 1j * k, "du": 1j * k, "d2": -(k**2) + 0j}[op]
    if scheme == "spectral":
        if op == "d2":
            return -(k**2) + 0j
        # the kernel zeroes the Nyquist mode of the odd derivative
        return np.where(np.isclose(np.abs(k) * dz, np.pi), 0j, 1j * k)
    theta = k * dz
    if op == "d2":
        return (-4.0 * np.sin(theta / 2) ** 2 / dz**2) + 0j
    if op == "d1" or scheme == "centred":
        return 1j * np.sin(theta) / dz
    s = 1.0 if upwind_sign >= 0 else -1.0
    e = np.exp(-1j * s * theta)
    if scheme == "upwind1":
        return s * (1.0 - e) / dz
    if scheme == "upwind2":
        return s * (3.0 - 4.0 * e + e * e) / (2.0 * dz)
    raise ValueError(f"unknown scheme {scheme!r}")


# ------------------------------------------------ element-loop row helpers
# Row updates as loops, not slice assignments: numba compiles, for every
# array-to-slice assignment, an error path that formats the shapes (its string
# machinery cost 2-4 s of every cold first run); element assignment has none.
@njit(cache=True)
def row_set(out, row, x):
    """out[row, :] = x."""
    for i in range(x.size):
        out[row, i] = x[i]


@njit(cache=True)
def row_add(out, row, x, sign):
    """out[row, :] += sign x (sign = +-1: exact, as out[row] += x or -= x)."""
    for i in range(x.size):
        out[row, i] += sign * x[i]


@njit(cache=True)
def copy_into(dst, src):
    """dst[:, :] = src for two 2-D arrays of the same shape."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True)
def axpy_into(dst, u, a, k):
    """dst[:, :] = u + a k (element loops) for 2-D arrays of one shape; a scalar."""
    for i in range(u.shape[0]):
        for j in range(u.shape[1]):
            dst[i, j] = u[i, j] + a * k[i, j]


# ------------------------------------------------ finite-volume face operators
# Face j is the interface j + 1/2 between cells j and j + 1 (periodic).  The
# flux-form terms of :mod:`granpde.closures` evaluate a flux on the faces from
# these face values and :func:`face_divergence` differences it, so that the
# sum over cells of the update vanishes to round-off (conservation).
@njit(cache=True)
def face_average(u):
    """(u_j + u_{j+1})/2 on face j + 1/2."""
    n = u.size
    out = np.empty(n)
    for i in range(n):
        out[i] = 0.5 * (u[i] + u[(i + 1) % n])
    return out


@njit(cache=True)
def face_gradient(u, dz):
    """(u_{j+1} - u_j)/dz on face j + 1/2."""
    n = u.size
    out = np.empty(n)
    inv = 1.0 / dz
    for i in range(n):
        out[i] = (u[(i + 1) % n] - u[i]) * inv
    return out


@njit(cache=True)
def face_upwind3(u, vel):
    """Upwind-biased third-order face value with a positivity clip.

    Notes
    -----
    For ``vel >= 0`` on face j + 1/2 the value is reconstructed from cell j,
    (-u_{j-1} + 5 u_j + 2 u_{j+1})/6 (the kappa = 1/3 MUSCL scheme, linear, so
    the linear theory has its exact symbol), then clipped to [0, 2 u_j]: with
    that clip a forward-Euler step of the conservative update keeps u >= 0
    whenever |vel| dt/dz <= 1/2 (the outflow of a cell never exceeds its
    content).  The clip is inactive for small perturbations of a positive
    state, so it does not alter the linear growth rates.
    """
    n = u.size
    out = np.empty(n)
    for i in range(n):
        if vel[i] >= 0.0:
            ui = u[i]
            f = (-u[i - 1] + 5.0 * ui + 2.0 * u[(i + 1) % n]) / 6.0
        else:
            ui = u[(i + 1) % n]
            f = (2.0 * u[i] + 5.0 * ui - u[(i + 2) % n]) / 6.0
        hi = 2.0 * ui if ui > 0.0 else 0.0
        if f < 0.0:
            f = 0.0
        elif f > hi:
            f = hi
        out[i] = f
    return out


@njit(cache=True)
def face_divergence(flux, dz):
    """(F_{j+1/2} - F_{j-1/2})/dz on cell j (conservative difference)."""
    n = flux.size
    out = np.empty(n)
    inv = 1.0 / dz
    for i in range(n):
        out[i] = (flux[i] - flux[i - 1]) * inv
    return out


def face_symbol(op: str, k, dz: float | None, upwind_sign: float = 1.0):
    """Fourier symbol of a face operator (face j + 1/2 relative to cell j).

    Parameters
    ----------
    op : {"average", "upwind3", "gradient", "divergence"}
        Face average, upwind-biased face value (unclipped), face gradient,
        conservative difference (faces to cells).
    k : array_like
        Wavenumbers, 1/m.
    dz : float or None
        Grid spacing, m; ``None``: continuous limit (1, 1, ik, ik).
    upwind_sign : float
        Sign of the face velocity of the basic state.
    """
    k = np.asarray(k, dtype=float)
    if dz is None:
        return {"average": 1.0 + 0j * k, "upwind3": 1.0 + 0j * k, "gradient": 1j * k, "divergence": 1j * k}[op]
    e = np.exp(1j * k * dz)
    if op == "average":
        return 0.5 * (1.0 + e)
    if op == "upwind3":
        if upwind_sign >= 0:
            return (-1.0 / e + 5.0 + 2.0 * e) / 6.0
        return (2.0 + 5.0 * e - e * e) / 6.0
    if op == "gradient":
        return (e - 1.0) / dz
    if op == "divergence":
        return (1.0 - 1.0 / e) / dz
    raise ValueError(f"unknown face operator {op!r}")


# ------------------------------------------------------------ powers in the fused loops
#: |x - 1| up to which :func:`pow_fast` sums the binomial series (9 terms: the remainder is below 1e-18)
POW_SERIES_REACH = 2.0**-7
#: the largest |e| of an integral exponent :func:`pow_fast` takes by multiplications
POW_INTEGRAL_MAX = 64.0


@njit(cache=True)
def pow_plan(e):
    """What :func:`pow_fast` needs of a loop-invariant exponent e, computed once per loop.

    ``(kind, e, c_0 .. c_8)``: kind 1 for an integral e with |e| <= :data:`POW_INTEGRAL_MAX`
    (multiplications), 2 for |e| <= 2 otherwise (the binomial series near x = 1, c_k = binom(e, k)),
    0 else (libm's pow).
    """
    kind = 0.0
    if e == np.floor(e) and abs(e) <= POW_INTEGRAL_MAX:
        kind = 1.0
    elif abs(e) <= 2.0:
        kind = 2.0
    c1 = e
    c2 = c1 * (e - 1.0) / 2.0
    c3 = c2 * (e - 2.0) / 3.0
    c4 = c3 * (e - 3.0) / 4.0
    c5 = c4 * (e - 4.0) / 5.0
    c6 = c5 * (e - 5.0) / 6.0
    c7 = c6 * (e - 6.0) / 7.0
    c8 = c7 * (e - 7.0) / 8.0
    return (kind, e, 1.0, c1, c2, c3, c4, c5, c6, c7, c8)


@njit(cache=True)
def pow_fast(x, plan):
    """``x ** e`` with ``plan = pow_plan(e)``, without libm's ``pow`` where that is safe.

    numba's ``**`` is a call to libm's ``pow`` (~11 ns here, and no vectorisation around it): the
    plug train's three per cell were ~60 % of its right-hand side (docs/benchmarks.md, issue 17
    session 6).  Integral e (|e| <= 64): binary powering, relative error below |e| ulp (``pow``:
    0.52 ulp; the reciprocal adds its own half ulp for e < 0: 0.50 ulp at e = -1, 1.41 at -2, measured
    against mpmath); 1/x^|e| for e < 0 where x^|e| is a normal number, libm's ``pow`` where it is 0,
    subnormal or overflows.  |e| <= 2 and |x - 1| <= 2^-7 (the
    air's ``(1 + p)^(1/gamma)``, p ~ 1e-3): the binomial series sum_k binom(e, k) t^k, t = x - 1 (exact
    there), by Horner to k = 8 (the remainder is below binom(e, 9) 2^-63 < 1e-18; within ~1 ulp).
    Else, and for every non-finite input, libm's ``pow``.
    """
    kind = plan[0]
    if kind == 1.0:
        e = plan[1]
        k = int(abs(e))
        r = 1.0
        b = x
        while k:
            if k & 1:
                r *= b
            k >>= 1
            if k:
                b *= b
        if e >= 0.0:
            return r
        # 1/x^|e| only where x^|e| is a normal number: an overflowed (inf) or subnormal x^|e| would
        # give 0 or an inexact reciprocal where libm's pow gives the subnormal (or huge) result
        if 2.2250738585072014e-308 <= abs(r) < np.inf:
            return 1.0 / r
        return x ** e
    if kind == 2.0:
        t = x - 1.0
        if abs(t) <= POW_SERIES_REACH:
            s = plan[10]
            s = s * t + plan[9]
            s = s * t + plan[8]
            s = s * t + plan[7]
            s = s * t + plan[6]
            s = s * t + plan[5]
            s = s * t + plan[4]
            s = s * t + plan[3]
            return s * t + plan[2]
    return x ** plan[1]
