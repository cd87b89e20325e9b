"""The physics: every term of the model, stated once.

Each term is a :class:`Term`: a numba kernel giving its pointwise contribution
to the time derivative of one field, from the state ``u`` (rows ``p, v[, c]``),
its centred first derivatives ``d1``, its advective (upwinded) first
derivatives ``du`` and its second derivatives ``d2``, all of shape
``(n_fields, N)``, and the constants ``prm`` (:data:`CONSTANTS`).  The
simulator (:mod:`granpde.model`) sums the kernels on the grid; the linear
module (:mod:`granpde.linear`) differentiates the very same kernels (complex
step on their Python source) and replaces the derivative arrays by their
Fourier symbols.  Nothing of the physics is written twice.

State variables
---------------
p = P/P_0 - 1   relative air-pressure perturbation (1); working with p rather
                than P keeps the 1-1000 Pa perturbations above round-off.
v               grain speed, m/s, z pointing down (grains fall with v > 0).
c               compactness (1), a field only in the plug-train family.

Paper model (Franklin & Zambrano 2015, eqs. 1, 3, 6, 7), frozen c = c_0::

    P_t = -v P_z - gamma P/(1-c) v_z + B(P) P_zz,
          B(P) = gamma P (1-c)^2 d^2 / (180 mu_a c^2)
    rho_s c (v_t + v v_z) = F - P_z - d(sigma_zz)/dz - (2/R) sigma_zr
    d(sigma_zz)/dz = (rho_s/kappa) b E[v v_z]
    sigma_zr = s chi (1/2) rho_s mu_s b E[v^2]

``s = +1`` (``resistive``) or ``-1`` (``published``); ``chi = 1`` (``exact``)
or ``1/2`` (``published``: its linearisation is the printed B_5 v_0 v~);
``E`` is the plug-length factor exp(-a k), a constant (``fixed``) or the
Fourier multiplier exp(-a|k|) (``spectral``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .parameters import MODEL_FIELDS

# ------------------------------------------------------------- state layout
I_P, I_V, I_C = 0, 1, 2  # rows of p = P/P_0 - 1, v and c in the state array

# --------------------------------------------------------------- constants
#: Names of the entries of the constants vector ``prm`` handed to kernels.
CONSTANTS = (
    "P0",  # basic pressure, Pa
    "rho_s",  # grain density, kg/m^3
    "c0",  # basic compactness
    "gamma",  # ratio of specific heats
    "B1",  # Darcy diffusivity at P0, c0, m^2/s
    "kappa",  # redirection coefficient
    "b",  # capillary factor
    "mu_s",  # friction coefficient
    "R",  # tube radius, m
    "g",  # gravity, m/s^2
    "v0",  # basic grain speed, m/s
    "wall",  # s * chi: sign and coefficient convention of the wall stress
    "E_gs",  # constant plug-length factor on the grain stress (1 when spectral)
    "E_ws",  # constant plug-length factor on the wall stress (1 when spectral)
    "force",  # body force per unit grain mass, m/s^2 (balanced mode)
    "n_wall",  # plug-train wall exponent
    "Pi0",  # plug-train granular-pressure scale, Pa
    "c_max",  # random close packing
    "eta",  # grain viscosity, Pa s
    "K0",  # Darcy permeability scale d^2/(180 mu_a), m^2/(Pa s)
    "G_air",  # plug train: mean air-pressure gradient over P_0, 1/m (phi rho_s c_0 g/P_0)
    "wall_share",  # plug train: share 1 - phi of the basic weight carried by the wall
    "eta_beta",  # plug train: exponent beta of the dense-limit viscosity eta(c) (physics.dense_viscosity_exponent)
    "D_c",  # plug train: compactness diffusivity, m^2/s (physics.grain_diffusivity)
)
(
    K_P0, K_RHO, K_C0, K_GAMMA, K_B1, K_KAPPA, K_B, K_MU, K_R, K_G, K_V0,
    K_WALL, K_EGS, K_EWS, K_FORCE, K_NWALL, K_PI0, K_CMAX, K_ETA, K_K0,
    K_GAIR, K_WSHARE, K_ETAB, K_DC,
) = range(len(CONSTANTS))


def constants(case) -> np.ndarray:
    """The constants vector ``prm`` of a case (``force`` is set by the model)."""
    ph, cl = case.physics, case.closure
    sign = 1.0 if cl.wall_stress_sign == "resistive" else -1.0
    chi = 1.0 if cl.coefficients == "exact" else 0.5
    e_fixed = math.exp(-ph.plug_length_a * 2.0 * math.pi / case.plug_wavelength)
    fixed = cl.plug_length == "fixed"
    values = {
        "P0": ph.p_atm,
        "rho_s": ph.grain_density,
        "c0": ph.compactness,
        "gamma": ph.gamma,
        "B1": case.B1,
        "kappa": ph.redirection,
        "b": case.b,
        "mu_s": case.mu_s,
        "R": case.R,
        "g": ph.gravity,
        "v0": case.v0,
        "wall": sign * chi,
        "E_gs": e_fixed if (fixed and cl.filter_grain_stress) else 1.0,
        "E_ws": e_fixed if (fixed and cl.filter_wall_stress) else 1.0,
        "force": 0.0,
        "n_wall": ph.wall_exponent,
        "Pi0": ph.granular_pressure,
        "c_max": ph.max_compactness,
        "eta": case.eta,  # physics.viscosity_law (Case.eta)
        "K0": ph.grain_diameter**2 / (180.0 * ph.air_viscosity),
        "G_air": case.air_weight_share * ph.grain_density * ph.compactness * ph.gravity / ph.p_atm,  # Case.air_weight_share
        "wall_share": 1.0 - case.air_weight_share,
        "eta_beta": ph.dense_viscosity_exponent,
        "D_c": case.grain_diffusivity,  # physics.grain_diffusivity[_number] (Case.grain_diffusivity)
    }
    return np.array([values[name] for name in CONSTANTS], dtype=float)


# ------------------------------------------------------------------- terms
@dataclass(frozen=True)
class Term:
    """One additive term of one field's time derivative.

    Parameters
    ----------
    name : str
        The ``[terms]`` switch that turns it on.
    field : int
        Row of the field whose time derivative it contributes to.
    kernel : numba dispatcher
        ``kernel(u, d1, du, d2, prm) -> (N,)``; written with array
        arithmetic only, so that its ``py_func`` also runs on complex input
        (the linear module's complex-step derivative).
    needs : tuple of (str, int)
        Derivative arrays read by the kernel: ``("d1" | "du" | "d2", row)``.
    filtered : bool
        Whether the plug-length factor E[.] applies to the kernel's output.
    weight : numba dispatcher, optional
        ``weight(u, prm) -> (N,)`` multiplying E[kernel] after filtering
        (a local factor outside the filter, e.g. 1/(rho_s c)).
    """

    name: str
    field: int
    kernel: Callable
    needs: tuple[tuple[str, int], ...] = ()
    filtered: bool = False
    weight: Callable | None = None


@dataclass(frozen=True)
class FluxTerm:
    """A conservative (flux-form) term: ``-weight(u) * div F``.

    The model evaluates the face state (``uf``: face values, face-averaged, or
    upwind-reconstructed for the family's ``upwind_faces`` rows; ``gf``: face
    gradients) on every face j + 1/2, the flux ``F = flux(uf, gf, prm)`` there,
    and adds ``-weight(u, prm) * (F_{j+1/2} - F_{j-1/2})/dz`` to the field.
    With no weight the field's sum over the cells changes only by round-off.

    Parameters
    ----------
    name : str
        Name of the term (the ``[terms]`` switch, where one exists).
    field : int
        Row of the field whose time derivative it contributes to.
    flux : numba dispatcher
        ``flux(uf, gf, prm) -> (N,)``, array arithmetic only (its ``py_func``
        is differentiated by complex step).
    weight : numba dispatcher, optional
        ``weight(u, prm) -> (N,)`` local factor on the cell.
    """

    name: str
    field: int
    flux: Callable
    weight: Callable | None = None
    #: the face state the flux is evaluated on: ``"reconstructed"`` (the family's: ``upwind_faces`` rows
    #: upwind-reconstructed, the others averaged), ``"average"`` (every row averaged onto the face,
    #: (u_j + u_{j+1})/2), or ``"cells"`` (the flux evaluated on the cells and averaged onto the face,
    #: F_{j+1/2} = (F(u_j) + F(u_{j+1}))/2, so that its difference is the centred difference of F at the
    #: cells; such a flux must not read ``gf``)
    faces: str = "reconstructed"

    def __post_init__(self):
        if self.faces not in FACE_STATES:
            raise ValueError(f"FluxTerm.faces: one of {FACE_STATES}, got {self.faces!r}")


#: the face states of :class:`FluxTerm` (``FluxTerm.faces``)
FACE_STATES = ("reconstructed", "average", "cells")


# --- air pressure -----------------------------------------------------------
@njit(cache=True)
def pressure_advection(u, d1, du, d2, prm):
    """-v p_z (upwinded)."""
    return -u[I_V] * du[I_P]


@njit(cache=True)
def compression_frozen(u, d1, du, d2, prm):
    """-gamma (1+p)/(1-c_0) v_z."""
    return -prm[K_GAMMA] * (1.0 + u[I_P]) / (1.0 - prm[K_C0]) * d1[I_V]


@njit(cache=True)
def diffusion_nonlinear(u, d1, du, d2, prm):
    """B(P) p_zz with B(P) = B_1 P/P_0 = B_1 (1+p)."""
    return prm[K_B1] * (1.0 + u[I_P]) * d2[I_P]


@njit(cache=True)
def diffusion_linear(u, d1, du, d2, prm):
    """B_1 p_zz (B frozen at P_0)."""
    return prm[K_B1] * d2[I_P]


# --- grain momentum (frozen c) ----------------------------------------------
@njit(cache=True)
def pressure_gradient_frozen(u, d1, du, d2, prm):
    """-P_z/(rho_s c_0) = -P_0 p_z/(rho_s c_0)."""
    return -prm[K_P0] / (prm[K_RHO] * prm[K_C0]) * d1[I_P]


@njit(cache=True)
def grain_advection(u, d1, du, d2, prm):
    """-v v_z (upwinded)."""
    return -u[I_V] * du[I_V]


@njit(cache=True)
def grain_stress_frozen(u, d1, du, d2, prm):
    """-(1/(rho_s c_0)) (rho_s/kappa) b E[v v_z]: advective, so upwinded."""
    return -prm[K_B] * prm[K_EGS] / (prm[K_KAPPA] * prm[K_C0]) * (u[I_V] * du[I_V])


@njit(cache=True)
def wall_stress_frozen(u, d1, du, d2, prm):
    """-(1/(rho_s c_0)) (2/R) s chi (1/2) rho_s mu_s b E[v^2]."""
    return -prm[K_WALL] * prm[K_MU] * prm[K_B] * prm[K_EWS] / (prm[K_R] * prm[K_C0]) * (u[I_V] * u[I_V])


# ----------------------------------------------------------------- forcing
@njit(cache=True)
def _add_to_row(out, row, f):
    """out[row, :] += f for a scalar f, as a loop: numba compiles, for a slice
    assignment from an array (out[row] += f is out[row] = out[row] + f), an
    error path that formats shapes, seconds of every cold first run."""
    for i in range(out.shape[1]):
        out[row, i] += f


@njit(cache=True)
def force_constant(u, out, prm):
    """Balanced: F/(rho_s c_0) = constant (the basic state's negative term sum)."""
    _add_to_row(out, I_V, prm[K_FORCE])


@njit(cache=True)
def force_gravity(u, out, prm):
    """Gravity: F/(rho_s c_0) = g."""
    _add_to_row(out, I_V, prm[K_G])


# The means below are sums in element loops, the same sequential sum as numba's np.mean (so the
# same numbers) without its generic implementation and the array temporaries of a product's mean.
@njit(cache=True)
def force_flow_rate(u, out, prm):
    """Constant flow rate: F(t) chosen so that d<v>/dt = 0 (frozen c: <v> = v_0)."""
    n = out.shape[1]
    s = 0.0
    for j in range(n):
        s += out[I_V, j]
    _add_to_row(out, I_V, -(s / n))


@njit(cache=True)
def force_flow_rate_gradient(u, f, prm):
    """Gradient of F = -<f_v> with respect to the tendency f and the state u.

    Returns ``(a, b)``, each shape (n_fields, N): ``dF/df`` and ``dF/du`` at
    fixed f, so that the Jacobian row of F is ``a . J_f + b`` (J_f the
    Jacobian of the unforced right-hand side).
    """
    nf, n = u.shape
    a = np.zeros((nf, n))
    a[I_V] = -1.0 / n
    return a, np.zeros((nf, n))


# ---------------------------------------------------------------- families
@dataclass
class Family:
    """A closure family: its fields, basic state, terms and forcings.

    A family lists the terms a case switches on; :mod:`granpde.model` and
    :mod:`granpde.linear` work from this list alone, so a new closure is a
    new family and touches neither the solvers nor the linear module.
    """

    name: str
    fields: tuple[str, ...]
    terms: list[Term] = field(default_factory=list)
    forcing: Callable | None = None
    #: forcing that removes the mean of the v tendency (acts on k = 0 only)
    holds_mean: bool = False
    #: ``(a, b) = gradient(u, f, prm)`` of a state-dependent forcing F(u, f)
    #: (f: the unforced tendency): dF/df and dF/du, for Jacobians; None when
    #: F is constant
    forcing_gradient: Callable | None = None
    #: conservative terms (:class:`FluxTerm`), after the pointwise ones
    flux_terms: list = field(default_factory=list)
    #: rows whose face values are upwind-reconstructed (others face-averaged)
    upwind_faces: tuple[int, ...] = ()

    def basic_state(self, case) -> np.ndarray:
        """Uniform basic state, one value per field (p = 0, v = v_0, c = c_0)."""
        values = {"p": 0.0, "v": case.v0, "c": case.physics.compactness}
        return np.array([values[f] for f in self.fields])


FORCINGS = {"balanced": force_constant, "gravity": force_gravity, "flow_rate": force_flow_rate}


def paper_family(case) -> Family:
    """The frozen-compactness model of the paper, with the case's switches."""
    t, cl = case.terms, case.closure
    spectral = cl.plug_length == "spectral"
    catalogue = [
        Term("pressure_advection", I_P, pressure_advection, (("du", I_P),)),
        Term("compression", I_P, compression_frozen, (("d1", I_V),)),
        Term(
            "pressure_diffusion",
            I_P,
            diffusion_nonlinear if t.nonlinear_diffusion else diffusion_linear,
            (("d2", I_P),),
        ),
        Term("pressure_gradient", I_V, pressure_gradient_frozen, (("d1", I_P),)),
        Term("grain_advection", I_V, grain_advection, (("du", I_V),)),
        Term(
            "grain_stress",
            I_V,
            grain_stress_frozen,
            (("du", I_V),),
            filtered=spectral and cl.filter_grain_stress,
        ),
        Term(
            "wall_stress",
            I_V,
            wall_stress_frozen,
            (),
            filtered=spectral and cl.filter_wall_stress,
        ),
    ]
    terms = [term for term in catalogue if getattr(t, term.name)]
    mode = case.forcing.mode
    held = mode == "flow_rate"
    return Family(
        "paper", MODEL_FIELDS["paper"], terms, FORCINGS[mode], holds_mean=held,
        forcing_gradient=force_flow_rate_gradient if held else None,
    )


FAMILIES: dict[str, Callable] = {"paper": paper_family}


def family(case) -> Family:
    """The closure family selected by ``closure.model``."""
    try:
        make = FAMILIES[case.closure.model]
    except KeyError:
        raise NotImplementedError(f"closure.model = {case.closure.model!r} is not implemented yet") from None
    return make(case)


# =========================================================== plug-train family
# Variable compactness: c is a field.  Grains: c_t + (c v)_z = 0 in flux form.
# Air: the air mass per unit tube volume m = (1-c) rho_a, rho_a/rho_a0 =
# (1+p)^(1/gamma) (isentropic), is conserved with the flux
#     F_a = rho_a [(1-c) v - (K(c)/mu_a) P_z],   K(c) = (1-c)^3 d^2/(180 c^2),
# so that p_t = -gamma (1+p)/(1-c) [div F_a / rho_a + div F_c]; for constant c
# this is the paper's eq. (1) with B = gamma P K(c)/((1-c) mu_a).
# Grain momentum (divided by rho_s c):
#     v_t = -v v_z + F - P_z/(rho_s c) - Pi'(c) c_z/(rho_s c)
#           - (b/(kappa c)) E[v v_z] - E[tau_w]/(rho_s c) + eta v_zz/(rho_s c),
#     tau_w = rho_s c_0 g (v|v|/v_0^2)(c/c_0)^n,   Pi = Pi_0 c/(c_max - c);
# with physics.dense_viscosity_exponent = beta > 0 the viscous term is (eta(c) v_z)_z/(rho_s c),
#     eta(c) = eta ((c_max - c_0)/(c_max - c))^beta  (eta(c_0) = eta: the linear theory is unchanged).
# with physics.grain_diffusivity D_c > 0 the grain volume flux is c v - D_c c_z (in grain continuity and
# in the air's compression F_c): c_t + (c v - D_c c_z)_z = 0.
@njit(cache=True)
def flux_grain(uf, gf, prm):
    """Grain volume flux c v on the faces, m/s."""
    return uf[I_C] * uf[I_V]


@njit(cache=True)
def flux_grain_diffusion(uf, gf, prm):
    """Diffusive grain volume flux -D_c c_z on the faces, m/s (``physics.grain_diffusivity``).

    A grain-scale regularisation of the plug fronts: without it nothing in the closure sets a front
    width, and the fronts are as sharp as the grid allows.  It is part of the grain volume flux, so it
    also enters the air's compression (the grains it moves displace air) and the conserved budgets.
    """
    return -prm[K_DC] * gf[I_C]


@njit(cache=True)
def flux_air_advective(uf, gf, prm):
    """Air mass flux carried with the grain velocity, (rho_a/rho_a0)(1-c) v."""
    return (1.0 + uf[I_P]) ** (1.0 / prm[K_GAMMA]) * (1.0 - uf[I_C]) * uf[I_V]


@njit(cache=True)
def flux_air_darcy(uf, gf, prm):
    """Darcy air flux relative to the grains, -(rho_a/rho_a0) (K(c)/mu_a) P_0 p_z."""
    phi = 1.0 - uf[I_C]
    return -((1.0 + uf[I_P]) ** (1.0 / prm[K_GAMMA])) * prm[K_K0] * prm[K_P0] * phi * phi * phi / (uf[I_C] * uf[I_C]) * gf[I_P]


@njit(cache=True)
def weight_air_mass(u, prm):
    """gamma (1+p)/((1-c) rho_a/rho_a0) = gamma (1+p)^(1-1/gamma)/(1-c)."""
    return prm[K_GAMMA] * (1.0 + u[I_P]) ** (1.0 - 1.0 / prm[K_GAMMA]) / (1.0 - u[I_C])


@njit(cache=True)
def weight_air_compression(u, prm):
    """gamma (1+p)/(1-c): the grain-volume change compresses the air."""
    return prm[K_GAMMA] * (1.0 + u[I_P]) / (1.0 - u[I_C])


@njit(cache=True)
def weight_inverse_c(u, prm):
    """c_0/c: a stress on the grain column per unit grain mass, outside E[.]."""
    return prm[K_C0] / u[I_C]


@njit(cache=True)
def pressure_gradient_variable(u, d1, du, d2, prm):
    """-P_z/(rho_s c) = -P_0 p_z/(rho_s c)."""
    return -prm[K_P0] / (prm[K_RHO] * u[I_C]) * d1[I_P]


@njit(cache=True)
def granular_stress(c, prm):
    """Pi(c) = Pi_0 c/(c_max - c), Pa: the contact pressure of the grains."""
    return prm[K_PI0] * c / (prm[K_CMAX] - c)


@njit(cache=True)
def granular_pressure(u, d1, du, d2, prm):
    """-Pi'(c) c_z/(rho_s c), Pi = Pi_0 c/(c_max - c), Pi' = Pi_0 c_max/(c_max - c)^2."""
    gap = prm[K_CMAX] - u[I_C]
    return -prm[K_PI0] * prm[K_CMAX] / (gap * gap) * d1[I_C] / (prm[K_RHO] * u[I_C])


@njit(cache=True)
def flux_contact(uf, gf, prm):
    """Pi(c) = Pi_0 c/(c_max - c) on the faces, Pa (:func:`granular_stress`): the contact pressure as a
    flux of grain momentum, -(Pi_{j+1/2} - Pi_{j-1/2})/(dz rho_s c_j) (``numerics.contact_pressure``
    = faces or cells: conservative, where ``granular_pressure`` is its chain rule at the cell)."""
    return prm[K_PI0] * uf[I_C] / (prm[K_CMAX] - uf[I_C])


@njit(cache=True)
def weight_inverse_density(u, prm):
    """1/(rho_s c): a stress gradient per unit grain mass."""
    return 1.0 / (prm[K_RHO] * u[I_C])


@njit(cache=True)
def grain_stress_variable(u, d1, du, d2, prm):
    """-(b/(kappa c_0)) E[v v_z] (times the weight c_0/c): advective, upwinded."""
    return -prm[K_B] * prm[K_EGS] / (prm[K_KAPPA] * prm[K_C0]) * (u[I_V] * du[I_V])


@njit(cache=True)
def wall_stress_compaction(u, d1, du, d2, prm):
    """-g E[(v|v|/v_0^2)(c/c_0)^n] (times c_0/c): tau_w/(rho_s c) resisting the motion.

    ``v*sqrt(v*v)`` is v|v| for real v and has the right complex-step
    derivative (2|v| dv) for the linear module.
    """
    v0 = prm[K_V0]
    return -prm[K_G] * prm[K_EWS] * (u[I_V] * np.sqrt(u[I_V] * u[I_V]) / (v0 * v0)) * (u[I_C] / prm[K_C0]) ** prm[K_NWALL]


@njit(cache=True)
def grain_viscosity(u, d1, du, d2, prm):
    """eta v_zz/(rho_s c): grain viscosity, the short-wave cut-off."""
    return prm[K_ETA] / (prm[K_RHO] * u[I_C]) * d2[I_V]


@njit(cache=True)
def grain_viscosity_dense(u, d1, du, d2, prm):
    """(eta(c) v_z)_z/(rho_s c) = eta(c) (v_zz + beta c_z v_z/(c_max - c))/(rho_s c),
    eta(c) = eta ((c_max - c_0)/(c_max - c))^beta: a viscosity that diverges at random close
    packing, as the effective viscosity of dense suspensions (Krieger & Dougherty 1959) and of
    dense granular flows (Boyer, Guazzelli & Pouliquen 2011, eta ~ (c_max - c)^-2) do.  Normalised
    at c_0, so the uniform state's linear theory is the constant-eta one (its v_z = 0)."""
    gap = prm[K_CMAX] - u[I_C]
    # |gap| (as sqrt(gap^2), differentiable for the linear module) keeps the power real past c_max, a
    # state the solvers refuse anyway but which the sparsity probe (granpde.solvers.sparsity) visits
    eta_c = prm[K_ETA] * ((prm[K_CMAX] - prm[K_C0]) / np.sqrt(gap * gap)) ** prm[K_ETAB]
    return eta_c / (prm[K_RHO] * u[I_C]) * (d2[I_V] + prm[K_ETAB] * d1[I_C] * d1[I_V] / gap)


# --- basic state with a mean air-pressure gradient (physics.air_weight_share = phi > 0)
# P = P_0 (1 + p + G z) with G = phi rho_s c_0 g/P_0: the mean gradient carries the share phi
# of the grains' weight, the wall stress the rest (tau_w scaled by 1 - phi).  Only P_z enters
# the grain force and the Darcy flux; rho_a keeps its local (1 + p) (a scene much shorter than
# P_0/(G P_0)).  With phi = 0 the kernels above are used unchanged.
@njit(cache=True)
def pressure_gradient_mean(u, d1, du, d2, prm):
    """-P_z/(rho_s c) = -P_0 (p_z + G)/(rho_s c)."""
    return -prm[K_P0] / (prm[K_RHO] * u[I_C]) * (d1[I_P] + prm[K_GAIR])


@njit(cache=True)
def flux_air_darcy_mean(uf, gf, prm):
    """Darcy air flux with the mean gradient, -(rho_a/rho_a0) (K(c)/mu_a) P_0 (p_z + G)."""
    phi = 1.0 - uf[I_C]
    return -((1.0 + uf[I_P]) ** (1.0 / prm[K_GAMMA])) * prm[K_K0] * prm[K_P0] * phi * phi * phi / (uf[I_C] * uf[I_C]) * (gf[I_P] + prm[K_GAIR])


@njit(cache=True)
def wall_stress_share(u, d1, du, d2, prm):
    """-(1 - phi) g E[(v|v|/v_0^2)(c/c_0)^n] (times c_0/c): the wall's share of the weight."""
    v0 = prm[K_V0]
    return -prm[K_WSHARE] * prm[K_G] * prm[K_EWS] * (u[I_V] * np.sqrt(u[I_V] * u[I_V]) / (v0 * v0)) * (u[I_C] / prm[K_C0]) ** prm[K_NWALL]


@njit(cache=True)
def force_grain_flux(u, out, prm):
    """Held grain flux: a uniform F(t) with d<c v>/dt = 0 (applied after c_t is known).

    d<cv>/dt = <c_t v> + <c (v_t + F)> = 0 gives F = -(<c_t v> + <c v_t>)/<c>.
    """
    n = u.shape[1]
    s_ct_v = s_c_vt = s_c = 0.0
    for j in range(n):
        s_ct_v += out[I_C, j] * u[I_V, j]
        s_c_vt += u[I_C, j] * out[I_V, j]
        s_c += u[I_C, j]
    f = -(s_ct_v / n + s_c_vt / n) / (s_c / n)
    _add_to_row(out, I_V, f)


@njit(cache=True)
def force_grain_flux_gradient(u, f, prm):
    """Gradient of F = -(<f_c v> + <c f_v>)/<c> (``force_grain_flux``).

    Returns ``(a, b)`` = (dF/df, dF/du at fixed f), each (n_fields, N)::

        dF/df_c = -v/(N <c>),  dF/df_v = -c/(N <c>),
        dF/dv = -f_c/(N <c>),  dF/dc = -(f_v + F)/(N <c>).
    """
    nf, n = u.shape
    s_c = s_fc_v = s_c_fv = 0.0
    for j in range(n):
        s_c += u[I_C, j]
        s_fc_v += f[I_C, j] * u[I_V, j]
        s_c_fv += u[I_C, j] * f[I_V, j]
    m = s_c / n
    force = -(s_fc_v / n + s_c_fv / n) / m
    a = np.zeros((nf, n))
    b = np.zeros((nf, n))
    d = n * m
    for j in range(n):
        a[I_C, j] = -u[I_V, j] / d
        a[I_V, j] = -u[I_C, j] / d
        b[I_V, j] = -f[I_C, j] / d
        b[I_C, j] = -(f[I_V, j] + force) / d
    return a, b


def plug_train_family(case) -> Family:
    """The variable-compactness plug-train closure (fields p, v, c).

    Notes
    -----
    Grain and air masses are conserved in flux form (finite volumes, the
    compactness reconstructed upwind, :func:`granpde.stencils.face_upwind3`);
    the momentum terms are pointwise.  ``forcing.mode = "flow_rate"`` holds
    the mean grain flux <c v> = c_0 v_0 (the mass flow rate W);
    ``"gravity"`` is F = g; ``"balanced"`` the constant force of the basic
    state (here also g: the wall stress balances gravity at (c_0, v_0)).
    The ``[terms]`` switches ``compression``, ``pressure_diffusion``,
    ``pressure_gradient``, ``grain_advection``, ``grain_stress``,
    ``wall_stress`` apply; grain continuity, the granular pressure and the
    grain viscosity are always on (set Pi_0 or eta to zero to remove them).
    ``physics.air_weight_share`` = phi > 0 selects the basic state in which a
    mean air-pressure gradient P_0 G = phi rho_s c_0 g carries the share phi
    of the weight (``pressure_gradient_mean``, ``flux_air_darcy_mean``,
    ``wall_stress_share``); phi = 0 (default) keeps the kernels without it.
    """
    t, cl, ph = case.terms, case.closure, case.physics
    spectral = cl.plug_length == "spectral"
    shared = case.air_weight_share > 0
    catalogue = [
        Term("pressure_gradient", I_V, pressure_gradient_mean if shared else pressure_gradient_variable, (("d1", I_P),)),
        Term("grain_advection", I_V, grain_advection, (("du", I_V),)),
        Term(
            "grain_stress",
            I_V,
            grain_stress_variable,
            (("du", I_V),),
            filtered=spectral and cl.filter_grain_stress,
            weight=weight_inverse_c,
        ),
        Term(
            "wall_stress",
            I_V,
            wall_stress_share if shared else wall_stress_compaction,
            (),
            filtered=spectral and cl.filter_wall_stress,
            weight=weight_inverse_c,
        ),
    ]
    terms = [term for term in catalogue if getattr(t, term.name)]
    contact = case.numerics.contact_pressure
    if ph.granular_pressure > 0 and contact == "chain":
        terms.append(Term("granular_pressure", I_V, granular_pressure, (("d1", I_C),)))
    if case.eta > 0 and ph.dense_viscosity_exponent > 0:
        terms.append(Term("grain_viscosity", I_V, grain_viscosity_dense, (("d1", I_C), ("d1", I_V), ("d2", I_V))))
    elif case.eta > 0:
        terms.append(Term("grain_viscosity", I_V, grain_viscosity, (("d2", I_V),)))
    flux = []
    diffusive = case.grain_diffusivity > 0
    if t.compression:
        flux.append(FluxTerm("compression", I_P, flux_air_advective, weight_air_mass))
        flux.append(FluxTerm("compression", I_P, flux_grain, weight_air_compression))
        if diffusive:
            flux.append(FluxTerm("compression", I_P, flux_grain_diffusion, weight_air_compression))
    if t.pressure_diffusion:
        flux.append(FluxTerm("pressure_diffusion", I_P, flux_air_darcy_mean if shared else flux_air_darcy, weight_air_mass))
    flux.append(FluxTerm("grain_continuity", I_C, flux_grain, None))
    if diffusive:
        flux.append(FluxTerm("grain_diffusion", I_C, flux_grain_diffusion, None))
    if ph.granular_pressure > 0 and contact != "chain":
        # conservative and centred: Pi of the face-averaged c (faces), or Pi at the cells averaged (cells)
        faces = {"faces": "average", "cells": "cells"}[contact]
        flux.append(FluxTerm("granular_pressure", I_V, flux_contact, weight_inverse_density, faces=faces))
    mode = case.forcing.mode
    forcing = force_grain_flux if mode == "flow_rate" else FORCINGS[mode]
    return Family(
        "plug_train",
        MODEL_FIELDS["plug_train"],
        terms,
        forcing,
        holds_mean=mode == "flow_rate",
        forcing_gradient=force_grain_flux_gradient if mode == "flow_rate" else None,
        flux_terms=flux,
        upwind_faces=(I_C,),
    )


FAMILIES["plug_train"] = plug_train_family
