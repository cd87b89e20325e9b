"""Open-tube diagnostics: mass budgets with the boundary fluxes, and the spatial growth of an inlet tone.

Pure functions of a run's Dataset (``domain.boundary = "open"``), used by the
tests, the documentation's commands and ``benchmarks/open_tube_tone.py``.
"""

from __future__ import annotations

import numpy as np

from .. import linear

__all__ = ["global_modes", "mass_budget", "steady_ode", "tone_growth", "tone_profile", "two_waves", "weight_share"]


def mass_budget(ds, case) -> dict:
    """Relative drift of the grain and air masses with the boundary fluxes counted.

    Grain: sum_j c_j dz + (out - in); air (as volume at P_0 per tube area):
    sum_j (1 - c_j)(1 + p_j)^(1/gamma) dz + (out - in); both over their
    initial value.

    Returns
    -------
    dict
        ``grain``, ``air``: max over the stored times of |M(t) - M(0)|/M(0);
        ``grain_through``: the grain volume that entered, over the initial
        content (how much the budget was exercised).
    """
    dz, g = case.dz, case.physics.gamma
    grain = ds.c.sum("z") * dz + ds.grain_out - ds.grain_in
    air = ((1 - ds.c) * (1 + ds.p) ** (1 / g)).sum("z") * dz + ds.air_out - ds.air_in
    g0, a0 = float(grain[0]), float(air[0])
    return {
        "grain": float(np.abs(grain - g0).max() / g0),
        "air": float(np.abs(air - a0).max() / a0),
        "grain_through": float(ds.grain_in[-1] - ds.grain_in[0]) / float(ds.c[0].sum() * dz),
    }


def tone_profile(ds, frequency: float, window: float, field: str = "c"):
    """Complex amplitude a(z) of the tone exp(-i omega t) in ``field`` over the last ``window`` seconds.

    Lock-in on a whole number of periods (the window is shortened to one),
    mean removed per z; the stored times must be uniform.

    Returns
    -------
    z : ndarray (m), a : complex ndarray, with field - mean ~ Re(a exp(-i omega t))
    """
    omega = 2.0 * np.pi * frequency
    t = ds.time.values
    period = 1.0 / frequency
    window = period * np.floor(window / period + 1e-9)
    sel = t >= t[-1] - window - 1e-9 * window
    tt = t[sel]
    x = ds[field].values[sel]
    x = x - x.mean(axis=0)
    w = np.full(tt.size, tt[1] - tt[0])  # trapezoid on a closed window of whole periods
    w[0] = w[-1] = 0.5 * (tt[1] - tt[0])
    a = 2.0 / window * (w[:, None] * x * np.exp(1j * omega * tt)[:, None]).sum(axis=0)
    return ds.z.values, a


def two_waves(z, a):
    """Fit a(z) = A exp(i k_1 z) + B exp(i k_2 z) on a uniform grid (Prony's method, least squares).

    a_{j+2} = alpha_1 a_{j+1} + alpha_0 a_j; the roots e of e^2 - alpha_1 e - alpha_0
    are exp(i k dz).  Returns the two k (1/m), their amplitudes and the relative
    residual of the fit.
    """
    rows = np.array([a[:-2], a[1:-1]]).T
    alpha = np.linalg.lstsq(rows, a[2:], rcond=None)[0]
    k = np.log(np.roots([1.0, -alpha[1], -alpha[0]]).astype(complex)) / (1j * (z[1] - z[0]))
    basis = np.exp(1j * np.outer(z - z[0], k))
    amp = np.linalg.lstsq(basis, a, rcond=None)[0]
    return k, amp, float(np.linalg.norm(basis @ amp - a) / np.linalg.norm(a))


def tone_growth(ds, case, frequency: float, window: float, z_range: tuple[float, float], field: str = "c",
                waves: int = 1) -> dict:
    """Measured spatial growth of an inlet tone against the complex-k theory.

    ``waves = 1``: fits log|a(z)| and arg a(z) linearly over ``z_range``:
    a ~ exp(i k z) gives -Im k (growth, 1/m) and Re k.  ``waves = 2``: fits
    a downstream and an upstream wave (:func:`two_waves`; for a tone whose
    branch the outlet reflects, e.g. the air's diffusion wave against
    P(L) = P_atm) and keeps the fitted k nearest the semi-discrete
    prediction.  Theory: the most amplified downstream root
    (:func:`granpde.linear.spatial_branches`), continuous and semi-discrete.

    Returns
    -------
    dict
        ``measured_growth``, ``measured_k`` (Re k), ``continuous`` and
        ``discrete`` (growth, k), ``rel_error_continuous``,
        ``rel_error_discrete``, ``fit_residual`` (rms of log|a| about the fit;
        with two waves the relative residual of the complex fit), and with
        two waves ``fitted_k`` (both roots).
    """
    z, a = tone_profile(ds, frequency, window, field)
    m = (z >= z_range[0]) & (z <= z_range[1])
    omega = 2.0 * np.pi * frequency
    theory = {}
    for name, discrete in (("continuous", False), ("discrete", True)):
        br = linear.spatial_branches(case, [omega], discrete=discrete)
        theory[name] = {"growth": float(br["spatial_growth"][0]), "k": complex(br["k_growing"][0])}
    out = {"omega": omega, "z_range": tuple(z_range), "field": field, "waves": waves}
    if waves == 2:
        k, _, resid = two_waves(z[m], a[m])
        best = complex(k[np.argmin(np.abs(k - theory["discrete"]["k"]))])
        slope, kr = -best.imag, best.real
        out["fitted_k"] = [complex(x) for x in k]
    elif waves == 1:
        logamp = np.log(np.abs(a[m]))
        phase = np.unwrap(np.angle(a[m]))
        slope, icpt = np.polyfit(z[m], logamp, 1)
        kr = np.polyfit(z[m], phase, 1)[0]
        resid = float(np.sqrt(np.mean((logamp - (slope * z[m] + icpt)) ** 2)))
    else:
        raise ValueError(f"tone_growth: waves is 1 or 2, got {waves}")
    out.update({"measured_growth": float(slope), "measured_k": float(kr), "fit_residual": resid})
    for name in ("continuous", "discrete"):
        out[name] = theory[name]
        out[f"rel_error_{name}"] = abs(slope - theory[name]["growth"]) / abs(theory[name]["growth"])
    return out


def global_modes(case, count: int = 4) -> np.ndarray:
    """The least stable eigenvalues (1/s) of the open tube's discrete Jacobian at the uniform state.

    Central differences of the compiled right-hand side (with its boundary
    ghosts) in each cell value, step 1e-6 of the field's scale; the extra
    columns (flux integrals, inlet clock) are left out.  A growing global
    mode (Re > 0) of a convectively unstable tube is a feedback through its
    two ends, not the local instability: it swamps an inlet tone.

    Returns
    -------
    ndarray (count,), complex, sorted by decreasing real part
    """
    from ..model import GranularFlowPDE

    model = GranularFlowPDE(case)
    u0 = model.uniform_state()
    n = model.n_cells
    nf = u0.shape[0]
    scale = np.abs(model.basic_state_scale())
    J = np.empty((nf * n, nf * n))
    for a in range(nf):
        h = 1e-6 * scale[a]
        for i in range(n):
            up, um = u0.copy(), u0.copy()
            up[a, i] += h
            um[a, i] -= h
            J[:, a * n + i] = ((model.rhs(up) - model.rhs(um))[:, :n] / (2.0 * h)).ravel()
    lam = np.linalg.eigvals(J)
    return lam[np.argsort(-lam.real)][:count]


def weight_share(ds, case, t_from: float | None = None) -> dict:
    """Mean pressure gradient and the share of the grains' weight carried by the air.

    Over the stored times from ``t_from`` (default: the second half of the
    run): the mean air-pressure gradient <dP/dz> = (P(L) - P_atm)/L (the
    inlet face is at P_atm), the column's weight per unit volume
    rho_s <c> g, and their ratio, the share of the weight the air carries
    (the force of the air on the grains, -dP/dz per unit volume, integrated
    over the tube).
    """
    t = ds.time.values
    t_from = t[0] + 0.5 * (t[-1] - t[0]) if t_from is None else t_from
    sel = ds.time >= t_from
    ph = case.physics
    grad = float(((ds.P_outlet.where(sel, drop=True) - ph.p_atm) / case.length).mean())
    c_mean = float(ds.c.where(sel, drop=True).mean())
    weight = ph.grain_density * c_mean * ph.gravity
    return {"mean_pressure_gradient": grad, "weight": weight, "air_share": grad / weight, "mean_c": c_mean}


def steady_ode(case, c_in: float):
    """The steady open tube with a constant inlet, as an ODE in z solved on its own (scipy ``solve_bvp``).

    Retyped from docs/plugs.md's equations, not from the kernels: with
    d/dt = 0, c v = q = c_in v_in and the air-mass flux m_a is constant, so
    p_z = ((1-c) v - m_a (1+p)^(-1/gamma)) c^2/(K_0 P_0 (1-c)^3) and the
    momentum equation is a second-order ODE for v.  Unknowns v, w = v_z, p
    and the parameter m_a; v(0) = v_in, p(0) = p(L) = 0 (atmospheric ends),
    and the grains' outflow condition (``outlet.grains``): ``free_exit``
    eta v_zz = Pi'(c) c_z at z = L (no contact-stress gradient),
    ``extrapolated`` v_zz(L) = 0, ``basic_stress`` Pi(c) - eta v_z = Pi(c_0), ``relaxed``
    l dS/dz = Pi(c_0) - S with S = Pi(c) - eta v_z (l = ``outlet.relaxation_length``).
    ``inlet.speed = feed``, gravity; without the compactness diffusivity and the dense-limit viscosity
    (``physics.grain_diffusivity[_number]``, ``dense_viscosity_exponent``: a case with either is refused;
    an open-tube case has no imposed air share of the weight, :class:`granpde.Case` refuses it).

    Returns
    -------
    (sol, q): scipy's solution (``sol.sol(z)`` -> v, w, p; ``sol.p[0]`` = m_a) and q, m/s
    """
    if case.inlet.speed != "feed":
        # the ODE imposes v(0) = W/(rho_s c_in A): the fed inlet, not the free one (v_z(0) = 0)
        raise ValueError(f"steady_ode: needs inlet.speed = \"feed\", got {case.inlet.speed!r}")
    # the ODE below carries the constant eta and the grain flux c v only
    ph = case.physics
    for key, value in (("grain_diffusivity", case.grain_diffusivity), ("dense_viscosity_exponent", ph.dense_viscosity_exponent)):
        if value != 0:
            raise ValueError(f"steady_ode: physics.{key} = {value:g} is not in its equations (0 only)")
    from scipy.integrate import solve_bvp

    area = np.pi * case.D**2 / 4
    v_in = ph.mass_flow_rate / (ph.grain_density * c_in * area)
    q = c_in * v_in
    g, P0, rho, eta, n = ph.gravity, ph.p_atm, ph.grain_density, case.eta, ph.wall_exponent
    c0, v0, b, kap, gam = ph.compactness, case.v0, case.b, ph.redirection, ph.gamma
    K0 = ph.grain_diameter**2 / (180 * ph.air_viscosity)
    Pi0, cm = ph.granular_pressure, ph.max_compactness

    def rhs(z, y, par):
        v, w, p = y
        c = q / v
        pz = ((1 - c) * v - par[0] * (1 + p) ** (-1 / gam)) * c**2 / (K0 * P0 * (1 - c) ** 3)
        cz = -q * w / v**2
        wz = rho * c / eta * (v * w - g + P0 * pz / (rho * c) + Pi0 * cm / (cm - c) ** 2 * cz / (rho * c)
                              + b * v * w / (kap * c) + g * (v / v0) ** 2 * (c / c0) ** n * c0 / c)
        return np.vstack([w, wz, pz])

    def bc(ya, yb, par):
        v_zz = rhs(case.length, yb[:, None], par)[1, 0]
        if case.outlet.grains == "free_exit":
            # no contact-stress gradient at z = L: eta v_zz - Pi'(c) c_z = 0, c_z = -q v_z/v^2
            c = q / yb[0]
            outlet = eta * v_zz + Pi0 * cm / (cm - c) ** 2 * q * yb[1] / yb[0] ** 2
        elif case.outlet.grains == "relaxed":
            # Robin: l dS/dz = Pi(c_0) - S at z = L, S = Pi(c) - eta v_z, dS/dz = Pi'(c) c_z - eta v_zz
            c = q / yb[0]
            s_z = -Pi0 * cm / (cm - c) ** 2 * q * yb[1] / yb[0] ** 2 - eta * v_zz
            s_b = Pi0 * c / (cm - c) - eta * yb[1]
            outlet = case.outlet.relaxation_length * s_z - (Pi0 * c0 / (cm - c0) - s_b)
        elif case.outlet.grains == "basic_stress":
            # the exit's contact stress is the basic state's: Pi(c) - eta v_z = Pi(c_0) at z = L
            c = q / yb[0]
            outlet = eta * yb[1] - Pi0 * (c / (cm - c) - c0 / (cm - c0))
        else:
            outlet = v_zz
        return np.array([ya[0] - v_in, ya[2], yb[2], outlet])

    z = np.linspace(0, case.length, 400)
    sol = solve_bvp(rhs, bc, z, np.vstack([v_in + 0 * z, 0 * z, 0 * z]), p=[(1 - c0) * v0], tol=1e-9, max_nodes=100000)
    if sol.status != 0:
        raise RuntimeError(f"steady_ode: solve_bvp failed ({sol.message})")
    return sol, q
