"""The paper model (frozen c, held flow rate) in Dedalus 3: the benchmark's outside peer.

Run by ``benchmarks/work_precision.py`` with the Dedalus virtualenv's Python
(``benchmarks/setup_dedalus.sh``)::

    DEDALUS_PYTHON -m ... dedalus_growth.py SPEC.json OUT.npz

``SPEC.json`` holds the constants (from granpde's ``prm``), the grid, the
initial state on granpde's grid points, t_end, the step and the time stepper
(``RK443`` or ``SBDF2``).  Variables are the perturbations p = P/P_0 - 1 and
w = v - v_0; everything linear about the basic state is on the implicit
left-hand side (the same split as granpde's ETDRK4), the quadratic rest
explicit::

    p_t + v0 p_z + g' w_z - B1 p_zz = -w p_z - g' p w_z + B1 p p_zz
    w_t + (P0/(rho c0)) p_z + alpha v0 w_z + 2 W v0 w - F = -alpha w w_z - W w^2
    integ(w) = 0          (F: the uniform force holding <v> = v0)

with g' = gamma/(1 - c0), alpha = 1 + b E_gs/(kappa c0) (grain advection plus
grain stress) and W = wall mu_s b E_ws/(R c0) (wall stress W v^2).  Fourier
basis with 3/2 dealiasing; grid points shifted by dz/2 onto granpde's cell
centres.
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
    c = spec["constants"]
    N, L, dz = spec["N"], spec["L"], spec["L"] / spec["N"]
    coords = d3.CartesianCoordinates("z")
    dist = d3.Distributor(coords, dtype=np.float64)
    zb = d3.RealFourier(coords["z"], size=N, bounds=(0.5 * dz, L + 0.5 * dz), dealias=3 / 2)
    p = dist.Field(name="p", bases=zb)
    w = dist.Field(name="w", bases=zb)
    F = dist.Field(name="F")
    dzop = lambda a: d3.Differentiate(a, coords["z"])  # noqa: E731
    gp = c["gamma"] / (1.0 - c["c0"])
    alpha = 1.0 + c["b"] * c["E_gs"] / (c["kappa"] * c["c0"])
    W = c["wall"] * c["mu_s"] * c["b"] * c["E_ws"] / (c["R"] * c["c0"])
    ns = {"p": p, "w": w, "F": F, "dz": dzop, "v0": c["v0"], "gp": gp, "B1": c["B1"], "alpha": alpha, "W": W,
          "A": c["P0"] / (c["rho_s"] * c["c0"]), "integ": d3.integ}
    problem = d3.IVP([p, w, F], namespace=ns)
    problem.add_equation("dt(p) + v0*dz(p) + gp*dz(w) - B1*dz(dz(p)) = -w*dz(p) - gp*p*dz(w) + B1*p*dz(dz(p))")
    problem.add_equation("dt(w) + A*dz(p) + alpha*v0*dz(w) + 2*W*v0*w - F = -alpha*w*dz(w) - W*w*w")
    problem.add_equation("integ(w) = 0")
    stepper = getattr(d3, spec["timestepper"])
    solver = problem.build_solver(stepper)
    p["g"] = np.asarray(spec["p0"])
    w["g"] = np.asarray(spec["w0"])
    dt, n = spec["dt"], spec["steps"]
    solver.step(dt)  # the first step builds the matrices for this dt
    t_setup = time.perf_counter() - t0
    t1 = time.perf_counter()
    for _ in range(n - 1):
        solver.step(dt)
    t_run = time.perf_counter() - t1
    p.change_scales(1)
    w.change_scales(1)
    ok = bool(np.all(np.isfinite(p["g"])) and np.all(np.isfinite(w["g"])))
    np.savez(out_path, p=np.array(p["g"]), w=np.array(w["g"]), ok=ok, t=solver.sim_time,
             import_s=t_import, setup_s=t_setup, run_s=t_run)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
