"""The open tube: inlet at z = 0, outlet at z = L, both at the air pressure the case sets.

``domain.boundary = "open"`` runs the same generated kernels as the periodic
domain on the cells padded with two ghost cells at each end
(:func:`pad_open`); the periodic stencils then see the boundary conditions
through the ghosts, and what they compute in the ghosts is discarded.

Boundary conditions (cell-centred grid, faces at z = 0 and z = L)
-----------------------------------------------------------------
inlet, z = 0 (the hopper):
    p = p_in = 0 (P_atm), c = c_in (1 + a s(tau)) -- Dirichlet, by odd
    reflection about the face (g_{-1} = 2 b - u_0, g_{-2} = 2 b - u_1), second
    order; v = v_in = W/(rho_s c_in A) the same way (``inlet.speed = feed``:
    the feeder imposes W) or v_z = 0 by even reflection (``free``, the default: the grains
    enter at the speed the column below takes them, so a plug arriving at the
    top throttles the feed).  ``s`` is the inlet signal: 0, a tone sin(2 pi f tau) or
    band-limited white noise sqrt(2/M) sum_m sin(2 pi m f_max tau / M + phi_m), times
    1 - exp(-(tau/T)^2) with T = ``inlet.ramp`` > 0 (a smooth switch-on).
outlet, z = L:
    c, v (``outlet.grains``): ``relaxed`` (default) is the free exit below with
    the outlet face's contact stress S = Pi(c) - eta v_z pulled towards the basic
    Pi(c_0) by the Robin condition l S_z = Pi(c_0) - S (l = ``outlet.relaxation_length``:
    the undisturbed column's stress is reached l below the exit), through the last
    cell's v ghost; as l -> infinity it is the free exit, as l -> 0 ``basic_stress``.
    ``free_exit`` puts no contact force
    on the last cell -- c even about its centre (g_N = u_{N-2}, g_{N+1} =
    u_{N-3}: no granular-pressure gradient there) and v linearly extrapolated
    (v_zz = 0: no viscous force) -- so the contact stress Pi(c) - eta v_z of
    the column passes through the exit unchanged, and the compactness on the
    outlet face is taken from the tube, 3/2 c_{N-1} - 1/2 c_{N-2}
    (:func:`outlet_faces`, second order).  ``extrapolated``: c and v linear
    (g_N = 2 u_{N-1} - u_{N-2}, g_{N+1} = 3 u_{N-1} - 2 u_{N-2}); with it a
    plug reaching the outlet pushes the last cell back through its own
    granular-pressure gradient and compacts there to c_max.  The compactness
    ghosts that are extrapolated (inlet; outlet with ``extrapolated``) are
    kept in [c_b/2, (c_b + c_max)/2], c_b the adjacent cell, so that none
    reaches close packing, where the granular pressure is singular.
    p: Dirichlet p = p_out: ``atmospheric`` (0), ``pressure_drop``
    (Delta P/P_0 imposed) or ``porous_plug``: P_b - P_atm = R u_a, u_a the
    air superficial velocity through the outlet face (Darcy through a plug of
    resistance R = mu_a l/K_plug, Pa s/m), solved for P_b in closed form.
diffusive grain flux -D_c c_z (``physics.grain_diffusivity[_number]`` > 0):
    the flux term ``closures.flux_grain_diffusion`` (in grain continuity and in
    the air's compression) reads the face gradients (u_{j+1} - u_j)/dz of the
    padded state, so at the end faces the compactness ghosts set it.
    Inlet: Dirichlet; the odd ghost 2 c_in - c_first (c_first the first cell's
    c, c_in with the signal) gives c_z(0) = (c_first - c_in)/(dz/2) (while the
    ghost limiter above is inactive).  So with ``inlet.speed = feed`` the grain
    inflow is not W but W - rho_s A D_c c_z(0) (A the tube's cross-section):
    the feed imposes the advective flux v_in c_f, c_f the upwind face value
    through the odd ghosts, which is c_in for a compactness linear over the
    first two cells (c_in + c_zz dz^2/8 for a quadratic; with a signal,
    rho_s A v_in c_in = W (1 + a s)), and the diffusive flux comes on top
    (measured on ``grain_flux_in``: tests/test_grain_diffusivity.py).  W only
    while c_z(0) = 0, as in the uniform state.
    Free and relaxed exits: no diffusive flux through the outlet face (c_z = 0
    there: Danckwerts' outflow condition, the grains leave by advection
    alone), set by :func:`outlet_gradients` on the face gradients after they
    are taken; the even ghosts alone would give the last interior face's
    gradient with the opposite sign, a flux carrying grains back into the tube.
    ``extrapolated`` and ``basic_stress``: the linear (limited) compactness
    ghosts give the one-sided c_z(L) = (c_{N-1} - c_{N-2})/dz, the last
    interior face's, so -D_c (c_{N-1} - c_{N-2})/dz leaves with the advective
    flux.  Both ends' diffusive fluxes are in the grain-flux integrals below.

The two columns after the N cells of the state are ODE unknowns, not cells
(:data:`N_EXTRA`): per row, [air in, clock tau, grain in] and [air out, 0,
grain out], the time integrals of the boundary fluxes (air as volume at
P_0, grain as solid volume, both per unit tube area).  With them the mass in
the tube plus the net outflow is a linear invariant of the semi-discrete
system, which Runge-Kutta and Rosenbrock steps keep to round-off.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import closures
from .closures import I_C, I_P, I_V

#: state columns after the cells: boundary-flux integrals and the inlet clock
N_EXTRA = 2
#: outlet pressure conditions
OUTLETS = ("atmospheric", "pressure_drop", "porous_plug")
#: grain conditions at the outlet (their index is the constant K_FREE_EXIT)
GRAINS = ("extrapolated", "free_exit", "basic_stress", "relaxed")
#: inlet signals
SIGNALS = ("none", "tone", "noise")

# indices of the boundary constants appended to the constants vector
_B = len(closures.CONSTANTS)
(K_CIN, K_VIN, K_PIN, K_OUTLET, K_POUT, K_ROUT, K_AMP, K_NMODES, K_VFREE, K_FREE_EXIT, K_RELAX, K_RAMP) = range(_B, _B + 12)
K_MODES = _B + 12  # then n_modes frequencies (rad/s) and n_modes phases


def constants(case) -> np.ndarray:
    """The boundary constants of an open case, to append to ``closures.constants``."""
    ob = case.outlet
    inl = case.inlet
    ph = case.physics
    c_in = inl.compactness if inl.compactness is not None else ph.compactness
    area = math.pi * case.D**2 / 4.0
    v_in = ph.mass_flow_rate / (ph.grain_density * c_in * area)
    if inl.perturbation == "tone":
        omegas = np.array([2.0 * math.pi * inl.frequency])
        phases = np.zeros(1)
        amp = inl.amplitude
    elif inl.perturbation == "noise":
        m = inl.noise_modes
        omegas = 2.0 * math.pi * inl.frequency * np.arange(1, m + 1) / m
        phases = np.random.default_rng(inl.noise_seed).uniform(0.0, 2.0 * math.pi, m)
        amp = inl.amplitude * math.sqrt(2.0 / m)
    else:
        omegas, phases, amp = np.zeros(0), np.zeros(0), 0.0
    mode = OUTLETS.index(ob.condition)
    p_out = ob.pressure_drop / ph.p_atm if ob.condition == "pressure_drop" else 0.0
    r_out = ob.resistance / ph.p_atm if ob.condition == "porous_plug" else 0.0
    head = [c_in, v_in, 0.0, float(mode), p_out, r_out, amp, float(omegas.size), float(inl.speed == "free"),
            float(GRAINS.index(ob.grains)), ob.relaxation_length, inl.ramp]
    return np.concatenate([np.array(head, dtype=float), omegas, phases])


@njit(cache=False)  # the indices depend on closures.CONSTANTS (another file): cached inside the kernels only
def inlet_signal(tau, prm):
    """Relative inlet signal s(tau) (dimensionless): amp sum over the inlet modes of sin(omega_m tau + phi_m),
    times the switch-on 1 - exp(-(tau/T)^2) when ``inlet.ramp`` = T > 0 (s).

    tau: the inlet clock, s; amp = ``prm[K_AMP]`` (``inlet.amplitude``, times (2/M)^(1/2) for noise);
    omega_m (rad/s) and phi_m (rad) from ``prm[K_MODES:]``.
    """
    m = int(prm[K_NMODES])
    s = 0.0
    for j in range(m):
        s += math.sin(prm[K_MODES + j] * tau + prm[K_MODES + m + j])
    if prm[K_RAMP] > 0.0:
        x = tau / prm[K_RAMP]
        s *= 1.0 - math.exp(-x * x)
    return prm[K_AMP] * s


@njit(cache=False)  # the indices depend on closures.CONSTANTS (another file): cached inside the kernels only
def outlet_pressure(u, n, prm, dz):
    """p at the outlet face z = L."""
    mode = int(prm[K_OUTLET])
    if mode == 0:
        return 0.0
    if mode == 1:
        return prm[K_POUT]
    # porous plug: p_b = r u_a, u_a = (1-c_b) v_b - kappa_b 2 (p_b - p_{N-1})/dz
    c_b = 1.5 * u[I_C, n - 1] - 0.5 * u[I_C, n - 2]
    v_b = 1.5 * u[I_V, n - 1] - 0.5 * u[I_V, n - 2]
    phi = 1.0 - c_b
    kap = prm[closures.K_K0] * prm[closures.K_P0] * phi * phi * phi / (c_b * c_b)
    r = prm[K_ROUT]
    return r * (phi * v_b + 2.0 * kap * u[I_P, n - 1] / dz) / (1.0 + 2.0 * r * kap / dz)


@njit(cache=False)  # the indices depend on closures.CONSTANTS (another file): cached inside the kernels only
def pad_open(u, prm, dz):
    """The cells of ``u`` (n_fields, N + N_EXTRA) with two ghost cells at each end: (n_fields, N + 4)."""
    nf = u.shape[0]
    n = u.shape[1] - 2
    w = np.empty((nf, n + 4))
    for r in range(nf):  # an element loop: a slice assignment compiles numba's shape-error path
        for j in range(n):
            w[r, j + 2] = u[r, j]
    tau = u[I_V, n]
    inlet = np.empty(nf)
    inlet[I_P] = prm[K_PIN]
    inlet[I_V] = prm[K_VIN]
    if nf > I_C:
        inlet[I_C] = prm[K_CIN] * (1.0 + inlet_signal(tau, prm))
    for r in range(nf):
        w[r, 1] = 2.0 * inlet[r] - u[r, 0]
        w[r, 0] = 2.0 * inlet[r] - u[r, 1]
        if r == I_V and prm[K_VFREE] > 0.0:
            w[r, 1] = u[r, 0]
            w[r, 0] = u[r, 1]
        w[r, n + 2] = 2.0 * u[r, n - 1] - u[r, n - 2]
        w[r, n + 3] = 3.0 * u[r, n - 1] - 2.0 * u[r, n - 2]
    free = prm[K_FREE_EXIT] == 1.0 or prm[K_FREE_EXIT] == 3.0
    if nf > I_C and free:
        # free exit: c even about the last cell's centre, so that the granular pressure puts
        # no force on the last cell (v_zz = 0 there already: no viscous force either)
        w[I_C, n + 2] = u[I_C, n - 2]
        w[I_C, n + 3] = u[I_C, n - 3]
    if nf > I_C:
        # the granular pressure Pi0 c/(c_max - c) is singular at c_max: an extrapolated ghost
        # must not reach it (a plug at an end would otherwise be pushed into the tube by a
        # ghost past close packing); inactive for moderate gradients, so the linear theory holds
        cmax = prm[closures.K_CMAX]
        for g, ref in ((0, u[I_C, 0]), (1, u[I_C, 0]), (n + 2, u[I_C, n - 1]), (n + 3, u[I_C, n - 1])):
            if g > 1 and free:
                continue  # the free exit's ghosts are cell values: no limit
            hi = 0.5 * (cmax + ref)
            if w[I_C, g] > hi:
                w[I_C, g] = hi
            elif w[I_C, g] < 0.5 * ref:
                w[I_C, g] = 0.5 * ref
    if nf > I_C and prm[K_FREE_EXIT] == 2.0:
        # basic stress: the contact stress Pi(c) - eta v_z on the outlet face is the basic
        # state's Pi(c_0) (the column continued below by the undisturbed one): v_z there from
        # the face compactness 3/2 c_{N-1} - 1/2 c_{N-2} (= the face value of the limited
        # linear c ghosts); a plug at the exit is pushed out, a bubble held back
        c_f = 1.5 * u[I_C, n - 1] - 0.5 * u[I_C, n - 2]
        if c_f > 0.5 * (prm[closures.K_CMAX] + u[I_C, n - 1]):
            c_f = 0.5 * (prm[closures.K_CMAX] + u[I_C, n - 1])
        v_z = (closures.granular_stress(c_f, prm) - closures.granular_stress(prm[closures.K_C0], prm)) / prm[closures.K_ETA]
        w[I_V, n + 2] = u[I_V, n - 1] + dz * v_z
        w[I_V, n + 3] = u[I_V, n - 1] + 2.0 * dz * v_z
    if nf > I_C and prm[K_FREE_EXIT] == 3.0:
        # relaxed: the free exit's ghosts, and the outlet face's contact stress sigma_b pulled
        # towards the basic Pi(c_0) by the Robin condition ell S_z = Pi(c_0) - S at z = L (the
        # undisturbed column's stress reached ell below the exit): with S_z ~ (sigma_b - S_in)/dz,
        # S_in the stress on the last interior face, sigma_b = S_in + alpha (Pi(c_0) - S_in),
        # alpha = dz/(ell + dz); the last cell then feels the force (S_in - sigma_b)/dz through
        # its v ghost (v_zz), on top of the free exit's zero
        c_in = 0.5 * (u[I_C, n - 1] + u[I_C, n - 2])
        s_in = closures.granular_stress(c_in, prm) - prm[closures.K_ETA] * (u[I_V, n - 1] - u[I_V, n - 2]) / dz
        alpha = dz / (prm[K_RELAX] + dz)
        push = alpha * (s_in - closures.granular_stress(prm[closures.K_C0], prm)) * dz / prm[closures.K_ETA]
        w[I_V, n + 2] += push
        w[I_V, n + 3] += 2.0 * push
    pb = outlet_pressure(u, n, prm, dz)
    w[I_P, n + 2] = 2.0 * pb - u[I_P, n - 1]
    w[I_P, n + 3] = 2.0 * pb - u[I_P, n - 2]
    return w


@njit(cache=False)  # the indices depend on closures.CONSTANTS (another file): cached inside the kernels only
def outlet_faces(uf, w, prm, rows):
    """Free exit: the upwinded rows' values on the outlet face from the cells only.

    ``uf`` holds the face values of the padded state ``w``; the outlet face
    is padded face n + 1.  Its grains come from the tube, so with v >= 0 the
    face value is the linear extrapolation 3/2 u_{N-1} - 1/2 u_{N-2} (second
    order, clipped to [0, 2 u_{N-1}] as in the interior) instead of the
    reconstruction through the reflected ghost (first order).
    """
    if prm[K_FREE_EXIT] != 1.0 and prm[K_FREE_EXIT] != 3.0:
        return
    n = w.shape[1] - 4
    j = n + 1
    if uf[I_V, j] < 0.0:
        return
    for r in rows:
        last = w[r, n + 1]
        f = 1.5 * last - 0.5 * w[r, n]
        if f < 0.0:
            f = 0.0
        elif f > 2.0 * last:
            f = 2.0 * last
        uf[r, j] = f


@njit(cache=False)  # the indices depend on closures.CONSTANTS (another file): cached inside the kernels only
def outlet_gradients(gf, prm):
    """Free and relaxed exits: no diffusive grain flux through the outlet face (c_z = 0 there).

    ``gf`` holds the face gradients of the padded state (N + 4 columns; the outlet face is padded face
    N + 1).  The free exit's compactness ghosts are even about the last cell's centre, which would put
    c_z = (c_{N-2} - c_{N-1})/dz, minus the last interior face's, on the outlet face: a diffusive flux of
    the wrong sign, carrying grains into the tube behind a plug leaving it.  The grains leave by
    advection alone (Danckwerts' outflow condition).  Called only for families with
    ``closures.flux_grain_diffusion``; the other exits' ghosts are extrapolated, their gradient one-sided.
    """
    if prm[K_FREE_EXIT] != 1.0 and prm[K_FREE_EXIT] != 3.0:
        return
    gf[I_C, gf.shape[1] - 3] = 0.0


def conserved_fluxes(family) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Names of the face fluxes of air mass and of grain volume among a family's flux terms.

    Air mass (per rho_a(P_0)): the terms on p weighted by
    ``weight_air_mass`` (p_t = -w div F_a); grain volume: the unweighted
    term on c (c_t = -div F_c).
    """
    air = tuple(t.flux.__name__ for t in family.flux_terms
                if t.field == I_P and t.weight is closures.weight_air_mass)
    grain = tuple(t.flux.__name__ for t in family.flux_terms if t.field == I_C and t.weight is None)
    return air, grain
