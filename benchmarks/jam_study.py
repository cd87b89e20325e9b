"""What a jam at c_max is (issue 15, session 5): runs, convergence, local balance, barrier bound.

A "jam": a plug-train run that stops with "step size fell below ... compactness c -> c_max".
Conditions are those of ``calibration_confirm.py`` (the base case of
``cases/calibration/table1.toml`` at a Table 1 or 125 um condition, the constants of a
``granpde calibrate --json`` fit, 50 D from 0.1 % noise).

Usage::

    python benchmarks/jam_study.py run run04 --points 512 [--rtol 1e-5 --solver rodas4 --set KEY=VALUE]
        --t-end 8 --interval 0.005 --nc r04_512.nc --out r04_512.json
    python benchmarks/jam_study.py converge r04_256.nc r04_512.nc ...     # gap and front width against t
    python benchmarks/jam_study.py balance RUN.nc@T ...                    # momentum terms at the peak and the front
    python benchmarks/jam_study.py barrier RUN.nc ...                      # the effective-stress bound on the gap
    python benchmarks/jam_study.py peak RUN.nc@T ...                       # Pi'(c_j)(c_{j+1}-c_{j-1}) over Pi(c_{j+1})-Pi(c_{j-1})
    python benchmarks/jam_study.py shares RUN.nc[@ZMIN] ...                # air vs wall share of the weight, plugs and bubbles
    python benchmarks/jam_study.py summary RUN.nc ...                      # the train: plugs, lengths, celerity, saturation, gap, front

``converge``: the gap c_max - max c and the steepest front's width (max c - min c)/max|c_z| in D.
``balance``: each term of v_t (m/s^2) from the closures' own kernels with centred differences.
``barrier``: with sigma = eta v_z - Pi(c) - S (S = rho_s b v^2/(2 kappa) minus its minimum, the
grain-stress term as a stress), continuity and momentum give along a grain path
eta D(ln c)/Dt = -sigma - Pi(c) - S, so c rises only where -sigma > Pi(c); and
-min sigma <= <Pi> + <S> + TV(sigma)/2 =: B (sigma periodic, TV(sigma) = int |sigma_z| dz, the
inertia, air, wall and body forces of one period).  So Pi(c_peak) <= B while the peak rises, and
c_max - c >= Pi_0 c_max/(Pi_0 + B): c reaches c_max only if B diverges.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

from granpde.jsonio import write_json

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

FIT = ROOT / "benchmarks/results/calibration_fit_1368.json"


def conditions() -> dict:
    """Job name -> (d, W), calibration_confirm.py's jobs with Table 1's run names shortened (run04)."""
    import calibration_confirm as cc

    from granpde.analysis import calibrate as cal

    calib = cal.load_calibration(ROOT / "cases/calibration/table1.toml")
    return {name.replace("t1_", ""): spec[:2] for name, spec in cc.jobs(calib).items()}


def case_for(cond: str, points: int, over: dict | None = None, fit: Path = FIT):
    from granpde.analysis import calibrate as cal

    fit = json.loads(Path(fit).read_text())
    calib = cal.load_calibration(ROOT / fit["calibration"])
    d, W = conditions()[cond]
    base = {"physics.grain_diameter": d, "physics.mass_flow_rate": W, **fit["params"],
            "domain.length_over_D": 50.0, "domain.points": points, "initial.noise_amplitude": 1e-3}
    return calib.base.with_overrides({**base, **(over or {})})


def case_of_file(ds):
    from granpde.case import Case

    return Case(json.loads(ds.attrs["case_json"]), text=ds.attrs.get("case_text", ""), name=ds.attrs.get("case_name", "case"))


def _frame(spec: str):
    from granpde.io import open_run

    path, t = spec.rsplit("@", 1)
    ds = open_run(path)
    i = int(np.argmin(np.abs(ds["time"].values - float(t))))
    return ds, i


def _derivatives(u, dz):
    d1 = (np.roll(u, -1, 1) - np.roll(u, 1, 1)) / (2 * dz)
    d2 = (np.roll(u, -1, 1) - 2 * u + np.roll(u, 1, 1)) / dz**2
    return d1, d2


def terms(case, u, dz) -> dict:
    """Each momentum term of v_t (m/s^2) on the grid from the closures' kernels (centred differences); the air
    and the wall as the closure's own terms of this case (:func:`granpde.analysis.plugs.weight_support`, as
    ``shares``: the periodic scene's mean gradient and the wall's share 1 - phi with ``physics.air_lag`` or
    ``air_weight_share``, the plug-length factor)."""
    import xarray as xr

    from granpde import closures as C
    from granpde.analysis.plugs import weight_support

    prm = C.constants(case)
    state = xr.Dataset({name: (("time", "z"), u[i][None, :]) for i, name in enumerate(("p", "v", "c"))})
    support = weight_support(state, case)
    rho_c = prm[C.K_RHO] * u[2]
    d1, d2 = _derivatives(u, dz)
    w = C.weight_inverse_c.py_func(u, prm)
    visc = C.grain_viscosity_dense if case.physics.dense_viscosity_exponent > 0 else C.grain_viscosity
    form = case.numerics.contact_pressure
    if form == "chain":
        contact = C.granular_pressure.py_func(u, d1, d1, d2, prm)
    else:  # the conservative forms (numerics.contact_pressure): the face stress, differenced
        Pi = C.granular_stress.py_func
        c = u[2]
        face = Pi(0.5 * (c + np.roll(c, -1)), prm) if form == "faces" else 0.5 * (Pi(c, prm) + Pi(np.roll(c, -1), prm))
        contact = -(face - np.roll(face, 1)) / dz / (prm[C.K_RHO] * c)
    return {
        "inertia -v v_z": C.grain_advection.py_func(u, d1, d1, d2, prm),
        "air -P_z/(rho_s c)": -support["air"][0] / rho_c,
        f"contact -Pi(c)_z/(rho_s c) ({form})": contact,
        "grain stress -(b/(kappa c)) v v_z": C.grain_stress_variable.py_func(u, d1, d1, d2, prm) * w,
        "wall + gravity": case.physics.gravity - support["wall"][0] / rho_c,
        "viscous": visc.py_func(u, d1, d1, d2, prm),
    }


def _state(ds, i):
    return np.stack([ds["p"].values[i], ds["v"].values[i], ds["c"].values[i]])


def cmd_run(a) -> None:
    from granpde.run import RunStopped, simulate

    over = {"solver.name": a.solver, "solver.rtol": a.rtol, "solver.atol": a.atol, "solver.error_norm": a.norm,
            "output.t_end": a.t_end, "output.interval": a.interval}
    for s in a.set:
        k, v = s.split("=", 1)
        try:
            v = float(v)
        except ValueError:
            pass
        over[k] = v
    case = case_for(a.cond, a.points, over)
    t0, r0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
    try:
        ds = simulate(case, output=a.nc, overwrite=True)
        status, msg = "complete", ""
    except RunStopped as err:
        ds, status, msg = err.dataset, "stopped", str(err)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cmax = case.physics.max_compactness
    c, t = ds["c"].values, ds["time"].values
    u = _state(ds, -1)
    dz = case.D * case.domain.length_over_D / a.points
    k = int(np.argmax(c[-1]))
    res = {"cond": a.cond, "points": a.points, "rtol": a.rtol, "solver": a.solver, "set": a.set, "status": status,
           "message": msg[:600], "t_final": float(t[-1]), "gap_last": float(cmax - c[-1].max()),
           "v_at_peak": float(u[1, k]), "cpu_s": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime),
           "wall_s": time.perf_counter() - t0,
           "balance_at_peak_last": {n: float(x[k]) for n, x in terms(case, u, dz).items()}}
    write_json(a.out, res)
    print(json.dumps({k: res[k] for k in ("cond", "points", "rtol", "solver", "set", "status", "t_final", "gap_last",
                                          "v_at_peak", "cpu_s")}))


def cmd_converge(a) -> None:
    from granpde.io import open_run

    times = [float(x) for x in a.times.split(",")]
    print("| file | t_final | " + " | ".join(f"t = {t:g} s: gap, width/D" for t in times) + " |")
    print("|---|---|" + "---|" * len(times))
    for f in a.files:
        ds = open_run(f)
        case = case_of_file(ds)
        t, c = ds["time"].values, ds["c"].values
        dz = case.D * case.domain.length_over_D / c.shape[1]
        cells = []
        for tt in times:
            if tt > t[-1] + 1e-9:
                cells.append("—")
                continue
            ci = c[int(np.argmin(np.abs(t - tt)))]
            cz = (np.roll(ci, -1) - np.roll(ci, 1)) / (2 * dz)
            cells.append(f"{case.physics.max_compactness - ci.max():.4f}, {(ci.max() - ci.min()) / np.abs(cz).max() / case.D:.3f}")
        print(f"| {Path(f).name} | {t[-1]:.3f} | " + " | ".join(cells) + " |")


def cmd_balance(a) -> None:
    for spec in a.frames:
        ds, i = _frame(spec)
        case = case_of_file(ds)
        u = _state(ds, i)
        dz = case.D * case.domain.length_over_D / u.shape[1]
        tm = terms(case, u, dz)
        c = u[2]
        d1, _ = _derivatives(u, dz)
        k, j = int(np.argmax(c)), int(np.argmax(np.abs(d1[2])))
        width = (c.max() - c.min()) / np.abs(d1[2]).max()
        print(f"{spec}: t = {ds['time'].values[i]:.4f} s, gap {case.physics.max_compactness - c.max():.2e}, "
              f"front width {width / case.D:.3f} D ({width / dz:.1f} cells)")
        print("   at the peak : " + ", ".join(f"{n} {x[k]:.3g}" for n, x in tm.items()))
        print("   at the front: " + ", ".join(f"{n} {x[j]:.3g}" for n, x in tm.items()))


def cmd_barrier(a) -> None:
    from granpde import closures as C
    from granpde.io import open_run

    times = [float(x) for x in a.times.split(",")]
    for f in a.files:
        ds = open_run(f)
        case = case_of_file(ds)
        ph, prm = case.physics, C.constants(case)
        t = ds["time"].values
        for tt in times:
            if tt > t[-1] + 1e-9:
                continue
            i = int(np.argmin(np.abs(t - tt)))
            c, v = ds["c"].values[i], ds["v"].values[i]
            dz = case.D * case.domain.length_over_D / c.size
            vz = (np.roll(v, -1) - np.roll(v, 1)) / (2 * dz)
            eta = case.eta * ((ph.max_compactness - ph.compactness) / (ph.max_compactness - c)) ** ph.dense_viscosity_exponent
            Pi = C.granular_stress.py_func(c, prm)
            S = ph.grain_density * case.b * v**2 / (2 * ph.redirection)
            S = S - S.min()
            sigma = eta * vz - Pi - S
            tv = np.abs(np.diff(np.r_[sigma, sigma[0]])).sum()
            B = Pi.mean() + S.mean() + tv / 2
            k = int(np.argmax(c))
            bound = ph.granular_pressure * ph.max_compactness / (ph.granular_pressure + B)
            print(f"{Path(f).name} t = {t[i]:.3f} s: Pi(c_peak) {Pi[k]:.3g} Pa <= -min sigma {-sigma.min():.3g} Pa <= B "
                  f"{B:.3g} Pa (<Pi> {Pi.mean():.3g}, <S> {S.mean():.3g}, TV/2 {tv / 2:.3g}); gap {ph.max_compactness - c[k]:.2e} "
                  f">= {bound:.2e}")


def cmd_peak(a) -> None:
    from granpde import closures as C

    for spec in a.frames:
        ds, i = _frame(spec)
        case = case_of_file(ds)
        prm = C.constants(case)
        c = ds["c"].values[i]
        k = int(np.argmax(c))
        cm, cp = c[k - 1], c[(k + 1) % c.size]
        Pi = C.granular_stress.py_func
        cmax, pi0 = case.physics.max_compactness, case.physics.granular_pressure
        chain = pi0 * cmax / (cmax - c[k]) ** 2 * (cp - cm)
        cons = Pi(np.array([cp]), prm)[0] - Pi(np.array([cm]), prm)[0]
        print(f"{spec}: gap {cmax - c[k]:.2e}, c(k-1, k, k+1) = ({cm:.4f}, {c[k]:.4f}, {cp:.4f}), "
              f"Pi'(c_k)(c_k+1 - c_k-1) / (Pi(c_k+1) - Pi(c_k-1)) = {chain / cons:.2f}")


def cmd_summary(a) -> None:
    """One line per run: plugs.summary's train (plug count, lambda, lengths, celerity, saturation) and the gap,
    the steepest front's width and the lowest c of the last third."""
    from granpde.analysis import plugs
    from granpde.io import open_run

    for f in a.files:
        ds = open_run(f)
        case = case_of_file(ds)
        s = plugs.summary(ds)
        c = ds["c"].values[-1]
        dz = case.D * case.domain.length_over_D / c.size
        cz = (np.roll(c, -1) - np.roll(c, 1)) / (2 * dz)
        width = (c.max() - c.min()) / np.abs(cz).max()
        low = ds["c"].values[-max(2, ds.sizes["time"] // 3):].min()
        print(f"{Path(f).name} ({case.numerics.contact_pressure}, {c.size} points): t_final {s['t_final']:.3f} s, "
              f"{s['n_plugs']} plugs, lambda/D {s['wavelength_over_D']:.2f} (spacing {s['wavelength_spacing_over_D']:.2f}), "
              f"plugs {s['plug_length_over_D']:.2f} D, bubbles {s['bubble_length_over_D']:.2f} D, celerity/v0 "
              f"{s['celerity'] / case.v0:.3f}, saturated {s['saturated']}, gap {case.physics.max_compactness - c.max():.4f}, "
              f"front {width / case.D:.3f} D ({width / dz:.1f} cells), min c (last third) {low:.3f}")


def cmd_shares(a) -> None:
    """Share of the grains' weight carried by the air (P_z) and by the wall (tau_w) over the last third,
    over all cells, the plugs (c > c_0) and the bubbles (c < c_0); ``RUN.nc@ZMIN``: cells with z >= ZMIN only
    (:func:`granpde.analysis.plugs.weight_shares`: the closure's own kernels, the periodic scene's mean
    gradient included)."""
    from granpde.analysis.plugs import weight_shares
    from granpde.io import open_run

    for spec in a.files:
        path, _, zmin = spec.partition("@")
        ds = open_run(path)
        case = case_of_file(ds)
        n = ds.sizes["time"]
        sl = slice(n - max(2, round(n / 3)), n)
        cells = ds["z"].values >= float(zmin) if zmin else None
        shares = weight_shares(ds, case, sl, cells)
        parts = []
        for name, key in (("all", "all"), ("plugs c > c_0", "plugs"), ("bubbles c < c_0", "bubbles")):
            s = shares[key]
            if not s["cells"]:  # e.g. no plug cell in a uniform state
                parts.append(f"{name}: no cells")
                continue
            parts.append(f"{name}: air {s['air']:+.4f}, wall {s['wall']:.4f}")
        print(f"{spec}: " + "; ".join(parts))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("cond")
    r.add_argument("--points", type=int, default=512)
    r.add_argument("--rtol", type=float, default=1e-5)
    r.add_argument("--atol", type=float, default=1e-8)
    r.add_argument("--solver", default="rodas4")
    r.add_argument("--norm", default="state")
    r.add_argument("--t-end", type=float, default=12.0)
    r.add_argument("--interval", type=float, default=0.01)
    r.add_argument("--set", action="append", default=[])
    r.add_argument("--nc", required=True)
    r.add_argument("--out", required=True)
    c = sub.add_parser("converge")
    c.add_argument("files", nargs="+")
    c.add_argument("--times", default="2,3,4,5,6,8,10,12")
    b = sub.add_parser("balance")
    b.add_argument("frames", nargs="+", help="RUN.nc@T")
    br = sub.add_parser("barrier")
    br.add_argument("files", nargs="+")
    br.add_argument("--times", default="2,4,6,8,10,12")
    p = sub.add_parser("peak")
    p.add_argument("frames", nargs="+", help="RUN.nc@T")
    sh = sub.add_parser("shares")
    sh.add_argument("files", nargs="+", help="RUN.nc or RUN.nc@ZMIN (m)")
    sm = sub.add_parser("summary")
    sm.add_argument("files", nargs="+")
    a = ap.parse_args(argv)
    {"run": cmd_run, "converge": cmd_converge, "balance": cmd_balance, "barrier": cmd_barrier, "peak": cmd_peak,
     "shares": cmd_shares, "summary": cmd_summary}[a.cmd](a)


if __name__ == "__main__":
    main()
