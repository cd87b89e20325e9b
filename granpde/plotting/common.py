"""Pieces every granpde figure shares: file kinds, physical titles, labels, saving."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

__all__ = ["FORMATS", "open_file", "file_kind", "case_values", "scene", "label", "new_figure", "save"]

#: image formats chosen by the extension of ``-o``
FORMATS = ("png", "pdf", "svg")

#: what each kind of granpde file is recognised by when its ``granpde_file`` attribute is missing
_SIGNATURES = {
    "run": ("time", "z"),
    "dispersion": ("omega_i_td",),
    "verify": ("omega_i_measured",),
    "regime": ("celerity_over_v0", "c_kin_over_v0"),
}


def open_file(path):
    """Load a file granpde wrote as an :class:`xarray.Dataset` (times as numbers, s)."""
    import xarray as xr

    return xr.load_dataset(path, decode_times=False)


def file_kind(ds) -> str:
    """``"run"``, ``"dispersion"``, ``"verify"``, ``"sweep"`` or ``"regime"``: what wrote the Dataset.

    Raises
    ------
    ValueError
        The Dataset is none of them.
    """
    kind = ds.attrs.get("granpde_file")
    if kind:
        return str(kind)
    for kind, names in _SIGNATURES.items():
        if all(n in ds.variables for n in names):
            return kind
    raise ValueError("not a file written by granpde (no granpde_file attribute, no known variables)")


def case_values(ds) -> dict:
    """The case's keys ``{section: {key: value}}`` stored with the file (empty if absent)."""
    try:
        return json.loads(ds.attrs.get("case_json", "") or "{}")
    except json.JSONDecodeError:
        return {}


def scene(ds) -> str:
    """The scene in physical terms: d, D, W, c_0 and the closure."""
    values = case_values(ds)
    ph = values.get("physics", {})
    cl = values.get("closure", {})
    parts = []
    if "grain_diameter" in ph:
        parts.append(f"d = {1e3 * ph['grain_diameter']:.3g} mm")
    D = ph.get("tube_diameter", ds.attrs.get("D"))
    if D is not None:
        parts.append(f"D = {1e3 * float(D):.3g} mm")
    if "mass_flow_rate" in ph:
        parts.append(f"W = {1e3 * ph['mass_flow_rate']:.3g} g/s")
    if "compactness" in ph:
        parts.append(f"c$_0$ = {ph['compactness']:.3g}")
    model = cl.get("model", ds.attrs.get("closure_model", ""))
    if model == "plug_train":
        closure = "plug-train closure" + (f" (n = {ph['wall_exponent']:g})" if "wall_exponent" in ph else "")
    elif model:
        sign = cl.get("wall_stress_sign", ds.attrs.get("wall_stress_sign", ""))
        closure = f"{model} closure, {sign} wall stress" if sign else f"{model} closure"
    else:
        closure = ""
    text = ", ".join(parts)
    return f"{text}; {closure}" if closure else text


def label(long_name: str, units: str) -> str:
    """Axis or colour-bar label: long name and units (``[1]`` for dimensionless)."""
    return f"{long_name} [{units}]" if units else long_name


def new_figure(figsize=(8.0, 5.0)) -> Figure:
    """A figure not tied to any GUI (drawn with Agg)."""
    return Figure(figsize=figsize, layout="constrained")


def axes_or_new(ax, figsize=(8.0, 5.0)):
    """``(figure, axes)``: the given axes' figure, or a new figure with one axes."""
    if ax is not None:
        return ax.figure, ax
    fig = new_figure(figsize)
    return fig, fig.add_subplot()


def save(fig, path, dpi: int = 150) -> Path:
    """Write ``fig`` in the format named by the extension of ``path`` (png, pdf, svg)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise ValueError(f"{path}: unknown image format {fmt!r} (use {', '.join('.' + f for f in FORMATS)})")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, format=fmt, dpi=dpi)
    except OSError as err:  # as the unknown format: the commands report it naming the path, not a traceback
        raise ValueError(f"{path}: cannot write the figure ({err.strerror or err})") from None
    return path


def finite_range(x, symmetric: bool = False) -> tuple[float, float]:
    """(min, max) of the finite values (symmetric about 0 if asked; never an empty range)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return -1.0, 1.0
    lo, hi = float(x.min()), float(x.max())
    if symmetric:
        m = max(abs(lo), abs(hi)) or 1.0
        return -m, m
    if hi == lo:
        pad = abs(hi) * 1e-6 or 1e-12
        return lo - pad, hi + pad
    return lo, hi
