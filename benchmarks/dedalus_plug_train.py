"""The plug-train family (variable c, held grain flux) in Dedalus 3: the outside peer.

Run by ``benchmarks/dedalus_plug.py`` with the Dedalus virtualenv's Python
(``benchmarks/setup_dedalus.sh``)::

    DEDALUS_PYTHON benchmarks/dedalus_plug_train.py SPEC.json OUT.npz

``SPEC.json`` holds the constants (from granpde's ``prm``), the grid, the
initial state on granpde's cell centres, the step, the number of steps and
the time stepper (``RK443``, ``SBDF2``, ...).

Equations
---------
The continuous equations of ``plug_train_family`` (granpde/closures.py,
docs/plugs.md), fields p = P/P_0 - 1, v = v_0 + w, c = c_0 + s::

    p_t = -gamma (1+p)/((1-c) r) [r (1-c) v - r K0 P0 (1-c)^3/c^2 p_z]_z - gamma (1+p)/(1-c) (c v)_z,
          r = (1+p)^(1/gamma)                  (air mass in flux form: advection, Darcy flux, grain volume)
    c_t = -(c v)_z
    v_t = -v v_z - (b E_gs/kappa) v v_z / c - g E_ws (v|v|/v_0^2)(c/c_0)^n (c_0/c)
          - P_0 p_z/(rho_s c) - Pi_0 c_max/(c_max - c)^2 c_z/(rho_s c) + eta v_zz/(rho_s c) + F(t)
    <c v> = <c v>(t = 0)                       (held grain flux, F(t) its Lagrange multiplier)

Split
-----
Everything linear about the uniform basic state (p, v, c) = (0, v_0, c_0)
is on the implicit left-hand side, the rest (full expression minus its
linearisation) explicit on the right::

    dt(p) + v0 p_z + g' w_z - B1 p_zz                               = N_p
    dt(s) + c0 w_z + v0 s_z                                         = -(s w)_z
    dt(w) + A p_z + alpha v0 w_z + Wv w + Wc s + G s_z - nu w_zz - F' = N_w
    c0 integ(w) + v0 integ(s)                                       = Q - integ(s w)

with g' = gamma/(1-c0), B1 = gamma K0 P0 (1-c0)^2/c0^2 (the s-terms of the
air equation cancel in the linearisation), A = P0/(rho_s c0),
alpha = 1 + b E_gs/(kappa c0), Wv = 2 g E_ws/v0, Wc = (n-1) g E_ws/c0,
G = Pi_0 c_max/((c_max-c0)^2 rho_s c0), nu = eta/(rho_s c0),
F' = F - g E_ws (the force beyond the basic state's, which balances the
wall stress) and Q = L (<c v>(0) - c0 v0).  The held flux is the
algebraic k = 0 constraint on the mean of w (the grain mean integ(s) is
constant: every c tendency is a derivative); F' is the constant
(basis-free) field that it determines, as the Lagrange multiplier of
``dedalus_growth.py``.  ``<c v>`` is held at its initial value rather than at
c0 v0 because granpde's F(t) holds d<c v>/dt = 0 from whatever the state
carries.  Granpde's force is the same multiplier written as
F = -(<c_t v> + <c v_t>)/<c>.

RealFourier basis, 3/2 dealiasing (``spec["dealias"]``), grid points shifted
by dz/2 onto granpde's cell centres.  ``spec["constraint"] = "linearised"``
(diagnostic only, not the scene's equations) holds c0 <w> + v0 <s> instead
of <c v>: it checks that the explicit part of the constraint does not cause
RK443's order reduction on this scene (it does not).

Failure detection: every ``check_every`` steps the grid state is checked
(finite, 0 < c < c_max on the output grid); the first failure stops the run
and is recorded (step, time, where and what), with a short history of the
state's extremes and of the energy fraction in the top third of the
spectrum of c.
"""

import json
import sys
import time

import numpy as np


def main(spec_path, out_path):
    spec = json.loads(open(spec_path).read())
    t0 = time.perf_counter()
    import dedalus.public as d3

    t_import = time.perf_counter() - t0
    k = spec["constants"]
    N, L = spec["N"], spec["L"]
    dz = L / N
    coords = d3.CartesianCoordinates("z")
    dist = d3.Distributor(coords, dtype=np.float64)
    zb = d3.RealFourier(coords["z"], size=N, bounds=(0.5 * dz, L + 0.5 * dz), dealias=spec.get("dealias", 1.5))
    p = dist.Field(name="p", bases=zb)
    w = dist.Field(name="w", bases=zb)
    s = dist.Field(name="s", bases=zb)
    F = dist.Field(name="F")
    dzop = lambda a: d3.Differentiate(a, coords["z"])  # noqa: E731

    P0, rho, c0, gam, v0 = k["P0"], k["rho_s"], k["c0"], k["gamma"], k["v0"]
    K0, g, n, Pi0, cmax, eta = k["K0"], k["g"], k["n_wall"], k["Pi0"], k["c_max"], k["eta"]
    Egs, Ews, b, kap = k["E_gs"], k["E_ws"], k["b"], k["kappa"]
    phi0 = 1.0 - c0
    coef = dict(
        gp=gam / phi0,
        B1=gam * K0 * P0 * phi0**2 / c0**2,
        A=P0 / (rho * c0),
        alpha=1.0 + b * Egs / (kap * c0),
        Wv=2.0 * g * Ews / v0,
        Wc=(n - 1.0) * g * Ews / c0,
        G=Pi0 * cmax / ((cmax - c0) ** 2 * rho * c0),
        nu=eta / (rho * c0),
    )

    ns = {"p": p, "w": w, "s": s, "F": F, "dz": dzop, "integ": d3.integ, "absolute": np.abs,
          "v0": v0, "c0": c0, "gam": gam, "K0": K0, "P0": P0, "rho": rho, "g": g, "n": n, "Pi0": Pi0,
          "cmax": cmax, "eta": eta, "Egs": Egs, "Ews": Ews, "b": b, "kap": kap, **coef}
    problem = d3.IVP([p, w, s, F], namespace=ns)
    # the full right-hand sides (F excluded, the basic force g Ews added);
    # shared sub-expressions (one operator object each: Dedalus evaluates it once per stage)
    ns["v"] = v = v0 + w
    ns["c"] = c = c0 + s
    ns["phi"] = 1.0 - c
    ns["ic"] = c ** (-1)
    ns["iphi"] = ns["phi"] ** (-1)
    ns["r"] = (1.0 + p) ** (1.0 / gam)
    ns["pz"], ns["wz"], ns["sz"] = dzop(p), dzop(w), dzop(s)
    full_p = ("- gam*(1+p)**(1-1/gam)*iphi*dz(r*phi*v - r*K0*P0*phi**3*ic**2*pz)"
              " - gam*(1+p)*iphi*dz(c*v)")
    full_v = ("- v*wz - (b*Egs/kap)*v*wz*ic - g*Ews*(v*absolute(v)/v0**2)*(c/c0)**n*c0*ic + g*Ews"
              " - (P0/rho)*pz*ic - (Pi0*cmax/rho)*(cmax-c)**(-2)*sz*ic + (eta/rho)*dz(wz)*ic")
    lin_p = "v0*dz(p) + gp*dz(w) - B1*dz(dz(p))"
    lin_v = "A*dz(p) + alpha*v0*dz(w) + Wv*w + Wc*s + G*dz(s) - nu*dz(dz(w))"
    p["g"] = np.asarray(spec["p0"])
    w["g"] = np.asarray(spec["w0"])
    s["g"] = np.asarray(spec["s0"])
    # the held flux: <c v> at t = 0 (computed on the dealiased grid: exact for the product)
    Q = float(np.array(d3.integ(c * v).evaluate()["g"]).ravel()[0]) - c0 * v0 * L
    problem.add_equation(f"dt(p) + {lin_p} = {full_p} + {lin_p}")
    problem.add_equation(f"dt(w) + {lin_v} - F = {full_v} + {lin_v}")
    problem.add_equation("dt(s) + c0*dz(w) + v0*dz(s) = -dz(s*w)")
    if spec.get("constraint") == "linearised":  # diagnostic only: holds c0 <w> + v0 <s>, not <c v>
        problem.add_equation(f"c0*integ(w) + v0*integ(s) = {Q!r}")
    else:
        problem.add_equation(f"c0*integ(w) + v0*integ(s) = {Q!r} - integ(s*w)")

    stepper = getattr(d3, spec["timestepper"])
    solver = problem.build_solver(stepper)
    solver.stop_iteration = np.inf
    dt, steps = spec["dt"], spec["steps"]
    check_every = max(1, int(spec.get("check_every", max(1, steps // 50))))
    hist = []
    failure = None

    def grid_state():
        out = []
        for f in (p, w, s):
            f.change_scales(1)
            out.append(np.array(f["g"]))
        return out

    def check(step):
        pg, wg, sg = grid_state()
        cg = c0 + sg
        coeff = np.array(s["c"])
        top = coeff[2 * (N // 3):]  # RealFourier: cos/sin pairs, ordered by k
        frac = float(np.sum(top**2) / max(np.sum(coeff[2:] ** 2), 1e-300))
        row = (step, step * dt, float(np.nanmin(cg)), float(np.nanmax(cg)), float(np.nanmax(np.abs(pg))),
               float(np.nanmin(wg + v0)), float(np.nanmax(wg + v0)), frac)
        hist.append(row)
        bad = ~(np.isfinite(pg) & np.isfinite(wg) & np.isfinite(cg))
        if bad.any():
            return f"non-finite state at {int(bad.sum())} points, first at z = {(np.argmax(bad) + 0.5) * dz:.4g} m"
        if cg.min() <= 0 or cg.max() >= cmax:
            j = int(np.argmax(cg)) if cg.max() >= cmax else int(np.argmin(cg))
            return (f"c outside (0, c_max): min {cg.min():.5f}, max {cg.max():.5f}, at z = {(j + 0.5) * dz:.4g} m")
        return None

    good = grid_state()
    good_t = 0.0
    t1 = None
    try:
        solver.step(dt)  # the first step builds the matrices for this dt
        t_setup = time.perf_counter() - t0
        t1 = time.perf_counter()
        for i in range(1, steps):
            if i % check_every == 0:
                failure = check(i)
                if failure:
                    break
                good, good_t = grid_state(), i * dt
            solver.step(dt)
        t_run = time.perf_counter() - t1
        if failure is None:
            failure = check(solver.iteration)
    except Exception as err:
        t_setup = locals().get("t_setup", time.perf_counter() - t0)
        t_run = time.perf_counter() - t1 if t1 else 0.0
        failure = f"{type(err).__name__}: {err}"[:300]
    pg, wg, sg = grid_state()
    ok = failure is None
    np.savez(out_path, p=pg, w=wg, s=sg, ok=ok, t=solver.sim_time, steps_done=solver.iteration,
             failure=failure or "", good_p=good[0], good_w=good[1], good_s=good[2], good_t=good_t,
             history=np.array(hist), F=float(np.array(F["g"]).ravel()[0]), Q=Q,
             import_s=t_import, setup_s=t_setup, run_s=t_run)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
