"""Exponential time differencing (ETDRK4) for the periodic problem.

The model is split, in Fourier space, into its exact linearisation about the
uniform basic state and the rest,

    d w^/dt = A(k) w^ + N^(w),    N(w) = rhs(u_0 + w) - A w,

with ``w = u - u_0`` the perturbation and ``A(k)`` the small ``nf x nf``
block of :func:`granpde.linear.matrix` (``discrete=True``: the symbol of the
grid's own operators).  The linear part is integrated exactly by the matrix
exponential and the phi-functions of ``A(k) dt``; ``N`` is explicit
(fourth-order Runge-Kutta stages of Cox & Matthews, in the form of Kassam &
Trefethen).

Why this split
--------------
The issue suggests treating only ``B(P_0) p_zz`` exactly and the rest of the
model explicitly.  ``A(k)`` contains that diffusion term *and* the other
linear parts: acoustics (compression and pressure gradient, frequency
``c_s k``, whose explicit limit dz/c_s is the next one after the diffusive
limit), advection and the closure terms (grain stress, wall stress, filters,
held flow rate).  Taking all of them into ``L`` costs nothing more (``L`` is
block diagonal in k, nf x nf per wavenumber, for every scheme: finite
differences on a periodic grid are circulant) and leaves ``N`` quadratic in
the perturbation, so the explicit part has no stiff linear component at all
and the step is set by the accuracy of the nonlinear terms alone.  A problem
with no nonlinear terms is integrated exactly (to round-off) at any step.

Notes
-----
ETDRK4 step, ``E = exp(L h)``, ``E2 = exp(L h/2)``, ``Q = h phi_1(L h/2)/2``::

    a = E2 w + Q N(w)
    b = E2 w + Q N(a)
    c = E2 a + Q (2 N(b) - N(w))
    w+ = E w + f1 N(w) + 2 f2 (N(a) + N(b)) + f3 N(c)

with ``f1 = h(phi_1 - 3 phi_2 + 4 phi_3)``, ``f2 = h(phi_2 - 2 phi_3)``,
``f3 = h(4 phi_3 - phi_2)`` of ``L h``.  The matrix functions of each block
are formed from its eigendecomposition, the scalar functions of each
eigenvalue by the contour integral of Kassam & Trefethen (the mean over M
points on a unit circle around it, which avoids the cancellation of the
explicit formulae near z = 0).  Blocks whose eigenvector matrix is
ill-conditioned (near-coincident eigenvalues) are done by the exponential of
the augmented block matrix instead (Al-Mohy & Higham's ``expm``), which
needs no eigenvectors.  Coefficients are computed once per (model, dt).

The hot loop is a numba function generated next to the model's kernel module
and cached on disk (like :mod:`granpde.solvers.fixed_step`; template ``granpde/templates/etdrk4.py``), so a repeated run does
not recompile; every step is checked for a non-finite or non-physical state
(:class:`granpde.solvers.checks.NonPhysicalState`).

References
----------
S. M. Cox and P. C. Matthews, "Exponential time differencing for stiff
systems", J. Comput. Phys. 176, 430-455 (2002).
A.-K. Kassam and L. N. Trefethen, "Fourth-order time-stepping for stiff
PDEs", SIAM J. Sci. Comput. 26, 1214-1233 (2005).
A. H. Al-Mohy and N. J. Higham, "A new scaling and squaring algorithm for
the matrix exponential", SIAM J. Matrix Anal. Appl. 31, 970-989 (2009).
"""

from __future__ import annotations

import numpy as np
from pde.solvers.base import SolverBase
from scipy.linalg import expm

from .. import linear, stencils
from ..kernels import load_companion
from . import control
from .checks import NonPhysicalState, describe_problem

__all__ = ["ETDRK4Solver", "compile_etd", "default_dt", "etd_coefficients", "etd_coefficients_expm"]

#: contour points per eigenvalue (Kassam & Trefethen use 32 or 64)
CONTOUR_POINTS = 64
#: eigenvector-matrix condition number above which a block uses expm instead
COND_LIMIT = 1e4


# ------------------------------------------------------------ coefficients
def _scalar_functions(z: np.ndarray, m: int = CONTOUR_POINTS) -> dict[str, np.ndarray]:
    """ETDRK4 scalar functions of z = lambda h (complex array), h factored out.

    Returns ``E = e^z, E2 = e^(z/2), Q = phi_1(z/2)/2, f1, f2, f3`` (all
    divided by h where the formula carries it), each by the mean over m
    points of the unit circle centred on z (exact for an entire function up
    to the trapezoid rule's geometric error).
    """
    r = np.exp(1j * np.pi * (np.arange(1, m + 1) - 0.5) / m * 2.0)
    zz = z[..., None] + r
    ez, ez2 = np.exp(zz), np.exp(zz / 2)
    out = {
        "E": np.exp(z),
        "E2": np.exp(z / 2),
        "Q": np.mean((ez2 - 1.0) / zz, axis=-1),
        "f1": np.mean((-4.0 - zz + ez * (4.0 - 3.0 * zz + zz**2)) / zz**3, axis=-1),
        "f2": np.mean((2.0 + zz + ez * (zz - 2.0)) / zz**3, axis=-1),
        "f3": np.mean((-4.0 - 3.0 * zz - zz**2 + ez * (4.0 - zz)) / zz**3, axis=-1),
    }
    return out


def _phi_expm(Lh: np.ndarray) -> tuple[np.ndarray, ...]:
    """exp(M), phi_1(M), phi_2(M), phi_3(M) of blocks M (n, nf, nf) by one
    exponential of the augmented matrix [[M, I, 0, 0], [0, 0, I, 0], [0, 0, 0, I], 0]."""
    n, nf, _ = Lh.shape
    big = np.zeros((n, 4 * nf, 4 * nf), dtype=complex)
    big[:, :nf, :nf] = Lh
    eye = np.eye(nf)
    for j in range(3):
        big[:, j * nf : (j + 1) * nf, (j + 1) * nf : (j + 2) * nf] = eye
    X = expm(big)
    return tuple(X[:, :nf, j * nf : (j + 1) * nf] for j in range(4))


def etd_coefficients_expm(A: np.ndarray, h: float) -> dict[str, np.ndarray]:
    """The ETDRK4 coefficient blocks by augmented-matrix exponentials only.

    Independent of the eigen/contour route of :func:`etd_coefficients`
    (used for ill-conditioned blocks and to check it).
    """
    Lh = A * h
    E, p1, p2, p3 = _phi_expm(Lh)
    E2, q1, _, _ = _phi_expm(Lh / 2)
    return {
        "E": E,
        "E2": E2,
        "Q": 0.5 * h * q1,
        "f1": h * (p1 - 3 * p2 + 4 * p3),
        "f2": h * (p2 - 2 * p3),
        "f3": h * (4 * p3 - p2),
    }


def etd_coefficients(A: np.ndarray, h: float) -> dict[str, np.ndarray]:
    """The ETDRK4 coefficient blocks of the linear operator.

    Parameters
    ----------
    A : complex ndarray, shape (nk, nf, nf)
        Linear operator per wavenumber, 1/s.
    h : float
        Time step, s.

    Returns
    -------
    dict of complex ndarray, each (nk, nf, nf)
        ``E, E2`` (1), ``Q, f1, f2, f3`` (s); see the module notes.
    """
    A = np.asarray(A, dtype=complex)
    lam, V = np.linalg.eig(A * h)
    with np.errstate(all="ignore"):
        cond = np.linalg.cond(V)
    good = np.isfinite(cond) & (cond < COND_LIMIT)
    out = {}
    Vg = V[good]
    Vinv = np.linalg.inv(Vg)
    fs = _scalar_functions(lam[good])
    for name, f in fs.items():
        blk = np.einsum("kij,kj,kjl->kil", Vg, f, Vinv)
        out[name] = np.empty_like(A)
        out[name][good] = blk if name in ("E", "E2") else h * blk
    if not good.all():
        rest = etd_coefficients_expm(A[~good], h)
        for name in out:
            out[name][~good] = rest[name]
    # a real block (k = 0, Nyquist) must give real coefficients
    real = np.all(np.abs(A.imag) == 0, axis=(1, 2))
    for name in out:
        out[name][real] = out[name][real].real
    return out


# ------------------------------------------------------------ hot loop


def compile_etd(model):
    """The cached ETD module of a model's kernel module (generated, numba ``cache=True``)."""
    return load_companion(model, "granpde_etd", "rhs, problem_code", "etdrk4")


def linear_operator(model) -> np.ndarray:
    """A(k) on the grid's rfft wavenumbers, shape (N//2 + 1, nf, nf), 1/s."""
    k = stencils.grid_wavenumbers(model.case.domain.points, model.dz)
    return linear.matrix(model, k, discrete=True)


def default_dt(model, case) -> float:
    """Default ETDRK4 step, s: the acoustic crossing time of one cell, dz/(|v_0| + c_s).

    The linear part is exact at any step; this default bounds the explicit
    nonlinear part conservatively (its own stiffness is that of the
    perturbation, far below the linear one).  Set ``solver.dt`` for speed.
    """
    return case.solver.dt_safety * 2.0 * case.dz / (abs(case.v0) + case.c_s)


class ETDRK4Solver(SolverBase):
    """Fourth-order exponential time differencing on the periodic grid.

    Parameters
    ----------
    pde : GranularFlowPDE
        The model (any ``numerics.scheme``; its linear part is taken from
        :func:`granpde.linear.matrix` with ``discrete=True``).

    Notes
    -----
    Fixed step; see the module docstring for the split and the scheme.
    """

    name = "etdrk4"

    def __init__(self, pde, **kwargs):
        super().__init__(pde, backend="numba")

    def coefficients(self, dt: float) -> dict:
        """Coefficient blocks for step dt, computed once per (model, dt)."""
        model = self.pde
        cache = model.__dict__.setdefault("_etd_cache", {})
        if "A" not in cache:
            cache["A"] = np.ascontiguousarray(linear_operator(model))
        key = float(dt)
        if key not in cache:
            coef = etd_coefficients(cache["A"], key)
            cache[key] = {name: np.ascontiguousarray(c) for name, c in coef.items()}
        return cache["A"], cache[key]

    def _setup(self, dt):
        """(dt, compiled module, A, coefficients, basic state) for a step dt (default: :func:`default_dt`)."""
        if dt is None:
            dt = default_dt(self.pde, self.pde.case)
        model = self.pde
        A, cf = self.coefficients(dt)
        u0 = np.ascontiguousarray(model.family.basic_state(model.case), dtype=float)
        return dt, compile_etd(model), A, cf, u0

    def warm_up(self, data, dt) -> None:
        """Coefficients for ``dt`` and the compiled loop (zero steps from ``data``)."""
        model = self.pde
        dt, mod, A, cf, u0 = self._setup(dt)
        u = np.ascontiguousarray(data, dtype=float)
        wh = mod.to_fourier(u, u0)
        mod.advance_etdrk4(wh, u, 0, cf["E"], cf["E2"], cf["Q"], cf["f1"], cf["f2"], cf["f3"], A, u0,
                           model.prm, model.mult, model.dz)

    def make_stepper(self, state, dt=None):
        model = self.pde
        dt, mod, A, cf, u0 = self._setup(dt)
        prm, mult, dz = model.prm, model.mult, model.dz
        self.info.update(dt=float(dt), steps=0, dt_adaptive=False, stochastic=False, method="etdrk4")

        def stepper(state, t_start, t_end):
            n = max(1, round((t_end - t_start) / dt))
            u = np.ascontiguousarray(state.data, dtype=float)
            wh = mod.to_fourier(u, u0)
            ctl = control.current()
            steps, left = 0, n
            # calls of bounded wall time (control.chunks); w^ is carried from
            # chunk to chunk, so the chunking does not change the result
            for k in ctl.chunks(n):
                wh, u, prev, done, code = mod.advance_etdrk4(
                    wh, u, k, cf["E"], cf["E2"], cf["Q"], cf["f1"], cf["f2"], cf["f3"], A, u0, prm, mult, dz
                )
                steps += done
                self.info["steps"] += done
                left -= k
                if code:
                    t_bad = t_start + (steps + 1) * dt
                    raise NonPhysicalState(describe_problem(model, u, code, t_bad), t_start + steps * dt, prev)
                if left:
                    ctl.poll(t_start + steps * dt)
            state.data[:] = u
            return t_start + n * dt

        return stepper
