"""The seed paper's linear theory, as printed, and its corrected elimination.

This module retypes the coefficients of Franklin & Zambrano (2015), section 3,
on purpose: it is the paper's theory, kept next to granpde's own linear module
(:mod:`granpde.linear`, which differentiates the running closures) so that the
tests can show where the two agree and where the paper is misprinted.  Nothing
in the simulator uses it.

Notation (the paper's)::

    B_1 = gamma P_0 (1-c)^2 d^2 / (180 mu_a c^2)                    m^2/s
    B_3 = (rho_s/kappa) b exp(-a k)                                  kg/m^3
    B_5 = (2 rho_s mu_s / D) b exp(-a k)                             kg/(m^3 s) per (m/s)

Its normal-mode determinant, with -i omega in the (1,1) entry (physics note,
fact 6), divided by rho_s c, is the quadratic in omega::

    (-i omega + i v_0 k + B_1 k^2)(-i omega + i (v_0 + beta) k + delta) + c_s^2 k^2 = 0,
    beta = B_3 v_0/(rho_s c),  delta = B_5 v_0/(rho_s c),  c_s^2 = gamma P_0/((1-c) rho_s c).

Its real and imaginary parts are the paper's two real equations (its A_1..A_8);
eliminating omega_r gives a quartic in omega_i.  ``printed_quartic`` returns
the paper's C_1..C_5 as printed, ``correct_quartic`` the elimination done
right: they differ in C_3 by 2 A_2 A_3 (1 - k^2) = 2 B_1 B_5 rho_s c v_0 (1 - k^2)
and in C_4 by A_7 A_1 A_2 (k^4 - k^3), both dimensionally inconsistent.

Sign and coefficient conventions follow the case (``closure.wall_stress_sign``,
``closure.coefficients``): the *effective* B_5 entering the formulas is
``s * chi2 * B_5`` with ``s = +1`` (resistive, the sign printed in the paper's
linear equation) or ``-1`` (published: the sign its Fig. 3 corresponds to) and
``chi2 = 1`` (published coefficients) or ``2`` (the exact linearisation of its
wall closure, physics note fact 2).

References
----------
E. M. Franklin and C. A. Zambrano, "Gravitational flow of fine grains in
vertical pipes: linear stability analysis", J. Braz. Soc. Mech. Sci. Eng. 37,
1507-1513 (2015), eqs. 8-17 and Fig. 3.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "A_coefficients",
    "correct_quartic",
    "cutoff_k",
    "effective_B",
    "hurwitz_bilharz",
    "kD",
    "k_from_kD",
    "printed_B",
    "printed_quartic",
    "quadratic_roots",
    "quartic_real_roots",
    "t_d",
]


# ------------------------------------------------------------ normalisations
def t_d(case) -> float:
    """The paper's time scale t_d = 18 mu_a/(g d rho_s), s (Stokes fall over one diameter)."""
    return case.t_d


def kD(case, k):
    """Wavenumber k (1/m) normalised by the tube diameter: kD (1)."""
    return np.asarray(k, dtype=float) * case.D


def k_from_kD(case, kd):
    """Wavenumber k (1/m) from kD (1)."""
    return np.asarray(kd, dtype=float) / case.D


# -------------------------------------------------------------- coefficients
def printed_B(case, k=0.0):
    """The paper's printed B_1, B_3(k), B_5(k) (its eqs. 10-12).

    Parameters
    ----------
    case : granpde.Case
    k : array_like
        Wavenumbers, 1/m (enter through exp(-a k) only).

    Returns
    -------
    B1 : float, m^2/s
    B3, B5 : ndarray like ``k``, kg/m^3 and kg/(m^3 s) (per m/s)
    """
    ph = case.physics
    e = np.exp(-ph.plug_length_a * np.abs(np.asarray(k, dtype=float)))
    B3 = ph.grain_density / ph.redirection * case.b * e
    B5 = 2.0 * ph.grain_density * case.mu_s / case.D * case.b * e
    return case.B1, B3, B5


def effective_B(case, k=0.0):
    """B_1, B_3, B_5 with the case's sign and coefficient convention.

    ``B_5 -> s chi2 B_5``: ``s = -1`` for ``wall_stress_sign = "published"``,
    ``chi2 = 2`` for ``coefficients = "exact"`` (see module notes).  B_3 and
    B_5 are evaluated with exp(-a|k|), the ``spectral`` plug-length factor; a
    ``fixed`` factor is the same formula at k = 2 pi/plug_wavelength.
    """
    cl = case.closure
    if cl.plug_length == "fixed":
        k = 2.0 * np.pi / case.plug_wavelength + 0.0 * np.asarray(k, dtype=float)
    B1, B3, B5 = printed_B(case, k)
    s = 1.0 if cl.wall_stress_sign == "resistive" else -1.0
    chi2 = 2.0 if cl.coefficients == "exact" else 1.0
    if not cl.filter_grain_stress:
        B3 = printed_B(case, 0.0)[1] + 0.0 * B3
    if not cl.filter_wall_stress:
        B5 = printed_B(case, 0.0)[2] + 0.0 * B5
    return B1, B3, s * chi2 * B5


def _basic(case):
    ph = case.physics
    rho_c = ph.grain_density * ph.compactness
    gp = ph.gamma * ph.p_atm / (1.0 - ph.compactness)  # gamma P_0/(1-c), Pa
    return rho_c, case.v0, gp


def A_coefficients(case, k=0.0, B=None) -> dict:
    """The paper's A_1..A_9 (its eq. 15 and the A_9 of eq. 17).

    Parameters
    ----------
    case : granpde.Case
    k : array_like
        Wavenumbers, 1/m (through B_3(k), B_5(k)).
    B : tuple, optional
        (B_1, B_3, B_5) to use; default :func:`effective_B`.
    """
    B1, B3, B5 = effective_B(case, k) if B is None else B
    rc, v0, gp = _basic(case)
    return {
        "A1": B3 * v0 + 2.0 * rc * v0,
        "A2": rc * B1 + 0.0 * B3,
        "A3": B5 * v0,
        "A4": 2.0 * rc + 0.0 * B3,
        "A5": B5 * v0**2,
        "A6": rc * v0 * B1 + B3 * B1 * v0,
        "A7": B3 * v0 / rc + 2.0 * v0,
        "A8": -(v0**2) - B3 * v0**2 / rc + v0 * B5 * B1 / rc + gp / rc,
        "A9": B5 * v0 / rc,
        "B1": B1 + 0.0 * B3,
    }


def printed_quartic(case, k, B=None) -> np.ndarray:
    """The paper's quartic C_1 w^4 + ... + C_5 = 0 for w = omega_i, as printed (its eq. 17).

    Parameters
    ----------
    k : array_like
        Wavenumbers, 1/m.

    Returns
    -------
    ndarray, shape (5, len(k))
        C_1..C_5 (highest power first).
    """
    k = np.atleast_1d(np.asarray(k, dtype=float))
    a = A_coefficients(case, k, B)
    A1, A2, A3, A4, A5, A6, A7, A8, A9, B1 = (a[n] for n in ("A1", "A2", "A3", "A4", "A5", "A6", "A7", "A8", "A9", "B1"))
    C1 = A4**2 + 0.0 * k
    C2 = (2 * A2 * A4 + A4**2 * B1) * k**2 + 2 * A3 * A4 + A4**2 * A9
    C3 = (
        (A2**2 + 2 * A2 * A4 * B1) * k**4
        + (-(A1**2) + A7 * A1 * A4 + 2 * A3 * A4 * B1 + 2 * A2 * A4 * A9 + A4**2 * A8) * k**2
        + 2 * A2 * A3 + A3**2 + 2 * A3 * A4 * A9
    )
    C4 = (
        A2**2 * B1 * k**6
        + (-2 * A1 * A6 + A7 * A6 * A4 + 2 * A2 * A3 * B1 + A2**2 * A9 + 2 * A8 * A2 * A4) * k**4
        + A7 * A1 * A2 * k**3
        + (-2 * A1 * A5 + A7 * A1 * A3 + A7 * A5 * A4 + A3**2 * B1 + 2 * A2 * A3 * A9 + 2 * A8 * A3 * A4) * k**2
        + A3**2 * A9
    )
    C5 = (
        (-(A6**2) + A7 * A6 * A2 + A2**2 * A8) * k**6
        + (-2 * A5 * A6 + A7 * A5 * A2 + A7 * A6 * A3 + 2 * A2 * A3 * A8) * k**4
        + (-(A5**2) + A7 * A5 * A3 + A3**2 * A8) * k**2
    )
    return np.array([C1, C2, C3, C4, C5])


def correct_quartic(case, k, B=None) -> np.ndarray:
    """The quartic for omega_i obtained by eliminating omega_r correctly.

    Notes
    -----
    With w = omega_i, the paper's imaginary equation gives
    omega_r = N/Q, N = A_1 k w + A_6 k^3 + A_5 k, Q = A_4 w + A_2 k^2 + A_3;
    the real one times Q^2 is ``E Q^2 + A_7 k N Q - N^2 = 0`` with
    E = w^2 + (A_9 + B_1 k^2) w + A_8 k^2.  Expanded, this differs from the
    printed C_3 by -2 A_2 A_3 (1 - k^2) and from the printed C_4 by
    A_7 A_1 A_2 (k^4 - k^3); C_1, C_2, C_5 agree.

    Returns
    -------
    ndarray, shape (5, len(k))
    """
    k = np.atleast_1d(np.asarray(k, dtype=float))
    a = A_coefficients(case, k, B)
    A1, A2, A3, A4, A5, A6, A7, A8, A9, B1 = (a[n] for n in ("A1", "A2", "A3", "A4", "A5", "A6", "A7", "A8", "A9", "B1"))
    C = printed_quartic(case, k, B)
    C[2] = C[2] + 2 * A2 * A3 * k**2 - 2 * A2 * A3
    C[3] = C[3] + A7 * A1 * A2 * (k**4 - k**3)
    return C


def quartic_real_roots(C, tol: float = 1e-7) -> np.ndarray:
    """Real roots of quartics, one per column of ``C``, descending, NaN-padded.

    Parameters
    ----------
    C : ndarray, shape (5, nk)
    tol : float
        A root is real when |Im| <= tol * max(1, |root|) (the paper kept
        "only the results for which omega_i is real").

    Returns
    -------
    ndarray, shape (4, nk), 1/s
    """
    C = np.asarray(C, dtype=float)
    out = np.full((4, C.shape[1]), np.nan)
    for j in range(C.shape[1]):
        r = np.roots(C[:, j])
        r = np.sort(r[np.abs(r.imag) <= tol * np.maximum(1.0, np.abs(r))].real)[::-1]
        out[: r.size, j] = r
    return out


def quadratic_roots(case, k, B=None) -> np.ndarray:
    """Both roots omega of the paper's 2x2 determinant (with -i omega), sorted by omega_i descending.

    Returns
    -------
    ndarray, shape (2, len(k)), complex, rad/s
    """
    k = np.atleast_1d(np.asarray(k, dtype=float))
    B1, B3, B5 = effective_B(case, k) if B is None else B
    rc, v0, gp = _basic(case)
    beta, delta, cs2 = B3 * v0 / rc, B5 * v0 / rc, gp / rc
    # x = -i omega:  (x + i v0 k + B1 k^2)(x + i (v0 + beta) k + delta) + cs2 k^2 = 0
    p = 1j * v0 * k + B1 * k**2
    q = 1j * (v0 + beta) * k + delta
    b, c = p + q, p * q + cs2 * k**2
    disc = np.sqrt(b * b - 4 * c + 0j)
    x = np.array([(-b + disc) / 2, (-b - disc) / 2])
    omega = 1j * x
    order = np.argsort(-omega.imag, axis=0, kind="stable")
    return np.take_along_axis(omega, order, axis=0)


# ---------------------------------------------------------------- stability
def hurwitz_bilharz(case, k, B=None):
    """Hurwitz-Bilharz determinants of the moving-frame quadratic.

    In the frame moving with v_0, q = -i omega + i v_0 k solves
    q^2 + a_1 q + a_0 = 0 with a_1 = nu k^2 + delta + i beta k,
    a_0 = nu k^2 delta + c_s^2 k^2 + i nu beta k^3 (nu = B_1).  Both roots
    have Re q < 0 (both branches decay) iff

        Delta_1 = Re a_1 > 0   and
        Delta_2 = Re(a_1)^2 Re(a_0) + Re(a_1) Im(a_1) Im(a_0) - Im(a_0)^2
                = (nu k^2 + delta)^2 k^2 (nu delta + c_s^2) + nu beta^2 delta k^4 > 0.

    Returns
    -------
    Delta_1 : ndarray, 1/s
    Delta_2 : ndarray, 1/s^4
    """
    k = np.atleast_1d(np.asarray(k, dtype=float))
    B1, B3, B5 = effective_B(case, k) if B is None else B
    rc, v0, gp = _basic(case)
    nu, beta, delta, cs2 = B1, B3 * v0 / rc, B5 * v0 / rc, gp / rc
    d1 = nu * k**2 + delta
    d2 = d1**2 * k**2 * (nu * delta + cs2) + nu * beta**2 * delta * k**4
    return d1, d2


def cutoff_k(case) -> np.ndarray:
    """Wavenumbers (1/m) where a branch crosses omega_i = 0, from Delta_2 = 0.

    For k > 0, Delta_2/k^2 is a quadratic in K = k^2 (constant B_3, B_5:
    ``a = 0`` or a ``fixed`` plug length)::

        (nu delta + c_s^2)(nu K + delta)^2 + nu beta^2 delta K = 0.

    Its positive roots K give the cut-offs k = sqrt(K); none for the
    resistive sign (all terms positive).

    Raises
    ------
    ValueError
        For a ``spectral`` plug-length factor with a > 0 (B_3, B_5 then vary
        with k and the cut-offs are not roots of this quadratic).
    """
    if case.closure.plug_length == "spectral" and case.physics.plug_length_a > 0:
        raise ValueError("cutoff_k: B_3, B_5 depend on k (spectral plug length, a > 0); use granpde.linear.unstable_band")
    B1, B3, B5 = effective_B(case, 0.0)
    rc, v0, gp = _basic(case)
    nu, beta, delta, cs2 = B1, float(B3) * v0 / rc, float(B5) * v0 / rc, gp / rc
    g = nu * delta + cs2
    roots = np.roots([g * nu**2, 2 * g * nu * delta + nu * beta**2 * delta, g * delta**2])
    K = np.sort(roots[(np.abs(roots.imag) <= 1e-12 * np.abs(roots)) & (roots.real > 0)].real)
    return np.sqrt(K)
