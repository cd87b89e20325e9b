"""Regime map of the plug-train closure from its linear theory.

For every point of a grid of case parameters (grain and tube diameters, flow
rate, compactness, closure constants) this module finds the fastest-growing
mode of :func:`granpde.linear.matrix` -- the same linearisation of the running
kernels that ``granpde dispersion`` uses -- and records its wavelength, growth
rate, celerity and unstable band, plus the flow rate W_c at which the
celerity changes sign.  Celerity is the phase speed omega_r/k of the fastest
mode in the laboratory frame, positive downwards (with the grains).

The kinematic-wave speed of the plug-train closure, where Darcy diffusion
slaves the air (B_1 k^2 much faster than the wave), follows from the
quasi-steady balance of gravity, wall stress tau_w ~ |v|^m c^n and the air's
Darcy drag Lambda v~ on the grains::

    c_kin = v_0 - (n - 1) g / (m g/v_0 + Lambda),
    Lambda = mu_a / (rho_s c_0 K(c_0)),  K(c) = (1-c)^3 d^2 / (180 c^2),

(m = 2).  In the opposite limit (k -> 0, B_1 k^2 slower than the wave) the air
moves with the grains, there is no drag, and c_kin -> v_0 (1 - (n-1)/m).
With a share phi of the weight carried by a mean air-pressure gradient
(``physics.air_weight_share``) the slaved speed becomes::

    c_kin = v_0 - g [(1-phi)(n-1) + phi (1+2c_0)/(1-c_0)] / ((1-phi) m g/v_0 + Lambda):

a denser region is supported less per grain by the mean gradient but sees
a lower permeability K(c), hence a steeper gradient; the second wins.
:func:`kinematic_speed` gives both; ``tests`` check them against the linear
module.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from .. import linear
from ..case import NoBasicState

__all__ = [
    "DEFAULT_KD",
    "kinematic_speed",
    "fastest",
    "zero_celerity_flow_rate",
    "regime_map",
    "MAP_VARIABLES",
]

#: kD grid of the coarse search (log-spaced: the fastest mode spans decades)
DEFAULT_KD = np.geomspace(0.005, 40.0, 400)

#: output variable -> (units, long_name)
MAP_VARIABLES = {
    "lambda_over_D": ("1", "wavelength of the fastest-growing mode over D (NaN: no growing mode)"),
    "kD": ("1", "wavenumber of the fastest-growing mode times D"),
    "growth": ("s-1", "growth rate omega_i of the fastest-growing mode (<= 0: stable)"),
    "celerity": ("m s-1", "phase speed omega_r/k of the fastest mode, positive downwards"),
    "celerity_over_v0": ("1", "celerity of the fastest mode over the basic grain speed v_0"),
    "band_kD_low": ("1", "lower edge kD of the unstable band holding the fastest mode"),
    "band_kD_high": ("1", "upper edge kD of the unstable band holding the fastest mode"),
    "at_edge": ("1", "1 when the maximum growth lies at an end of the kD search grid"),
    "v0": ("m s-1", "basic grain speed v_0"),
    "Lambda": ("s-1", "Darcy drag rate mu_a/(rho_s c_0 K(c_0)) of the air on the grains"),
    "c_kin_over_v0": ("1", "kinematic-wave speed over v_0, with the Darcy drag (air slaved)"),
}
#: over the axes other than the flow rate's, when the flow rate is an axis
W_C = {"W_c": ("kg s-1", "flow rate where the fastest mode's celerity turns non-negative")}


def kinematic_speed(case, m: float = 2.0) -> dict:
    """Kinematic-wave speeds of the plug-train closure at the basic state.

    Parameters
    ----------
    case : granpde.Case
        A ``plug_train`` case (its wall exponent n, grains, air, flow rate).
    m : float
        Power of v in the wall stress (2 in the closure).

    Returns
    -------
    dict
        ``Lambda`` (1/s), ``c_kin`` (m/s, air slaved by Darcy diffusion),
        ``c_kin_free`` (m/s, k -> 0: the air moves with the grains),
        ``n_down``: the wall exponent below which c_kin > 0 (waves move down),
        ``v0`` (m/s).
    """
    ph = case.physics
    c0, g, v0, n, phi = ph.compactness, ph.gravity, case.v0, ph.wall_exponent, case.air_weight_share
    lam = case.darcy_drag
    # the air's share: denser grains feel less support per grain (+phi g c~/c_0) and see a lower
    # permeability, hence a steeper gradient (phi g (c_0 K'/K) c~/c_0): together -(1+2c_0)/(1-c_0)
    air = (1.0 + 2.0 * c0) / (1.0 - c0)
    wall = 1.0 - phi
    return {
        "v0": v0,
        "Lambda": lam,
        "c_kin": v0 - g * (wall * (n - 1.0) + phi * air) / (m * wall * g / v0 + lam),
        "c_kin_free": v0 * (1.0 - (n - 1.0) / m) if phi == 0 else math.nan,
        "n_down": 1.0 + m + (lam * v0 / g - phi * air) / wall,
    }


def _top_branch(model, k):
    """omega (complex, rad/s) of the fastest-growing branch at each k: one linearisation, one eig."""
    lam = np.linalg.eigvals(linear.matrix(model, k))
    top = lam[np.arange(lam.shape[0]), np.argmax(lam.real, axis=1)]
    return 1j * top


def _edge(kD, g, i, j):
    """kD where g crosses zero between samples i and j (linear in log kD)."""
    x0, x1 = math.log(kD[i]), math.log(kD[j])
    return math.exp(x0 + (x1 - x0) * g[i] / (g[i] - g[j]))


def fastest(case, kD=DEFAULT_KD) -> dict:
    """The fastest-growing mode of a case, found on a log-spaced kD grid.

    The maximum is refined by parabolas in log k through the three samples
    around it (growth rate and frequency); band edges are interpolated linearly in
    log kD between the samples that bracket them.

    Parameters
    ----------
    case : granpde.Case
    kD : array_like
        Increasing positive sample wavenumbers times D.

    Returns
    -------
    dict
        ``lambda_over_D``, ``kD``, ``growth`` (1/s), ``celerity`` (m/s),
        ``celerity_over_v0``, ``band_kD_low``, ``band_kD_high``, ``at_edge``
        (bool), ``v0``; NaN for the mode's entries when nothing grows.  A band
        still open at an end of the grid reports that end (``kD[0]`` or
        ``kD[-1]``) as its edge.
    """
    model = linear.LinearisedCase(case)
    D = case.D
    kD = np.asarray(kD, dtype=float)
    omega = _top_branch(model, kD / D)
    g = omega.imag
    i = int(np.argmax(g))
    out = {"v0": case.v0, "growth": float(g[i]), "at_edge": bool(i in (0, kD.size - 1))}
    nan = dict.fromkeys(("lambda_over_D", "kD", "celerity", "celerity_over_v0", "band_kD_low", "band_kD_high"), math.nan)
    if g[i] <= 0.0:
        out.update(nan)
        return out
    kbest, w = float(kD[i]), complex(omega[i])
    if not out["at_edge"]:
        # parabolas in log k through the three samples around the maximum
        x = np.log(kD[i - 1 : i + 2] / kD[i])
        pg = np.polyfit(x, g[i - 1 : i + 2], 2)
        xb = float(np.clip(-pg[1] / (2 * pg[0]), x[0], x[2])) if pg[0] < 0 else 0.0
        kbest = kD[i] * math.exp(xb)
        w = complex(np.polyval(np.polyfit(x, omega[i - 1 : i + 2].real, 2), xb), np.polyval(pg, xb))
    lo, hi = i, i
    while lo > 0 and g[lo - 1] > 0:
        lo -= 1
    while hi < kD.size - 1 and g[hi + 1] > 0:
        hi += 1
    cel = w.real / (kbest / D)
    out.update(
        lambda_over_D=float(2.0 * math.pi / kbest),
        kD=float(kbest),
        growth=float(w.imag),
        celerity=float(cel),
        celerity_over_v0=float(cel / case.v0),
        band_kD_low=float(_edge(kD, g, lo - 1, lo)) if lo > 0 else float(kD[0]),
        band_kD_high=float(_edge(kD, g, hi, hi + 1)) if hi < kD.size - 1 else float(kD[-1]),
    )
    return out


def zero_celerity_flow_rate(case, W_low: float, W_high: float, kD=DEFAULT_KD, samples: int = 13,
                            xtol: float = 1e-6) -> float:
    """The flow rate W_c (kg/s) in [W_low, W_high] where the fastest mode's celerity turns non-negative.

    The celerity is sampled at ``samples`` log-spaced flow rates; the first
    sign change from negative to non-negative (between growing modes) is
    refined by Brent's method.  NaN when there is none.  Flow rates with no
    basic state (``physics.air_lag``: phi >= 1) count as no growing mode.
    """
    from scipy.optimize import brentq

    def cel(W):
        try:
            at = case.with_overrides({"physics.mass_flow_rate": float(W)})
        except NoBasicState:
            # no basic state at this W (physics.air_lag: the air's counterflow would lift the grains)
            return math.nan
        return fastest(at, kD)["celerity"]

    W = np.geomspace(W_low, W_high, samples)
    c = [cel(w) for w in W]
    for i in range(samples - 1):
        if math.isfinite(c[i]) and math.isfinite(c[i + 1]) and c[i] < 0 <= c[i + 1]:
            if c[i + 1] == 0:
                return float(W[i + 1])
            return brentq(cel, W[i], W[i + 1], xtol=xtol * W[i])
    return math.nan


def _crossings(W, cel):
    """First W where cel changes sign from < 0 to >= 0 along W (linear interpolation), else NaN."""
    for i in range(len(W) - 1):
        a, b = cel[i], cel[i + 1]
        if math.isfinite(a) and math.isfinite(b) and a < 0 <= b:
            return W[i] + (W[i + 1] - W[i]) * (-a) / (b - a)
    return math.nan


def regime_map(base, axes: dict, kD=DEFAULT_KD, progress=None):
    """Fastest mode over the full grid of ``axes``, as an :class:`xarray.Dataset`.

    Parameters
    ----------
    base : granpde.Case
        A ``plug_train`` case; every axis overrides one of its keys.
    axes : dict
        ``{"section.key": values}``; each becomes a dimension named after the
        key (``physics.grain_diameter`` -> ``grain_diameter``).  Boolean keys
        (``terms.grain_stress``) are stored as 0/1.  When
        ``physics.mass_flow_rate`` is an axis, ``W_c`` (kg/s, the flow rate
        where the celerity first turns from negative to non-negative,
        interpolated on the W grid; NaN when it does not) is added over the
        other axes.  With ``physics.air_lag`` the points where the air's
        counterflow would carry all the weight (phi >= 1: no basic state) are NaN.
    kD : array_like
        Search grid of :func:`fastest`.
    progress : callable, optional
        ``progress(done, total)`` after each point.

    Returns
    -------
    xarray.Dataset
    """
    import xarray as xr

    from .. import io

    keys = list(axes)
    names = [k.split(".", 1)[1] for k in keys]
    values = [list(axes[k]) for k in keys]
    shape = tuple(len(v) for v in values)
    data = {name: np.full(shape, np.nan) for name in MAP_VARIABLES}
    total = int(np.prod(shape))
    for done, idx in enumerate(itertools.product(*(range(n) for n in shape)), 1):
        try:
            case = base.with_overrides({k: values[a][i] for a, (k, i) in enumerate(zip(keys, idx))})
        except NoBasicState:
            # no basic state here (physics.air_lag: the air's counterflow would lift the grains): NaN
            if progress is not None:
                progress(done, total)
            continue
        res = fastest(case, kD)
        res.update(kinematic_speed(case))
        res["c_kin_over_v0"] = res["c_kin"] / res["v0"]
        for name in MAP_VARIABLES:
            data[name][idx] = float(res[name])
        if progress is not None:
            progress(done, total)
    coords = {name: (name, *io.key_coordinate(key, vals)) for key, name, vals in zip(keys, names, values)}
    ds = xr.Dataset(io.table_variables(MAP_VARIABLES, names, data), coords=coords)
    if "physics.mass_flow_rate" in keys:
        w_dim = names[keys.index("physics.mass_flow_rate")]
        W = ds[w_dim].values
        wc = xr.apply_ufunc(
            lambda c: _crossings(W, c), ds["celerity"], input_core_dims=[[w_dim]], vectorize=True
        )
        wc.attrs = io.variable_attrs(W_C, "W_c")
        ds["W_c"] = wc
    ds.attrs.update(
        io.file_attributes(
            base,
            "regime",
            kD_search=f"geomspace({float(kD[0])}, {float(kD[-1])}, {len(kD)})",
            celerity_convention="omega_r/k of the fastest mode, lab frame, positive downwards",
            axes=" ".join(keys),
        )
    )
    return ds


def load_axes(path) -> dict:
    """Axes of a regime map from a TOML file: ``[axes]`` with ``"section.key" = [values]`` or
    ``{min, max, points, scale = "log" | "linear"}``; values checked against the parameter table.

    Raises
    ------
    granpde.CaseError
        Naming the key.
    """
    import tomllib
    from pathlib import Path

    from ..io import check_axis_order
    from ..parameters import CaseError, coerce, split_key

    try:
        raw = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise CaseError(f"--map: no such file {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise CaseError(f"--map: {path} is not valid TOML: {err}") from None
    unknown = set(raw) - {"axes"}
    if unknown:
        raise CaseError(f"{sorted(unknown)[0]}: unknown key in {path} (allowed: axes)")
    axes = {}
    for dotted, spec in raw.get("axes", {}).items():
        section, key = split_key(dotted)
        if isinstance(spec, dict):
            if set(spec) - {"min", "max", "points", "scale"} or not {"min", "max", "points"} <= set(spec):
                raise CaseError(f"axes.{dotted}: expected a list or {{min, max, points[, scale]}}, got {spec!r}")
            scale = spec.get("scale", "linear")
            if scale not in ("log", "linear") or not isinstance(spec["points"], int) or spec["points"] < 1:
                raise CaseError(f"axes.{dotted}: scale must be log or linear and points an integer >= 1")
            space = np.geomspace if scale == "log" else np.linspace
            values = [float(x) for x in space(float(spec["min"]), float(spec["max"]), spec["points"])]
        elif isinstance(spec, list) and spec:
            values = spec
        else:
            raise CaseError(f"axes.{dotted}: expected a non-empty list or {{min, max, points[, scale]}}")
        axes[dotted] = [coerce(section, key, v) for v in values]
        check_axis_order(f"axes.{dotted}", axes[dotted])
    if not axes:
        raise CaseError(f"axes: {path} names no axis")
    return axes
