"""Figure of a sweep file: every numeric result against the first swept key.

Reads the layout proposed in /work/notes/issue-13-sweep-format.md: the
global attribute ``sweep_keys`` names the swept variables (in sweep order);
result variables share their dimension(s).  With a second swept key, one line
per value of it.
"""

from __future__ import annotations

import numpy as np

from .common import label, new_figure, scene

__all__ = ["sweep", "swept_keys", "results"]


def swept_keys(ds) -> list[str]:
    """Names of the swept variables (``sweep_keys`` attribute, else the coordinates)."""
    keys = str(ds.attrs.get("sweep_keys", "")).split()
    keys = [k for k in keys if k in ds.variables]
    if not keys:
        keys = [c for c in ds.coords if np.issubdtype(ds[c].dtype, np.number)]
    if not keys:
        raise ValueError("sweep file: no swept key found (attribute sweep_keys or numeric coordinates)")
    return keys


def results(ds, keys) -> list[str]:
    """Numeric result variables that depend on the sweep (not the keys themselves, not flags)."""
    dims = set()
    for k in keys:
        dims.update(ds[k].dims)
    out = []
    for name, var in ds.data_vars.items():
        if name in keys or "flag_values" in var.attrs or not np.issubdtype(var.dtype, np.number):
            continue
        if set(var.dims) & dims and set(var.dims) <= dims:
            out.append(name)
    return out


def _axis_label(var) -> str:
    return label(var.attrs.get("long_name", var.name), var.attrs.get("units", ""))


def sweep(ds, names=None):
    """One panel per result variable against the first swept key; returns the figure."""
    keys = swept_keys(ds)
    names = names or results(ds, keys)
    if not names:
        raise ValueError("sweep file: no numeric result variable on the swept dimension(s)")
    ncol = min(3, len(names))
    nrow = -(-len(names) // ncol)
    fig = new_figure((5 * ncol, 3.8 * nrow))
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    x = ds[keys[0]]
    for ax, name in zip(axes, names):
        var = ds[name]
        if len(keys) > 1 and ds[keys[1]].dims != x.dims:
            other = ds[keys[1]]
            for j in range(other.size):
                sub = var.isel({other.dims[0]: j})
                ax.plot(x.values, sub.values, marker="o", ms=3,
                        label=f"{keys[1]} = {float(other.values[j]):.4g} {other.attrs.get('units', '')}")
            ax.legend(fontsize=7)
        else:
            order = np.argsort(x.values)
            ax.plot(x.values[order], np.asarray(var.values)[order], marker="o", ms=3)
        ax.set_xlabel(_axis_label(x))
        ax.set_ylabel(_axis_label(var))
        ax.grid(alpha=0.3)
    for ax in axes[len(names):]:
        ax.set_axis_off()
    fig.suptitle(f"sweep of {', '.join(keys)}: {scene(ds)}", fontsize=9)
    return fig
