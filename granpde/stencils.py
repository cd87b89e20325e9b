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

SCHEMES = ("upwind1", "upwind2", "centred", "spectral")
ORDER = {"upwind1": 1, "upwind2": 2, "centred": 2, "spectral": np.inf}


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
def spectral_d1(u, dz):
    n = u.size
    uh = np.fft.rfft(u)
    k = 2.0 * np.pi * np.arange(uh.size) / (n * dz)
    if n % 2 == 0:
        k[-1] = 0.0  # the Nyquist mode has no well-defined odd derivative
    return np.fft.irfft(1j * k * uh, n)


@njit(cache=True)
def spectral_d2(u, dz):
    n = u.size
    uh = np.fft.rfft(u)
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


def symbol(op: str, scheme: str, k, dz: float | None, upwind_sign: float = 1.0):
    """Fourier symbol of a derivative, or the exact one for ``dz=None``.

    Parameters
    ----------
    op : {"d1", "du", "d2"}
        Centred first derivative, advective (upwinded) first derivative,
        second derivative.
    scheme : str
        One of :data:`SCHEMES`.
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
