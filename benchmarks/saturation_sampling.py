"""Does plugs.saturation's verdict depend on the output interval?  (issue 15b, session 5)

Compares the current criterion (plugs.saturation: bounds widened by the statistics' own sampling
error) with the session-4 one (fixed 5 % bounds on the window spread and the trend), stored every
interval and subsampled every ``--every``-th time:

    python benchmarks/saturation_sampling.py synthetic [--seeds 40]
        a constant rms plus an Ornstein-Uhlenbeck fluctuation (12 s, stored every 0.01 s), for
        several correlation times and sizes: how often each criterion calls it saturated at 0.01 s
        and at 0.06 s, and how often the verdict flips between the two
    python benchmarks/saturation_sampling.py files RUN.nc ... [--every 1 2 6]
        both verdicts and the statistics of run files at their interval and subsampled
    python benchmarks/saturation_sampling.py jump [--seeds 40]
        a jump of the rms (5-20 %, at t = 10 or 11 s) on an Ornstein-Uhlenbeck fluctuation: how often
        the current criterion and the session-5 one (noise measured about one line over the whole
        last part, so that the jump counts as noise) call it saturated (session 6)
"""

from __future__ import annotations

import argparse

import numpy as np
import xarray as xr

from granpde.analysis import plugs


def session4_saturation(ds, rtol: float = 0.05) -> bool:
    """The session-4 verdict: window means within rtol and |trend| < rtol (fixed bounds)."""
    s = plugs.saturation(ds, rtol=rtol)
    return bool(s["amplitude"] > 0 and s["window_spread"] < rtol and abs(s["trend"]) < rtol)


def session5_saturation(ds, rtol: float = 0.05, nsigma: float = 2.0) -> bool:
    """The session-5 verdict: as the current one, but sigma and tau_int from the residual about one
    line over the whole last part (a change between windows counts as fluctuation)."""
    t = np.asarray(ds["time"].values, dtype=float)
    rms = plugs.amplitude(ds)["rms"]
    idx = plugs._last(ds, 1 / 3)
    ts, rs = t[idx], rms[idx]
    n, level = idx.size, float(rs.mean())
    means = np.array([rs[p].mean() for p in np.array_split(np.arange(n), 3)])
    spread = float((means.max() - means.min()) / level)
    span = float(ts[-1] - ts[0])
    slope, intercept = np.polyfit(ts, rs, 1)
    resid = rs - (slope * ts + intercept)
    sigma, tau = float(resid.std()), plugs._integrated_time(resid)
    w = min(1.0, max(0.0, (n / tau - plugs.MIN_INDEPENDENT) / (plugs.FULL_INDEPENDENT - plugs.MIN_INDEPENDENT)))
    s_w = sigma * np.sqrt(3.0 * tau / n) / level
    s_b = sigma * np.sqrt(tau / float(((ts - ts.mean()) ** 2).sum())) * span / level
    return bool(spread < rtol + w * nsigma * 1.655 * s_w and abs(slope * span / level) < rtol + w * nsigma * s_b)


def jump(seeds: int) -> None:
    t = np.arange(0.0, 12.0 + 0.005, 0.01)
    for at in (10.0, 11.0):
        for size in (0.05, 0.08, 0.10, 0.15, 0.20):
            for every in (1, 6):
                k5 = kc = 0
                for seed in range(seeds):
                    ds = run_with_rms(0.02 * (1.0 + ou(t, 0.02, 0.05, seed) + size * (t >= at)), t)
                    ds = ds.isel(time=slice(None, None, every))
                    k5 += session5_saturation(ds)
                    kc += plugs.saturation(ds)["saturated"]
                print(f"jump {size:.2f} at {at:g} s on OU 0.05/0.02 s, stored every {0.01 * every:.2g} s: "
                      f"saturated session 5 {k5}/{seeds}, current {kc}/{seeds}")


def run_with_rms(rms, t):
    """A Dataset whose plug indicator c has exactly the std over z ``rms(t)`` (tests/test_saturation.py too)."""
    z = (np.arange(32) + 0.5) / 32
    c = 0.6 + np.sqrt(2.0) * rms[:, None] * np.sin(2 * np.pi * 4 * z)[None, :]
    return xr.Dataset({"c": (("time", "z"), c), "v": (("time", "z"), 0.04 / c)},
                      coords={"time": t, "z": 0.5 * z}, attrs={"D": 0.01})


def ou(t, tau, sd, seed):
    """A stationary Ornstein-Uhlenbeck series (correlation time tau, std sd), exact on the grid t."""
    rng = np.random.default_rng(seed)
    a = np.exp(-(t[1] - t[0]) / tau)
    kicks = np.sqrt(1 - a * a) * sd * rng.standard_normal(t.size)
    x = np.empty(t.size)
    x[0] = sd * rng.standard_normal()
    for i in range(1, t.size):
        x[i] = a * x[i - 1] + kicks[i]
    return x


def synthetic(seeds: int) -> None:
    t = np.arange(0.0, 12.0 + 0.005, 0.01)
    for tau, sd in [(0.02, 0.1), (0.05, 0.1), (0.08, 0.08), (0.15, 0.05), (0.3, 0.05)]:
        counts = {"session 4": [0, 0, 0], "current": [0, 0, 0]}
        for seed in range(seeds):
            ds = run_with_rms(0.02 * (1.0 + ou(t, tau, sd, seed)), t)
            coarse = ds.isel(time=slice(None, None, 6))
            for name, f in (("session 4", session4_saturation), ("current", lambda d: plugs.saturation(d)["saturated"])):
                a, b = f(ds), f(coarse)
                c = counts[name]
                c[0] += a
                c[1] += b
                c[2] += a != b
        print(f"OU tau {tau} s, std {sd}: " + "; ".join(
            f"{k}: saturated {v[0]}/{seeds} at 0.01 s, {v[1]}/{seeds} at 0.06 s, flips {v[2]}" for k, v in counts.items()))


def files(paths, every) -> None:
    from granpde.io import open_run

    for path in paths:
        ds = open_run(path)
        dt = float(ds["time"].values[1] - ds["time"].values[0])
        for e in every:
            d = ds.isel(time=slice(None, None, e))
            s = plugs.saturation(d)
            print(f"{path} every {e * dt:.3g} s: session 4 {session4_saturation(d)}, current {s['saturated']} "
                  f"(spread {s['window_spread']:.4f} < {s['spread_tolerance']:.4f}, trend {s['trend']:.4f} < "
                  f"{s['trend_tolerance']:.4f}; fluctuation {s['fluctuation']:.4f}, correlation time "
                  f"{s['correlation_time']:.3f} s, n_eff {s['n_independent']:.1f}, weight {s['allowance_weight']:.2f})")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sy = sub.add_parser("synthetic")
    sy.add_argument("--seeds", type=int, default=40)
    fi = sub.add_parser("files")
    fi.add_argument("paths", nargs="+")
    fi.add_argument("--every", type=int, nargs="+", default=[1, 2, 6])
    ju = sub.add_parser("jump")
    ju.add_argument("--seeds", type=int, default=40)
    a = ap.parse_args(argv)
    if a.cmd == "synthetic":
        synthetic(a.seeds)
    elif a.cmd == "jump":
        jump(a.seeds)
    else:
        files(a.paths, a.every)


if __name__ == "__main__":
    main()
