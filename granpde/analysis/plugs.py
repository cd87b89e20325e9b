"""Plug-train diagnostics: pure functions of a run's output Dataset.

Every function takes the :class:`xarray.Dataset` of a run (:func:`granpde.io.open_run`
or :func:`granpde.run.simulate`: variables ``p``, ``v`` [, ``c``] on
``(time, z)``, attribute ``D``) and returns numbers or arrays; nothing here
changes the Dataset or needs the model.  ``granpde plugs RUN.nc [--json]``
prints :func:`summary`.

Conventions
-----------
z points down (the grains fall with v > 0), so a positive celerity is a
pattern travelling down the tube with the grains and a negative one a pattern
travelling up, both in the laboratory (tube) frame.  The plug indicator is the
compactness c when it is a field; for the frozen-c paper model it is the
slowness -v (grains slow down where they are packed).  A plug is a connected
(periodic) run of cells where the indicator exceeds a threshold, by default
half-way between its minimum and maximum at that time.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np

from ..parameters import PARAMETERS

__all__ = [
    "FULL_INDEPENDENT",
    "GRID_SCALE_CELLS",
    "MIN_INDEPENDENT",
    "MIN_SAMPLES",
    "PATTERN_THRESHOLD",
    "amplitude",
    "celerity_phase",
    "celerity_xcorr",
    "conservation",
    "detect_plugs",
    "front_statistics",
    "front_widths",
    "growth_rate",
    "has_pattern",
    "indicator",
    "mode_growth",
    "plug_statistics",
    "pooled_fronts",
    "profile_has_pattern",
    "relative_amplitude",
    "saturation",
    "spectrum_wavelength",
    "summary",
    "weight_shares",
    "weight_support",
]


# ------------------------------------------------------------------ helpers
def _D(ds) -> float:
    return float(ds.attrs["D"])


def _length(ds) -> float:
    z = np.asarray(ds["z"].values, dtype=float)
    return float(z.size * (z[1] - z[0]))


def _last(ds, fraction: float):
    """Indices of the times in the last ``fraction`` of the run (at least 2)."""
    t = np.asarray(ds["time"].values, dtype=float)
    t0 = t[-1] - fraction * (t[-1] - t[0])
    idx = np.nonzero(t >= t0 - 1e-12 * max(abs(t0), 1.0))[0]
    if idx.size < 2:
        idx = np.arange(max(0, t.size - 2), t.size)
    return idx


def indicator(ds, field: str | None = None) -> tuple[np.ndarray, str]:
    """The plug indicator on (time, z) and its name: high values are plugs.

    Parameters
    ----------
    field : {"c", "v", "p"} or None
        ``"c"``: the compactness; ``"v"``: -v (slow grains); ``"p"``: p.
        Default: ``"c"`` if the run has it, else ``"v"``.
    """
    if field is None:
        field = "c" if "c" in ds else "v"
    if field not in ds:
        raise KeyError(f"the run has no field {field!r}")
    data = np.asarray(ds[field].values, dtype=float)
    return (-data if field == "v" else data), field


def amplitude(ds, field: str | None = None) -> dict[str, np.ndarray]:
    """Amplitude of the pattern at every stored time.

    Returns
    -------
    dict
        ``rms``: standard deviation over z; ``half_range``: (max - min)/2,
        both in the indicator's units (1 for c), shape (n_times,).
    """
    x, _ = indicator(ds, field)
    return {"rms": x.std(axis=1), "half_range": 0.5 * (x.max(axis=1) - x.min(axis=1))}


def spectrum_wavelength(ds, field: str | None = None, last: float = 1 / 3) -> dict:
    """Wavelength from the time-averaged spatial power spectrum of the last part.

    Returns
    -------
    dict
        ``mode``: the dominant mode number m (>= 1); ``wavelength``: L/m, m;
        ``wavelength_over_D``; ``centroid_over_D``: L/m_c with m_c the
        power-weighted mean mode number over the modes holding half the peak
        power or more (a spread-aware estimate).
    """
    x, _ = indicator(ds, field)
    idx = _last(ds, last)
    xs = x[idx] - x[idx].mean(axis=1, keepdims=True)
    power = (np.abs(np.fft.rfft(xs, axis=1)) ** 2).mean(axis=0)
    power[0] = 0.0
    m = int(np.argmax(power))
    L, D = _length(ds), _D(ds)
    modes = np.arange(power.size)
    sel = power >= 0.5 * power[m]
    total = power[sel].sum()  # 0 for a profile without variation (no mode at all)
    mc = float((modes[sel] * power[sel]).sum() / total) if total > 0 else 0.0
    return {
        "mode": m,
        "wavelength": L / m if m > 0 else math.inf,
        "wavelength_over_D": L / m / D if m > 0 else math.inf,
        "centroid_over_D": L / mc / D if mc > 0 else math.inf,
    }


#: relative amplitude (half-range over the basic value: c_0, v_0, or 1 for p) below which a
#: run carries no pattern: plugs, wavelength and celerity are then not reported
PATTERN_THRESHOLD = 1e-2


def _basic_scale(ds, name: str, profile=None) -> float:
    """The basic value an indicator's amplitude is measured against (c_0, v_0, or 1 for p)."""
    if name == "c":
        return float(np.mean(profile)) if profile is not None else float(np.mean(ds["c"].values[0]))
    if name == "v":
        return abs(float(ds.attrs["v0"])) if "v0" in ds.attrs else float(np.abs(ds["v"].values).mean())
    return 1.0


def relative_amplitude(ds, field: str | None = None) -> np.ndarray:
    """Half-range (max - min)/2 of the indicator at every time over its basic value (1)."""
    x, name = indicator(ds, field)
    return 0.5 * (x.max(axis=1) - x.min(axis=1)) / _basic_scale(ds, name)


def has_pattern(ds, field: str | None = None, last: float = 1 / 3, threshold: float = PATTERN_THRESHOLD) -> bool:
    """Does the last part of the run carry a pattern (mean relative amplitude above ``threshold``)?"""
    return bool(relative_amplitude(ds, field)[_last(ds, last)].mean() > threshold)


def profile_has_pattern(profile, ds, field: str | None = None, threshold: float = PATTERN_THRESHOLD) -> bool:
    """Does one indicator profile carry a pattern (relative half-range above ``threshold``)?"""
    name = field or ("c" if "c" in ds else "v")
    x = np.asarray(profile, dtype=float)
    return bool(0.5 * (x.max() - x.min()) / _basic_scale(ds, name, x if name == "c" else None) > threshold)


def detect_plugs(profile: np.ndarray, dz: float, threshold: float | None = None) -> list[dict]:
    """The plugs of one profile (periodic): connected runs above a threshold.

    Parameters
    ----------
    profile : ndarray, shape (N,)
        Plug indicator (e.g. c) on the cell centres.
    dz : float
        Cell size, m.
    threshold : float, optional
        Default: (min + max)/2 of the profile.

    Returns
    -------
    list of dict
        Per plug, in order along z: ``start``, ``stop`` (cell indices, stop
        exclusive, may exceed N for a plug wrapping around), ``length`` (m),
        ``centre`` (m, indicator-weighted, in [0, N dz)), ``peak`` (max value).
        An empty list when the profile is uniform or everywhere above it.
    """
    x = np.asarray(profile, dtype=float)
    n = x.size
    if threshold is None:
        threshold = 0.5 * (x.min() + x.max())
    above = x > threshold
    if above.all() or not above.any():
        return []
    # rotate so that index 0 is below the threshold: no plug wraps the start
    shift = int(np.argmin(above))
    a = np.roll(above, -shift)
    xr = np.roll(x, -shift)
    edges = np.diff(a.astype(int))
    starts = np.nonzero(edges == 1)[0] + 1
    stops = np.nonzero(edges == -1)[0] + 1
    if a[-1]:
        stops = np.append(stops, n)
    plugs = []
    for s, e in zip(starts, stops):
        w = xr[s:e] - threshold
        pos = np.arange(s, e) + 0.5  # cell centres in units of dz (z_j = (j + 1/2) dz)
        centre = ((pos * w).sum() / w.sum() - 0.5 + shift) % n
        plugs.append(
            {
                "start": int(s + shift),
                "stop": int(e + shift),
                "length": float((e - s) * dz),
                "centre": float((centre + 0.5) * dz) % (n * dz),
                "peak": float(xr[s:e].max()),
            }
        )
    plugs.sort(key=lambda p: p["centre"])
    return plugs


#: 10-90 % front width (cells) under which :func:`front_statistics` calls the sharper fronts grid-scale.  Two
#: reasons: the centred first difference of a tanh front whose 10-90 % width is w cells misses its peak slope
#: by 1 - tanh(r)/r, r = 2 atanh(0.8)/w (6 % at 5 cells, 9 % at 4, 15 % at 3, 27 % at 2), so under 5 cells
#: every term in c_z is in error at the front by more than ~6 %; and the open tube's captured shocks, the
#: plugs' upper faces past saturation on D/10 and D/20 whose width halves with dz (1055 -> 546 um at run 4's
#: sat + 20 D), are 3.5-3.6 cells wide: 5 cells is 1.4 times that (docs/plugs.md, *Front widths*)
GRID_SCALE_CELLS = 5.0


def _front_crossing(x: np.ndarray, j: int, level: float) -> float:
    """Where the straight line through cells j and j + 1 takes ``level``, in cell indices."""
    return j + (level - x[j]) / (x[j + 1] - x[j])


def _rise_width(y: np.ndarray, l_a: float, l_b: float) -> float:
    """The distance (cells) between the crossings of l_a < l_b in a front y that runs from its first cell (its
    bubble's minimum) to its last (its plug's maximum): the first cell at or above l_b, and the last cell at or
    below l_a before it, each crossing on the straight line to its neighbour towards the other."""
    kb = int(np.argmax(y >= l_b))  # >= 1: y[0] is the minimum, below l_b
    ka = int(np.flatnonzero(y[:kb] <= l_a)[-1])  # y[0] is at or below l_a
    return _front_crossing(y, kb - 1, l_b) - _front_crossing(y, ka, l_a)


def front_widths(profile: np.ndarray, dz: float, threshold: float | None = None, periodic: bool = True,
                 levels: tuple[float, float] = (0.1, 0.9)) -> dict:
    """The fronts of one profile (rises and falls of the indicator between bubbles and plugs) and their widths.

    Parameters
    ----------
    profile : ndarray, shape (N,)
        Plug indicator (e.g. c) on the cell centres z_j = (j + 1/2) dz.
    dz : float
        Cell size, m.
    threshold : float, optional
        The plug threshold, as :func:`detect_plugs` (default: (min + max)/2 of the profile).
    periodic : bool
        True: the profile is one period (as :func:`detect_plugs`); False: a piece of a tube or a window,
        whose fronts count only when both their plug and their bubble lie wholly inside it.
    levels : (float, float)
        The fractions of the local jump between which the width is measured (default 10 % and 90 %).

    Returns
    -------
    dict
        Per front, in order along z (arrays): ``width`` (m), ``width_cells`` (width / dz), ``position`` (m,
        where the indicator crosses the threshold), ``rise`` (True where the indicator rises with z: the
        bubble at smaller z, the plug at larger), ``low`` (the bubble's minimum), ``high`` (the plug's
        maximum); and the counts ``n_fronts``, ``n_rises``, ``n_falls``.  No fronts (empty arrays) for a
        profile without plugs or with a non-finite value.

    Notes
    -----
    A plug is a run of cells above the threshold and a bubble a run at or below it, as in
    :func:`detect_plugs`; a front is the boundary between a plug and a neighbouring bubble.  Its local jump
    runs from lo, the bubble's minimum, to hi, the plug's maximum; with the levels a < b (0.1, 0.9) the
    front's width is the distance between the crossings of l_a = lo + a (hi - lo) and l_b = lo + b (hi - lo):
    read from the bubble's minimum towards the plug's maximum, the first cell at or above l_b and the last
    cell at or below l_a before it, each crossing placed sub-cell on the straight line between the two
    cells that bracket it.  The local jump (not the profile's range) makes the width independent of the
    plug's height; the crossings are those of the front's steep part when it is not monotone (an
    undershoot before a shock, a plug still rising behind it), and are defined for any plug and bubble
    (a plug barely above the threshold, whose l_b lies below it, too).

    For a front a + b tanh((z - z_0)/delta) the 10-90 % width is 2 atanh(0.8) delta = 2.197 delta.  The
    straight-line crossings make the measured width depend a little on where the front falls between cell
    centres, by O(dz^2): over a cell of offsets at most +20 % at 2 cells per 10-90 % width, 9.4 % at 3,
    5.4 % at 4, 0.9 % at 10 and 0.22 % at 20 (tests/test_diagnostics.py), and never below the exact width
    (the chords of the tanh's convex tails cross the levels farther out).  A grid-scale front (a shock the
    scheme smears over a few cells) reads as a few cells wide on every grid: its width in m halves with dz.
    """
    x = np.asarray(profile, dtype=float)
    n = x.size
    lo_f, hi_f = levels
    out = {"width": [], "width_cells": [], "position": [], "rise": [], "low": [], "high": []}
    if threshold is None:
        threshold = 0.5 * (x.min() + x.max())
    above = x > threshold
    shift = 0
    # a profile with a non-finite value has no measurable fronts (its plugs' and bubbles' extremes are undefined)
    if np.isfinite(x).all() and above.any() and not above.all():
        if periodic:
            # rotate so that index 0 is a bubble's first cell: no plug or bubble wraps, the last run is a plug,
            # and the front from it into the first bubble is the one at N (the profile is repeated once)
            shift = int(np.flatnonzero(~above & np.roll(above, 1))[0])
            x = np.roll(x, -shift)
            above = np.roll(above, -shift)
        edges = np.flatnonzero(np.diff(above.astype(np.int8))) + 1
        bounds = np.concatenate(([0], edges, [n]))
        runs = list(zip(bounds[:-1], bounds[1:]))
        if periodic:
            runs.append((runs[0][0] + n, runs[0][1] + n))
            x = np.concatenate((x, x))
        for (s0, e0), (s1, e1) in zip(runs[:-1], runs[1:]):
            if not periodic and (s0 == 0 or e1 == n):
                continue  # the plug or the bubble is cut by an end: its extreme, and so the jump, is unknown
            rise = bool(x[s1] > threshold)
            (bs, be), (ps, pe) = ((s0, e0), (s1, e1)) if rise else ((s1, e1), (s0, e0))
            lo, hi = float(x[bs:be].min()), float(x[ps:pe].max())
            l_a, l_b = lo + lo_f * (hi - lo), lo + hi_f * (hi - lo)
            # the front from the bubble's minimum to the plug's maximum, read from the bubble towards the plug
            i_lo, i_hi = bs + int(np.argmin(x[bs:be])), ps + int(np.argmax(x[ps:pe]))
            y = x[i_lo:i_hi + 1] if rise else x[i_hi:i_lo + 1][::-1]
            width = _rise_width(y, l_a, l_b)
            at = _front_crossing(x, e0 - 1, threshold)
            out["width"].append(width * dz)
            out["width_cells"].append(width)
            out["position"].append(((at + shift + 0.5) % n if periodic else at + 0.5) * dz)
            out["rise"].append(rise)
            out["low"].append(lo)
            out["high"].append(hi)
    res = {k: np.asarray(v, dtype=bool if k == "rise" else float) for k, v in out.items()}
    if periodic and res["position"].size:
        order = np.argsort(res["position"], kind="stable")
        res = {k: v[order] for k, v in res.items()}
    res["n_fronts"] = int(res["rise"].size)
    res["n_rises"] = int(res["rise"].sum())
    res["n_falls"] = res["n_fronts"] - res["n_rises"]
    return res


def _periodic(ds) -> bool:
    """Is the run's domain periodic (its case's ``domain.boundary``; periodic when the run does not say)?"""
    try:
        case = json.loads(ds.attrs.get("case_json", "") or "{}")
    except ValueError:
        case = {}
    return case.get("domain", {}).get("boundary", "periodic") == "periodic"


def pooled_fronts(profiles, dz: float, threshold: float | None = None, periodic: bool = True) -> dict:
    """The fronts of several profiles (:func:`front_widths` of each), pooled: the keys of
    :func:`front_statistics` but the verdict's (``front_grid_scale_cells``, ``fronts_grid_scale``)."""
    pooled = {True: [], False: []}
    low, high = [], []
    for prof in profiles:
        f = front_widths(prof, dz, threshold, periodic)
        for kind in pooled:
            pooled[kind].extend(f["width_cells"][f["rise"] == kind])
        low.extend(f["low"])
        high.extend(f["high"])
    med = lambda a: float(np.median(a)) if len(a) else math.nan  # noqa: E731
    out = {}
    for kind, name in ((True, "rise"), (False, "fall")):
        out[f"front_width_{name}_cells"] = med(pooled[kind])
        out[f"front_width_{name}"] = out[f"front_width_{name}_cells"] * dz
        out[f"n_fronts_{name}"] = len(pooled[kind])
    rise, fall = out["front_width_rise_cells"], out["front_width_fall_cells"]
    sharper = "fall" if (math.isnan(rise) or fall < rise) else "rise"
    out["front_sharper"] = sharper
    out["front_width_cells"] = out[f"front_width_{sharper}_cells"]
    out["front_width"] = out[f"front_width_{sharper}"]
    out["front_low"] = med(low)
    out["front_high"] = med(high)
    return out


def front_statistics(ds, field: str | None = None, last: float = 1 / 3, threshold: float | None = None,
                     periodic: bool | None = None) -> dict:
    """The fronts' widths over the last part of a run, pooled over its profiles (:func:`front_widths`).

    Parameters
    ----------
    periodic : bool, optional
        Default: the run's ``domain.boundary`` (an open tube or a window of a run: False).

    Returns
    -------
    dict
        For the rises and the falls of the indicator along z (``rise``, ``fall``): ``front_width_{kind}``
        (median width, m), ``front_width_{kind}_cells`` and ``n_fronts_{kind}`` (the fronts pooled);
        ``front_sharper`` (the kind with the smaller median), its ``front_width`` (m) and
        ``front_width_cells``; ``front_low`` and ``front_high`` (medians of the fronts' local bubble minimum
        and plug maximum); ``front_grid_scale_cells`` (:data:`GRID_SCALE_CELLS`) and ``fronts_grid_scale``
        (the sharper fronts' median under it).  Widths are NaN, and ``fronts_grid_scale`` False, without fronts.

    Notes
    -----
    In the open tube's saturated trains the rises (the plugs' upper faces: c rises down the tube) are
    steep, a few cells, and the falls behind the plugs 11-19 mm (4-6 D) on every grid (docs/plugs.md,
    *Front widths*), so a median over both kinds would mean nothing: each is reported, and the verdict is
    the sharper one's.
    Whether a front under :data:`GRID_SCALE_CELLS` is set by the grid one run cannot show; its width in m
    halving with dz on a finer grid can.
    """
    x, _ = indicator(ds, field)
    z = np.asarray(ds["z"].values, dtype=float)
    per = _periodic(ds) if periodic is None else periodic
    out = pooled_fronts(x[_last(ds, last)], float(z[1] - z[0]), threshold, per)
    out["front_grid_scale_cells"] = GRID_SCALE_CELLS
    out["fronts_grid_scale"] = bool(out["front_width_cells"] < GRID_SCALE_CELLS)
    return out


def plug_statistics(ds, field: str | None = None, last: float = 1 / 3, threshold: float | None = None) -> dict:
    """Plug counts, plug and bubble lengths, plug-to-plug spacing over the last part.

    Returns
    -------
    dict
        ``n_plugs`` (mean number per profile, rounded), ``n_plugs_mean``,
        ``plug_length_over_D``, ``bubble_length_over_D`` (means),
        ``spacing_over_D`` (mean centre-to-centre distance),
        ``spacing_std_over_D``; NaN when no plug is found.
    """
    x, _ = indicator(ds, field)
    z = np.asarray(ds["z"].values, dtype=float)
    dz = float(z[1] - z[0])
    L, D = _length(ds), _D(ds)
    counts, plugs_len, bubbles, spacing = [], [], [], []
    for i in _last(ds, last):
        plugs = detect_plugs(x[i], dz, threshold)
        counts.append(len(plugs))
        if not plugs:
            continue
        centres = np.array([p["centre"] for p in plugs])
        lengths = np.array([p["length"] for p in plugs])
        plugs_len.extend(lengths)
        gaps = np.diff(np.append(centres, centres[0] + L))
        spacing.extend(gaps)
        starts = np.array([p["start"] for p in plugs]) * dz
        stops = np.array([p["stop"] for p in plugs]) * dz
        bubbles.extend((np.append(starts[1:], starts[0] + L) - stops) % L if len(plugs) > 1 else [L - lengths[0]])
    nan = float("nan")
    mean = lambda a: float(np.mean(a)) / D if len(a) else nan  # noqa: E731
    return {
        "n_plugs": int(round(float(np.mean(counts)))) if counts else 0,
        "n_plugs_mean": float(np.mean(counts)) if counts else 0.0,
        "plug_length_over_D": mean(plugs_len),
        "bubble_length_over_D": mean(bubbles),
        "spacing_over_D": mean(spacing),
        "spacing_std_over_D": float(np.std(spacing)) / D if spacing else nan,
    }


def _best_shift(a: np.ndarray, b: np.ndarray, max_shift: float) -> float:
    """Shift s (cells, sub-cell by a parabola) with b(z) ~ a(z - s dz), |s| <= max_shift."""
    n = a.size
    fa, fb = np.fft.rfft(a - a.mean()), np.fft.rfft(b - b.mean())
    corr = np.fft.irfft(np.conj(fa) * fb, n)  # corr[s] = sum_j a_j b_{j+s}
    lags = np.arange(n)
    lags = np.where(lags > n / 2, lags - n, lags)
    # a periodic train correlates equally well at every multiple of its
    # wavelength: search only within half a wavelength of zero
    j = int(np.argmax(np.where(np.abs(lags) <= max_shift, corr, -np.inf)))
    y0, y1, y2 = corr[j - 1], corr[j], corr[(j + 1) % n]
    den = y0 - 2 * y1 + y2
    frac = 0.5 * (y0 - y2) / den if den != 0 else 0.0
    s = j + frac
    return s - n if s > n / 2 else s


def celerity_xcorr(ds, field: str | None = None, last: float = 1 / 3) -> float:
    """Pattern speed from the cross-correlation of consecutive profiles, m/s (+ down).

    Notes
    -----
    The shift between two stored profiles is searched within half the
    dominant wavelength (a periodic train looks the same one wavelength on),
    so the answer is right only while the pattern moves less than half a
    wavelength between outputs (choose ``output.interval`` accordingly).
    """
    x, _ = indicator(ds, field)
    t = np.asarray(ds["time"].values, dtype=float)
    dz = float(ds["z"].values[1] - ds["z"].values[0])
    idx = _last(ds, last)
    half = 0.5 * spectrum_wavelength(ds, field, last)["wavelength"] / dz
    shifts = [_best_shift(x[i], x[j], half) * dz for i, j in zip(idx[:-1], idx[1:])]
    return float(np.sum(shifts) / (t[idx[-1]] - t[idx[0]]))


def celerity_phase(ds, field: str | None = None, last: float = 1 / 3, mode: int | None = None) -> float:
    """Phase speed of the dominant Fourier mode over the last part, m/s (+ down).

    A profile f(z - c t) has rfft coefficients ~ exp(-i k c t): c = -(d phase/dt)/k,
    from a least-squares line through the unwrapped phase.
    """
    x, _ = indicator(ds, field)
    if mode is None:
        mode = spectrum_wavelength(ds, field, last)["mode"]
    idx = _last(ds, last)
    t = np.asarray(ds["time"].values, dtype=float)[idx]
    if mode == 0:  # a profile without variation has no phase to follow
        return math.nan
    phase = np.unwrap(np.angle(np.fft.rfft(x[idx], axis=1)[:, mode]))
    k = 2.0 * np.pi * mode / _length(ds)
    slope = np.polyfit(t, phase, 1)[0]
    return float(-slope / k)


def growth_rate(ds, field: str | None = None, window: tuple[float, float] | None = None) -> float:
    """Exponential growth rate of the rms amplitude, 1/s (least squares on log rms).

    window : (t0, t1), optional
        Fit interval, s; default: the first half of the run.
    """
    t = np.asarray(ds["time"].values, dtype=float)
    rms = amplitude(ds, field)["rms"]
    if window is None:
        window = (t[0], t[0] + 0.5 * (t[-1] - t[0]))
    sel = (t >= window[0]) & (t <= window[1]) & (rms > 0)
    return float(np.polyfit(t[sel], np.log(rms[sel]), 1)[0])


#: independent samples (the last part over the rms's integrated correlation time) up to which the
#: fluctuation counts as unresolved by :func:`saturation` (no sampling allowance), and from
#: which it counts as resolved (the full allowance); linear in between
MIN_INDEPENDENT = 14.0
#: fewest stored times in the examined part for any verdict but "not saturated"
MIN_SAMPLES = 9
FULL_INDEPENDENT = 24.0


def _integrated_time(x) -> float:
    """Integrated autocorrelation time of a series, in samples (>= 1).

    tau = 1 + 2 sum_{k=1}^{M} rho_k with the biased sample autocorrelation rho_k
    and Sokal's self-consistent window: the smallest M with M >= 5 tau(M).
    When no such M exists (the series is correlated over its whole length) the
    answer is the series' length: it holds one independent sample.

    ``x`` may also be a list of segments (zero-mean residuals of one signal):
    their lag products are pooled, lag by lag, over the pairs inside each
    segment, so that no lag straddles a junction between two segments; the
    answer is then bounded by the longest segment.
    """
    segs = [np.asarray(x, dtype=float)] if isinstance(x, np.ndarray) else [np.asarray(a, dtype=float) for a in x]
    if len(segs) == 1:
        segs = [segs[0] - segs[0].mean()]
    n = sum(a.size for a in segs)
    m = max((a.size for a in segs), default=0)
    var = sum(float(a @ a) for a in segs) / n if n else 0.0
    if m < 4 or var <= 0.0:
        return 1.0
    acov = np.zeros(m)
    for a in segs:
        f = np.fft.rfft(a, 2 * a.size)
        acov[:a.size] += np.fft.irfft(f * np.conj(f), 2 * a.size)[:a.size]
    rho = acov / (var * n)
    taus = 1.0 + 2.0 * np.cumsum(rho[1:])
    ok = np.nonzero(np.arange(1, m) >= 5.0 * taus)[0]
    tau = float(taus[ok[0]]) if ok.size else float(m)
    return min(max(tau, 1.0), float(m))


def saturation(ds, field: str | None = None, last: float = 1 / 3, rtol: float = 0.05, nsigma: float = 2.0) -> dict:
    """Is the amplitude statistically stationary over the last part of the run?

    Parameters
    ----------
    field : {"c", "v", "p"} or None
        The plug indicator (:func:`indicator`).
    last : float
        Fraction of the run examined (its end).
    rtol : float
        Relative change of the rms amplitude accepted as stationary.
    nsigma : float
        Allowance for the sampling error of the statistics, in standard errors.

    Returns
    -------
    dict
        ``saturated`` (bool), ``amplitude`` (mean rms over the last part),
        ``window_means`` (3,), ``window_spread`` (max - min of the window
        means over their mean), ``trend`` (fitted relative change of the rms
        over the last part); and the sampling statistics: ``fluctuation``
        (standard deviation of the rms about the fitted line, relative),
        ``correlation_time`` (its integrated autocorrelation time, s),
        ``n_independent`` (n_eff: the last part's length over it),
        ``allowance_weight`` (w in [0, 1], below), ``resolved`` (w = 1),
        ``window_mean_error`` and ``trend_error`` (the standard errors s_w,
        s_b of a window mean and of the trend, relative), ``spread_tolerance``
        and ``trend_tolerance`` (the bounds used).

    Notes
    -----
    The last part is cut into three equal windows (by stored times).  A
    saturated train's rms r(t) fluctuates (plugs passing, coarsening events),
    so the window means and the straight-line trend are estimates with a
    sampling error, and a fixed tolerance on them makes the verdict depend on
    how often the run is stored.  The criterion therefore compares each
    statistic with ``rtol`` plus its own standard error:

    - the residuals e about the least-squares line a + b t, less their mean
      in each window, pooled over the three windows, have the standard
      deviation sigma and the integrated autocorrelation time tau_int
      (samples, :func:`_integrated_time`, lags within a window only), so the
      last part's n samples hold n_eff = n / tau_int independent ones.  A
      change between windows (a merger of plugs, a jump) is thus not read as
      fluctuation, which would widen the bounds by the change's own size;
    - a window mean (n/3 samples) has the standard error
      s_w = sigma sqrt(3 tau_int / n) / <r>; the spread of three such means
      (their range) stays below 3.31 s_w with 95 % probability, the
      allowance used is ``nsigma`` * 1.655 s_w (3.31 s_w at nsigma = 2);
    - the relative trend b T / <r> has the standard error
      s_b = sigma sqrt(tau_int / sum (t_i - t_mean)^2) T / <r>.

    The run is saturated when the last part holds at least
    :data:`MIN_SAMPLES` (9) stored times, <r> > 0,
    ``window_spread < rtol + w * nsigma * 1.655 * s_w`` and
    ``|trend| < rtol + w * nsigma * s_b``: the data show no change larger
    than ``rtol`` beyond their sampling error.  The allowance is granted as
    far as the fluctuation is resolved in time: w = 0 for
    n_eff <= :data:`MIN_INDEPENDENT` (14), w = 1 for n_eff >=
    :data:`FULL_INDEPENDENT` (24, each window then holds 8 correlation
    times), linear in between (so that a small change in the estimated n_eff
    moves the bounds a little, not by the whole allowance).  A smooth
    residual (an amplitude still growing, or overshooting, about the line)
    reads as 11.5-13.5 independent samples with this estimator
    (exponentials, logistics and a sine hump over the last part): w = 0, and
    the plain bounds ``rtol`` apply, as they do to a noise-free amplitude.

    Both standard errors are properties of the signal, not of its sampling:
    storing a resolved fluctuation more often raises tau_int in proportion
    and leaves n_eff alone.  A fluctuation faster than the output interval is
    sampled as independent values (tau_int = 1), which the errors include
    too; one aliased to a period as long as a window cannot be told from a
    slow change and is not saturated.  tau_int is estimated within the
    windows, and is biased low when they hold few correlation times (an
    Ornstein-Uhlenbeck rms with correlation time 0.08 s, 4 s examined, stored
    every 0.01 s, 40 realisations: median 0.082 s, range 0.037-0.14 s,
    against the exact 0.160 s), which makes the allowance
    smaller, i.e. the verdict stricter; with fluctuations slower than ~1/10
    of a window the verdict is a property of the realisation (run longer).
    """
    t = np.asarray(ds["time"].values, dtype=float)
    rms = amplitude(ds, field)["rms"]
    idx = _last(ds, last)
    parts = np.array_split(idx, 3) if idx.size >= 3 else [idx]
    means = np.array([rms[p].mean() for p in parts])
    level = float(rms[idx].mean())
    if level <= 0:
        return {"saturated": False, "amplitude": level, "window_means": means.tolist(), "window_spread": math.inf,
                "trend": math.inf, "fluctuation": 0.0, "correlation_time": 0.0, "n_independent": 0.0,
                "resolved": False, "allowance_weight": 0.0, "window_mean_error": 0.0, "trend_error": 0.0,
                "spread_tolerance": rtol, "trend_tolerance": rtol}
    spread = float((means.max() - means.min()) / level)
    ts, rs = t[idx], rms[idx]
    span = float(ts[-1] - ts[0])
    slope, intercept = np.polyfit(ts, rs, 1) if idx.size >= 2 else (0.0, level)
    trend = float(slope * span / level)
    # The standard errors come from the residual about the line less each
    # window's mean, so that a change between windows (a plug merger, a jump) is
    # not counted as fluctuation, which would widen the bounds by the change's
    # own size.  The weight takes the longer of the two correlation times: a
    # smooth residual about the line (still growing, overshooting) reads as few
    # independent samples there, and a change inside a window in the other.
    line = rs - (slope * ts + intercept)
    resid = [line[k] - line[k].mean() for k in np.array_split(np.arange(idx.size), len(parts))]
    n = idx.size
    sigma = float(math.sqrt(sum(float(e @ e) for e in resid) / n))
    tau = _integrated_time(resid)
    n_eff = n / max(tau, _integrated_time(line))
    weight = min(1.0, max(0.0, (n_eff - MIN_INDEPENDENT) / (FULL_INDEPENDENT - MIN_INDEPENDENT)))
    s_w = s_b = 0.0
    if sigma > 0:
        s_w = sigma * math.sqrt(3.0 * tau / n) / level
        s_b = sigma * math.sqrt(tau / float(((ts - ts.mean()) ** 2).sum())) * span / level
    spread_tol = rtol + weight * nsigma * 1.655 * s_w
    trend_tol = rtol + weight * nsigma * s_b
    dt = span / (n - 1) if n > 1 else 0.0
    return {
        "saturated": bool(n >= MIN_SAMPLES and spread < spread_tol and abs(trend) < trend_tol),
        "amplitude": level,
        "window_means": means.tolist(),
        "window_spread": spread,
        "trend": trend,
        "fluctuation": sigma / level,
        "correlation_time": tau * dt,
        "n_independent": float(n_eff),
        "resolved": bool(weight == 1.0),
        "allowance_weight": weight,
        "window_mean_error": s_w,
        "trend_error": s_b,
        "spread_tolerance": spread_tol,
        "trend_tolerance": trend_tol,
    }


def _gamma(ds) -> float:
    try:
        case = tomllib.loads(ds.attrs.get("case_text", "") or "")
    except tomllib.TOMLDecodeError:
        case = {}
    return float(case.get("physics", {}).get("gamma", PARAMETERS["physics"]["gamma"].default))


def conservation(ds) -> dict:
    """Drifts of the conserved or held quantities over the run (relative to t = 0).

    Returns
    -------
    dict
        ``flux_drift``: max |<c v>(t) - <c v>(0)|/<c v>(0) (the mean grain
        flux; <v> for the frozen-c model); ``flux``: <c v> at the last time,
        m/s; ``grain_mass_drift``: max |<c>(t) - <c>(0)|/<c>(0) (variable c
        only); ``air_mass_drift``: the same for <(1-c)(1+p)^(1/gamma)>.
    """
    v = np.asarray(ds["v"].values, dtype=float)
    out = {}
    if "c" in ds:
        c = np.asarray(ds["c"].values, dtype=float)
        flux = (c * v).mean(axis=1)
        mass = c.mean(axis=1)
        out["grain_mass_drift"] = float(np.abs(mass - mass[0]).max() / mass[0])
        if "p" in ds:
            p = np.asarray(ds["p"].values, dtype=float)
            air = ((1.0 - c) * (1.0 + p) ** (1.0 / _gamma(ds))).mean(axis=1)
            out["air_mass_drift"] = float(np.abs(air - air[0]).max() / air[0])
    else:
        flux = v.mean(axis=1)
    out["flux"] = float(flux[-1])
    out["flux_drift"] = float(np.abs(flux - flux[0]).max() / abs(flux[0]))
    return out


def summary(ds, field: str | None = None, last: float = 1 / 3, threshold: float | None = None,
            min_amplitude: float = PATTERN_THRESHOLD, periodic: bool | None = None) -> dict:
    """Every plug-train statistic of a run (the JSON of ``granpde plugs``).

    ``periodic``: whether the profiles are periodic for the front widths (default: the run's
    ``domain.boundary``; a window of a run is not).

    Keys
    ----
    ``wavelength_over_D`` (spectrum), ``wavelength_spacing_over_D`` (mean
    plug spacing), ``celerity`` (m/s, + down, cross-correlation),
    ``celerity_phase``, ``celerity_over_v0``, ``saturated``, ``amplitude``
    (mean rms of the indicator over the last part), ``amplitude_window_spread``,
    ``amplitude_trend`` and their bounds ``amplitude_spread_tolerance``,
    ``amplitude_trend_tolerance``, ``amplitude_fluctuation``,
    ``amplitude_correlation_time`` (:func:`saturation`), ``n_plugs``, plug and
    bubble lengths, indicator range, the fronts' widths and the resolution verdict
    (``front_width``, ``front_width_cells``, ``fronts_grid_scale``, ...: :func:`front_statistics`),
    conservation drifts, ``t_final``.
    """
    x, name = indicator(ds, field)
    spec = spectrum_wavelength(ds, name, last)
    plugs = plug_statistics(ds, name, last, threshold)
    sat = saturation(ds, name, last)
    idx = _last(ds, last)
    out = {
        "field": name,
        "t_final": float(ds["time"].values[-1]),
        "last_fraction": last,
        "wavelength_over_D": spec["wavelength_over_D"],
        "wavelength_centroid_over_D": spec["centroid_over_D"],
        "wavelength_spacing_over_D": plugs["spacing_over_D"],
        "mode": spec["mode"],
        "celerity": celerity_xcorr(ds, name, last),
        "celerity_phase": celerity_phase(ds, name, last, spec["mode"]),
        "saturated": sat["saturated"],
        "amplitude": sat["amplitude"],
        "amplitude_window_spread": sat["window_spread"],
        "amplitude_trend": sat["trend"],
        "amplitude_spread_tolerance": sat["spread_tolerance"],
        "amplitude_trend_tolerance": sat["trend_tolerance"],
        "amplitude_fluctuation": sat["fluctuation"],
        "amplitude_correlation_time": sat["correlation_time"],
        "n_plugs": plugs["n_plugs"],
        "plug_length_over_D": plugs["plug_length_over_D"],
        "bubble_length_over_D": plugs["bubble_length_over_D"],
        "spacing_std_over_D": plugs["spacing_std_over_D"],
        "indicator_min": float(x[idx].min()),
        "indicator_max": float(x[idx].max()),
    }
    if "v0" in ds.attrs:
        out["celerity_over_v0"] = out["celerity"] / float(ds.attrs["v0"])
    L, D = _length(ds), _D(ds)
    m = spec["mode"]
    out["length_over_D"] = L / D
    # lambda can only be L/m: its neighbours on the grid of possible values bound what is measured
    out["wavelength_longer_over_D"] = L / (m - 1) / D if m > 1 else math.inf
    out["wavelength_shorter_over_D"] = L / (m + 1) / D
    out["relative_amplitude"] = float(relative_amplitude(ds, name)[idx].mean())
    out["pattern"] = has_pattern(ds, name, last, min_amplitude)
    out.update(front_statistics(ds, name, last, threshold, periodic))
    out.update(conservation(ds))
    return out


def mode_growth(ds, field: str | None = None, window: tuple[float | None, float | None] | None = None,
                modes: int = 3, linear_fraction: float = 0.1) -> dict:
    """Growth rate and celerity of the dominant Fourier modes of a run, with linear theory.

    Each mode's complex amplitude u^_m(t) = 2 rfft(u)/N (k = 2 pi m/L) is fitted
    by ``a0 exp(-i omega t)`` (:func:`granpde.analysis.verify.fit_exponential`):
    omega_i is its growth rate, omega_r/k its phase speed (+ down).

    Parameters
    ----------
    field : {"c", "p", "v"}, optional
        Default: c if the run has it, else p.
    window : (t0, t1), optional
        Fit interval, s; default: from the start until the rms of the field
        first exceeds ``linear_fraction`` of its largest value (the linear
        regime), or the whole run if that leaves fewer than 4 samples.
    modes : int
        Number of modes, the strongest at the end of the window.

    Returns
    -------
    dict
        ``field``, ``window`` (s), ``modes``: list of dicts with ``m``, ``kD``,
        ``wavelength_over_D``, ``growth`` (rad/s), ``growth_error``,
        ``growth_td`` (omega_i t_d), ``celerity`` (m/s), and when the run
        holds its case, ``growth_semidiscrete`` and ``growth_continuous``
        (the fastest branch of linear theory at that k).
    """
    from .verify import fit_exponential

    field = field or ("c" if "c" in ds else "p")
    if field not in ds:
        raise KeyError(f"the run has no field {field!r}")
    t = np.asarray(ds["time"].values, dtype=float)
    x = np.asarray(ds[field].values, dtype=float)
    x = x - x.mean(axis=1, keepdims=True)
    uh = 2.0 * np.fft.rfft(x, axis=1) / x.shape[1]
    if window is None:
        rms = x.std(axis=1)
        late = np.flatnonzero(rms > linear_fraction * rms.max())
        t1 = t[late[0]] if late.size and late[0] >= 3 else t[-1]
        window = (t[0], t1)
    lo = t[0] if window[0] is None else window[0]
    hi = t[-1] if window[1] is None else window[1]
    sel = np.flatnonzero((t >= lo) & (t <= hi))
    if sel.size < 4:
        raise ValueError(f"growth: the window {lo:g}..{hi:g} s holds {sel.size} stored times; at least 4 are needed")
    L, D = _length(ds), _D(ds)
    strength = np.abs(uh[sel[-1], 1:])
    picks = 1 + np.argsort(-strength)[:modes]
    theory = _theory(ds, 2 * np.pi * picks / L)
    out = []
    for j, m in enumerate(picks):
        omega, err = fit_exponential(t[sel], uh[sel, m])
        k = 2 * np.pi * m / L
        row = {
            "m": int(m),
            "kD": k * D,
            "wavelength_over_D": L / m / D,
            "growth": omega.imag,
            "growth_error": err.imag,
            "celerity": omega.real / k,
        }
        if "t_d" in ds.attrs:
            row["growth_td"] = omega.imag * float(ds.attrs["t_d"])
        if theory is not None:
            row["growth_semidiscrete"] = float(theory[0][j])
            row["growth_continuous"] = float(theory[1][j])
        out.append(row)
    return {"field": field, "window": [float(t[sel[0]]), float(t[sel[-1]])], "samples": int(sel.size), "modes": out}


# ------------------------------------------------------------ weight shares
def _run_case(ds):
    """The run's own :class:`granpde.Case` (from its ``case_json`` attribute)."""
    from ..case import Case

    return Case(json.loads(ds.attrs["case_json"]), text=ds.attrs.get("case_text", ""), name=ds.attrs.get("case_name", "case"))


def _d1(x: np.ndarray, dz: float, scheme: str, periodic: bool) -> np.ndarray:
    """d/dz along the last axis: the model's d1 on the periodic domain (centred, or spectral for
    ``numerics.scheme = "spectral"``); in the open tube ``np.gradient`` (one-sided at the two end cells,
    where the model reads its ghost cells instead)."""
    from .. import stencils

    if not periodic:
        return np.gradient(x, dz, axis=-1)
    n = x.shape[-1]
    rows = np.ascontiguousarray(x.reshape(-1, n))
    if scheme == "spectral":
        out = [stencils.spectral_d1_hat.py_func(np.fft.rfft(r), n, dz) for r in rows]
    else:
        out = [stencils.d1_centred.py_func(r, dz) for r in rows]
    return np.array(out).reshape(x.shape)


def weight_support(ds, case=None, times=None) -> dict:
    """The force per unit volume with which the air and the wall hold the grains up, cell by cell.

    Evaluated by the closure's own kernels (:mod:`granpde.closures`), so every option of the case
    follows: the family's ``pressure_gradient`` term (with the periodic scene's imposed mean gradient,
    ``physics.air_weight_share`` or ``physics.air_lag``, which the stored pressure P_0 (1 + p) leaves out)
    and its ``wall_stress`` term (wall exponent, the share 1 - phi, the plug-length factor E[.] constant
    or spectral, the paper family's sign and coefficient conventions), each with its weight; a term the
    case switches off holds nothing.

    Parameters
    ----------
    ds : xarray.Dataset
        A run (``v``, ``p`` or ``pressure`` [, ``c``] on ``(time, z)``).
    case : granpde.Case, optional
        The run's case (default: its ``case_json`` attribute).
    times : slice or index array, optional
        The stored times to use (default: all).

    Returns
    -------
    dict
        ``air`` = P_z, ``wall`` = tau_w-like support (both Pa/m, + up, i.e. against the fall), and
        ``weight`` = rho_s c g, on (time, z); ``c``: the compactness (c_0 for the frozen-c model).
        The support of a term is -rho_s c times its contribution to v_t.
    """
    from .. import closures as C
    from .. import stencils

    case = _run_case(ds) if case is None else case
    times = slice(None) if times is None else times
    ph = case.physics
    fam = C.family(case)
    prm = C.constants(case)
    v = np.asarray(ds["v"].values, dtype=float)[times]
    if "p" in ds:
        p = np.asarray(ds["p"].values, dtype=float)[times]
    else:
        p = np.asarray(ds["pressure"].values, dtype=float)[times] / ph.p_atm - 1.0
    rows = [p, v]
    if "c" in fam.fields:
        rows.append(np.asarray(ds["c"].values, dtype=float)[times])
    u = np.stack(rows)
    c = u[C.I_C] if "c" in fam.fields else np.full(v.shape, ph.compactness)
    dz = case.dz
    periodic = case.domain.boundary == "periodic"
    d1 = np.zeros_like(u)
    mult = stencils.decay_multiplier(ph.plug_length_a, v.shape[-1], dz)  # the model's multiplier
    density = ph.grain_density * c
    out = {"air": np.zeros_like(v), "wall": np.zeros_like(v), "weight": density * ph.gravity, "c": c}
    for term in fam.terms:
        part = {"pressure_gradient": "air", "wall_stress": "wall"}.get(term.name)
        if part is None:
            continue
        for kind, row in term.needs:
            if kind != "d1":
                raise NotImplementedError(f"weight_support: term {term.name} reads {kind}")
            d1[row] = _d1(u[row], dz, case.numerics.scheme, periodic)
        f = term.kernel.py_func(u, d1, d1, d1, prm)
        if term.filtered:  # E[.] as the Fourier multiplier exp(-a|k|), profile by profile
            f = np.array([stencils.apply_multiplier.py_func(np.ascontiguousarray(r), mult) for r in f])
        if term.weight is not None:
            f = term.weight.py_func(u, prm) * f
        out[part] = out[part] - density * f
    return out


def weight_shares(ds, case=None, times=None, cells=None) -> dict:
    """The shares of the grains' weight carried by the air-pressure gradient and by the wall stress.

    From :func:`weight_support` (the closure's own kernels): over the selected times and cells,
    sum(P_z)/sum(rho_s c g) and sum(tau_w)/sum(rho_s c g), overall, in the plugs (c > c_0) and in the
    bubbles (c < c_0).  On the uniform state of a case whose air carries phi of the weight
    (``Case.air_weight_share``) they are phi and (1 - phi) E, E the constant plug-length factor on the wall
    stress (1 unless ``physics.plug_length_a`` > 0).

    Parameters
    ----------
    ds, case, times
        As :func:`weight_support`.
    cells : bool array or index array over z, optional
        The cells to count (default: all).

    Returns
    -------
    dict
        ``{"all" | "plugs" | "bubbles": {"air": float, "wall": float, "cells": int}}``, ``cells`` the
        number of (time, z) samples in the part; a part with no samples has NaN shares.
    """
    case = _run_case(ds) if case is None else case
    s = weight_support(ds, case, times)
    air, wall, weight, c = s["air"], s["wall"], s["weight"], s["c"]
    if cells is not None:
        air, wall, weight, c = (x[:, cells] for x in (air, wall, weight, c))
    c0 = case.physics.compactness
    out = {}
    for name, m in (("all", np.ones(c.shape, bool)), ("plugs", c > c0), ("bubbles", c < c0)):
        n = int(m.sum())
        w = weight[m].sum()
        out[name] = {"air": float(air[m].sum() / w) if n else math.nan,
                     "wall": float(wall[m].sum() / w) if n else math.nan, "cells": n}
    return out


def _theory(ds, k):
    """Fastest-branch omega_i (semi-discrete, continuous) of the run's own case at ``k``, or None."""
    from .. import linear
    from ..case import Case

    try:
        values = json.loads(ds.attrs["case_json"])
        case = Case(values, text=ds.attrs.get("case_text", ""), name=ds.attrs.get("case_name", "case"))
    except (KeyError, ValueError, TypeError):
        return None
    return tuple(linear.dispersion(case, k, discrete=d)[0].imag.max(axis=0) for d in (True, False))
