"""Figure of dispersion files (``granpde dispersion -o``): growth rate of every branch against kD.

Panel (a): omega_i t_d over the whole kD grid on a symmetric-log axis (the
strongly damped branches and the weak growth both show); panel (b): the long
waves on a linear axis, over the unstable band when there is one, with limits
taken from the data.  The real roots of the paper's printed quartic (when the
file has them) are drawn as sparse small markers, so they cannot be mistaken
for branches.  The legend says whether each curve is the continuous or the
semi-discrete (grid) dispersion relation.
"""

from __future__ import annotations

import numpy as np

from .common import new_figure, scene

__all__ = ["dispersion", "zoom_range"]

COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple")


def _kind(ds) -> str:
    if int(ds.attrs.get("discrete", 0)):
        return f"semi-discrete ({ds.attrs.get('numerics_scheme', '')}, N = {int(ds.attrs.get('points', 0))})"
    return "continuous"


def _label(ds) -> str:
    a = ds.attrs
    sign = {"published": "published (anti-damping) sign", "resistive": "resistive sign"}.get(
        a.get("wall_stress_sign", ""), a.get("wall_stress_sign", ""))
    return f"{a.get('case_name', '')}: {_kind(ds)}, {sign}, {a.get('coefficients', '')} coefficients"


def _bands(ds):
    lo = np.atleast_1d(ds.attrs.get("band_kD_low", []))
    hi = np.atleast_1d(ds.attrs.get("band_kD_high", []))
    return list(zip(lo.astype(float), hi.astype(float)))


def zoom_range(datasets) -> tuple[float, float]:
    """kD range of the long-wave panel: [0, 1.5 x the largest cut-off], or the first fifth of the grid."""
    highs = [hi for ds in datasets for _, hi in _bands(ds)]
    kmax = max(float(ds["kD"].max()) for ds in datasets)
    if highs:
        return 0.0, min(kmax, 1.5 * max(highs))
    return 0.0, 0.2 * kmax


def dispersion(datasets, zoom=None):
    """omega_i t_d(kD) of each dispersion Dataset; returns the figure."""
    if not isinstance(datasets, (list, tuple)):
        datasets = [datasets]
    zoom = zoom or zoom_range(datasets)
    fig = new_figure((12, 5.2))
    axes = fig.subplots(1, 2)
    ylo, yhi = [], []
    for n, ds in enumerate(datasets):
        colour = COLOURS[n % len(COLOURS)]
        kD = ds["kD"].values
        keep = kD > 0
        growth = ds["omega_i_td"].values
        inzoom = keep & (kD >= zoom[0]) & (kD <= zoom[1])
        for b in range(growth.shape[0]):
            for ax in axes:
                ax.plot(kD[keep], growth[b, keep], color=colour, ls="-" if b == 0 else "--", lw=1.4, zorder=3,
                        label=f"{_label(ds)}, branch {b}" if ax is axes[0] else None)
        # the long-wave panel is scaled on the fastest branch: the damped ones would flatten it
        if inzoom.any():
            ylo.append(float(np.nanmin(growth[0, inzoom])))
            yhi.append(float(np.nanmax(growth[0, inzoom])))
        if "quartic_printed" in ds:
            roots = ds["quartic_printed"].values * float(ds.attrs["t_d"])
            every = max(1, keep.sum() // 40)
            for r in range(roots.shape[0]):
                for ax in axes:
                    ax.plot(kD[keep][::every], roots[r, keep][::every], ls="none", marker="x", ms=3.5, mew=0.8,
                            color=colour, alpha=0.8, zorder=4,
                            label="real roots of the paper's printed quartic (as printed, with its misprints)"
                            if (ax is axes[0] and r == 0) else None)
        for _, hi in _bands(ds):
            for ax in axes:
                ax.axvline(hi, color=colour, lw=0.8, ls=":")
            axes[1].annotate(f"cut-off kD = {hi:.4g}\n(lambda/D = {2 * np.pi / hi:.3g})", xy=(hi, 0.0),
                             xytext=(0.55, 0.85 - 0.12 * n), textcoords="axes fraction", color=colour, fontsize=8,
                             arrowprops={"arrowstyle": "->", "color": colour, "lw": 0.8})
    ax = axes[0]
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlim(0, max(float(d["kD"].max()) for d in datasets))
    ax.set_title("(a) all wavenumbers (symmetric-log axis, linear below 1e-3)", fontsize=9)
    ax = axes[1]
    ax.set_xlim(*zoom)
    if ylo:
        lo, hi = min(min(ylo), 0.0), max(max(yhi), 0.0)
        pad = 0.08 * (hi - lo) or 1e-3
        ax.set_ylim(lo - pad, hi + pad)
    ax.set_title(f"(b) long waves, {zoom[0]:g} <= kD <= {zoom[1]:.3g} (linear axis, fastest branch)", fontsize=9)
    for ax in axes:
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("kD [1]")
        ax.set_ylabel(r"growth rate $\omega_i\, t_d$ [1]")
        ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncol=2, fontsize=7.5, frameon=False)
    first = datasets[0]
    fig.suptitle(f"linear dispersion: {scene(first)}; t_d = {float(first.attrs['t_d']):.3g} s", fontsize=9)
    return fig
