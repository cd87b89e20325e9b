"""Figure of a regime map (``granpde regime CASE --map AXES.toml -o MAP.nc``).

The fastest linear mode of the plug-train closure against one axis of the map
(the flow rate when it is one, else the first axis), one line per value of the
next axis; further axes are held at their first value (named in the title).
Panels: the celerity over v_0 with the kinematic-wave speed (air slaved by
Darcy diffusion, dashed), the wavelength over D and the growth rate; the flow
rate W_c where the celerity turns non-negative is marked on the celerity panel.
"""

from __future__ import annotations

import numpy as np

from .common import label, new_figure, scene

__all__ = ["regime", "map_axes"]

#: panels: variable, companion drawn dashed in the same colour (or None)
PANELS = (("celerity_over_v0", "c_kin_over_v0"), ("lambda_over_D", None), ("growth", None))


def map_axes(ds) -> list[str]:
    """The map's dimensions, the one drawn along x first (``mass_flow_rate`` if it is an axis)."""
    dims = [d for d in (key.split(".", 1)[-1] for key in str(ds.attrs.get("axes", "")).split()) if d in ds.dims]
    dims = dims or list(ds["growth"].dims)
    if "mass_flow_rate" in dims:
        dims.remove("mass_flow_rate")
        dims.insert(0, "mass_flow_rate")
    return dims


def _value(coord, i) -> str:
    return f"{coord.name} = {float(coord.values[i]):.4g} {coord.attrs.get('units', '')}".rstrip()


def regime(ds):
    """Celerity/v_0 (with c_kin/v_0), lambda/D and growth rate of the fastest mode against the map's x axis."""
    dims = map_axes(ds)
    xdim, line_dim, held = dims[0], (dims[1] if len(dims) > 1 else None), dims[2:]
    sub = ds.isel(dict.fromkeys(held, 0))
    x = sub[xdim]
    fig = new_figure((15, 4.6))
    axes = fig.subplots(1, len(PANELS))
    lines = range(sub.sizes[line_dim]) if line_dim else [None]
    for ax, (name, companion) in zip(axes, PANELS):
        for j in lines:
            one = sub if j is None else sub.isel({line_dim: j})
            text = "" if j is None else _value(sub[line_dim], j)
            (line,) = ax.plot(x.values, one[name].values, marker="o", ms=3, label=text or None)
            if companion and companion in one:
                ax.plot(x.values, one[companion].values, ls="--", color=line.get_color(), lw=1.0)
            if name == "celerity_over_v0" and "W_c" in one and np.isfinite(float(one["W_c"])):
                ax.axvline(float(one["W_c"]), color=line.get_color(), ls=":", lw=1.0)
        ax.set_ylabel(label(ds[name].attrs.get("long_name", name), ds[name].attrs.get("units", "")), fontsize=8)
        ax.set_xlabel(label(x.attrs.get("long_name", xdim), x.attrs.get("units", "")))
        values = x.values[np.isfinite(x.values)]
        if values.size and values.min() > 0 and values.max() > 10 * values.min():
            ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].axhline(0.0, color="0.5", lw=0.6)
    axes[0].plot([], [], "k--", lw=1.0, label="kinematic-wave speed c_kin/v_0 (air slaved)")
    if "W_c" in ds:
        axes[0].plot([], [], "k:", lw=1.0, label="W_c: celerity turns non-negative")
    axes[0].legend(fontsize=7, loc="best")
    held_text = "; ".join(_value(sub[d], 0) for d in held)
    fig.suptitle(f"regime map, fastest linear mode; base case {ds.attrs.get('case_name', '')}: {scene(ds)}"
                 + (f"\nheld at {held_text}" if held_text else ""), fontsize=9)
    return fig
