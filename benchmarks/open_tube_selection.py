"""Which wave an open tube develops, against granpde.linear.open_tube_mode (the open-tube predictor).

Reads a run of an open tube (``granpde run``), takes the compactness c(z, t) over the
last ``--last`` share of the run, and measures:

- the frequency spectrum of c, averaged over the cells of ``--window`` (z in m): its peak;
- ``--pair z1:z2``: the spatial growth G(omega) = ln(P(z2)/P(z1))/(2 (z2 - z1)) of the power
  spectrum between two stations and the wavenumber Re k(omega) from the cross-spectral phase,
  at every resolved frequency, and where G peaks (convective tube: the noise amplifier's selection);
- at the spectrum's peak frequency: Re k from the phase, hence lambda = 2 pi/Re k and the
  phase speed omega/Re k;

and prints them with the predictor's (open_tube_mode: character, omega, k, lambda/D, celerity/v_0)
and the temporal fastest mode's.  Usage::

    granpde run cases/open_tube.toml -o open_tube.nc
    python benchmarks/open_tube_selection.py open_tube.nc --case cases/open_tube.toml --window 0.3:0.7 --last 0.5 --pair 0.3:0.7

    granpde run cases/open_tube_convective.toml --set domain.length=1.0 --set domain.points=500 \\
        --set inlet.perturbation=noise --set inlet.amplitude=1e-6 --set inlet.frequency=16 \\
        --set inlet.noise_modes=128 --set outlet.grains=relaxed --set solver.rtol=1e-7 --set solver.atol=1e-10 \\
        --set output.t_end=6 --set output.interval=0.01 -o open_conv.nc
    python benchmarks/open_tube_selection.py open_conv.nc --case cases/open_tube_convective.toml --window 0.5:0.95 \\
        --last 0.5 --pair 0.5:0.9

(``--case`` and ``--set``: the run's case, for the predictions; the wavenumbers do not depend on
the tube's length or grid, the continuous theory is used.)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _series(path, last):
    import xarray as xr

    ds = xr.open_dataset(path, decode_times=False)
    t = np.asarray(ds["time"].values, dtype=float)
    z = np.asarray(ds["z"].values, dtype=float)
    c = np.asarray(ds["c"].values, dtype=float)
    keep = t >= t[0] + (1.0 - last) * (t[-1] - t[0])
    return t[keep], z, c[keep]


def measure(path, window, last, pair=None) -> dict:
    t, z, c = _series(path, last)
    dt = float(np.median(np.diff(t)))
    x = c - c.mean(axis=0)
    x = x * np.hanning(t.size)[:, None]
    F = np.fft.rfft(x, axis=0)
    w = 2.0 * np.pi * np.fft.rfftfreq(t.size, dt)
    P = np.abs(F) ** 2
    m = (z >= window[0]) & (z <= window[1])
    spec = P[:, m].mean(axis=1)
    spec[0] = 0.0
    j = int(np.argmax(spec))
    wpk = w[j]
    if 0 < j < w.size - 1 and spec[j - 1] > 0 and spec[j + 1] > 0:  # parabola in log power
        y = np.log(spec[j - 1 : j + 2])
        d = y[0] - 2 * y[1] + y[2]
        if d < 0:
            wpk = w[j] + 0.5 * (y[0] - y[2]) / d * (w[1] - w[0])
    out = {"t_range": [float(t[0]), float(t[-1])], "window": list(window), "frequency_resolution": float(w[1] - w[0]),
           "peak_omega": float(wpk), "peak_bin": int(j)}
    # Re k at the peak from the phase along the window (unwrapped, linear fit); rfft projects on
    # exp(+i omega t), i.e. on the conjugate of a wave exp(i(k z - omega t)): its phase falls as -k z
    ph = np.unwrap(np.angle(F[j, m]))
    out["peak_k"] = -float(np.polyfit(z[m], ph, 1)[0])
    if pair is not None:
        i1, i2 = (int(np.argmin(np.abs(z - zz))) for zz in pair)
        dz = z[i2] - z[i1]
        with np.errstate(divide="ignore", invalid="ignore"):
            G = np.log(P[:, i2] / P[:, i1]) / (2.0 * dz)
        # Re k from the cross-spectrum, unwrapped over the cells between the two stations
        phases = np.unwrap(np.angle(F[:, i1:i2 + 1] * np.conj(F[:, i1:i1 + 1])), axis=1)
        k = -phases[:, -1] / dz
        band = (w > 0) & np.isfinite(G)
        out["pair"] = [float(z[i1]), float(z[i2])]
        out["omega"] = w[band].tolist()
        out["spatial_growth"] = G[band].tolist()
        out["k"] = k[band].tolist()
    return out


def predict(case) -> dict:
    from granpde import linear
    from granpde.analysis import regime

    m = linear.open_tube_mode(case)
    f = regime.fastest(case)
    return {"character": m["character"], "omega": m["omega"], "k": [m["k"].real, m["k"].imag],
            "lambda_over_D": m["wavelength"] / case.D, "celerity_over_v0": m["celerity"] / case.v0,
            "spatial_growth": m["spatial_growth"], "omega0": [m["omega0"].real, m["omega0"].imag],
            "temporal_lambda_over_D": f["lambda_over_D"], "temporal_celerity_over_v0": f["celerity_over_v0"],
            "temporal_omega": f["celerity"] * 2 * math.pi / (f["lambda_over_D"] * case.D)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--case", required=True, help="the run's case file")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="overrides of --case")
    ap.add_argument("--window", default="0.3:0.7", help="z range of the averaged spectrum, m")
    ap.add_argument("--last", type=float, default=0.5, help="share of the run analysed (the end)")
    ap.add_argument("--pair", help="z1:z2, two stations for G(omega) and Re k(omega)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from granpde.case import load_case, parse_overrides

    window = tuple(float(x) for x in args.window.split(":"))
    pair = tuple(float(x) for x in args.pair.split(":")) if args.pair else None
    case = load_case(args.case, parse_overrides(args.set))
    res = {"measured": measure(args.run, window, args.last, pair), "predicted": predict(case), "D": case.D, "v0": case.v0}
    mm, pp = res["measured"], res["predicted"]
    if mm.get("spatial_growth"):
        G, w = np.array(mm["spatial_growth"]), np.array(mm["omega"])
        sel = (w > 0.3 * pp["omega"]) & (w < 3.0 * pp["omega"]) if pp["omega"] > 0 else w > 0
        jg = int(np.argmax(np.where(sel, G, -np.inf)))
        mm["max_growth_omega"], mm["max_growth"], mm["max_growth_k"] = float(w[jg]), float(G[jg]), float(mm["k"][jg])
        from granpde import linear

        br = linear.spatial_branches(case, w[sel])
        mm["theory_growth_at_measured_omega"] = dict(zip(map(float, w[sel]), map(float, br["spatial_growth"]), strict=True))
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    D, v0 = res["D"], res["v0"]
    print(f"{args.run}: t = {mm['t_range'][0]:.3g}-{mm['t_range'][1]:.3g} s, window {window} m, "
          f"frequency resolution {mm['frequency_resolution']:.3g} rad/s")
    kp = mm["peak_k"]
    print(f"  measured spectrum peak: omega = {mm['peak_omega']:.4g} rad/s, Re k = {kp:.4g} 1/m, "
          f"lambda/D = {2 * math.pi / abs(kp) / D:.4g}, phase speed/v0 = {mm['peak_omega'] / kp / v0:.4g}")
    if "max_growth_omega" in mm:
        print(f"  measured largest spatial growth ({mm['pair'][0]:.3g}-{mm['pair'][1]:.3g} m, 0.3-3x the predicted omega): "
              f"G = {mm['max_growth']:.4g} 1/m at omega = {mm['max_growth_omega']:.4g} rad/s, Re k = {mm['max_growth_k']:.4g} 1/m "
              f"(lambda/D = {2 * math.pi / abs(mm['max_growth_k']) / D:.4g})")
        th = mm["theory_growth_at_measured_omega"]
        ww = np.array(list(th))
        gm = np.array([g for w, g in zip(mm["omega"], mm["spatial_growth"], strict=True) if w in th])
        gt = np.array(list(th.values()))
        print(f"  G(omega) over {ww.min():.3g}-{ww.max():.3g} rad/s ({ww.size} bins): measured mean {gm.mean():.4g} "
              f"(bin-to-bin std {gm.std():.3g}), spatial_branches mean {gt.mean():.4g} 1/m")
    print(f"  predicted (open_tube_mode, {pp['character']}): omega = {pp['omega']:.4g} rad/s, Re k = {pp['k'][0]:.4g} 1/m, "
          f"-Im k = {-pp['k'][1]:.4g} 1/m, lambda/D = {pp['lambda_over_D']:.4g}, celerity/v0 = {pp['celerity_over_v0']:.4g}")
    print(f"  temporal fastest mode: omega_r = {pp['temporal_omega']:.4g} rad/s, lambda/D = {pp['temporal_lambda_over_D']:.4g}, "
          f"celerity/v0 = {pp['temporal_celerity_over_v0']:.4g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
