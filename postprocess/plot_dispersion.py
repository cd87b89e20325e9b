"""The figure that replaces Franklin & Zambrano (2015), Fig. 3.

Reads dispersion files written by ``granpde dispersion CASE -o FILE.nc`` and
plots omega_i t_d against kD over the whole grid (symmetric-log axis, so the
strongly damped branches and the weak growth both show) and over
0 <= kD <= 0.2 (linear axis), one colour per file, with the real roots of the
paper's printed quartic (when the file has them) as markers.

Usage::

    python postprocess/plot_dispersion.py published.nc resistive.nc -o docs/figures/dispersion.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple")
MARKER_COLOURS = ("darkred", "navy", "darkgreen", "indigo")


def _open(item):
    import xarray as xr

    if isinstance(item, (str, Path)):
        return xr.load_dataset(item)
    return item


def _label(ds) -> str:
    a = ds.attrs
    sign = {"published": "published (anti-damping) sign", "resistive": "resistive sign"}.get(a["wall_stress_sign"], a["wall_stress_sign"])
    return f"{a['case_name']}: {sign}, {a['coefficients']} coefficients"


def plot(datasets, output, zoom=(0.0, 0.2)):
    """Draw omega_i t_d(kD) of each dispersion Dataset (or netCDF path) and save to ``output``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    datasets = [_open(d) for d in datasets]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    for n, ds in enumerate(datasets):
        colour = COLOURS[n % len(COLOURS)]
        kD = ds["kD"].values
        keep = kD > 0
        td = ds.attrs["t_d"]
        for ax in axes:
            for b in ds["branch"].values:
                ax.plot(
                    kD[keep],
                    ds["omega_i_td"].values[b, keep],
                    color=colour,
                    ls="-" if b == 0 else "--",
                    lw=1.4,
                    zorder=3,
                    label=f"{_label(ds)}, branch {b}" if ax is axes[0] else None,
                )
            if "quartic_printed" in ds:
                roots = ds["quartic_printed"].values * td
                for r in range(roots.shape[0]):
                    ax.plot(
                        kD[keep], roots[r, keep], ls="none", marker=".", ms=1.6, color=MARKER_COLOURS[n % len(MARKER_COLOURS)], alpha=0.6, zorder=2,
                        label="real roots of the paper's printed quartic" + (f" ({ds.attrs['wall_stress_sign']} sign)") if (ax is axes[0] and r == 0) else None,
                    )
            for hi in np.atleast_1d(ds.attrs.get("band_kD_high", [])):
                ax.axvline(hi, color=colour, lw=0.8, ls=":")
        hi = np.atleast_1d(ds.attrs.get("band_kD_high", []))
        if hi.size:
            axes[1].annotate(
                f"cut-off kD = {hi[0]:.4f}\n(lambda/D = {2 * np.pi / hi[0]:.1f})",
                xy=(hi[0], 0.0), xytext=(hi[0] - 0.075, 0.0045), color=colour, fontsize=8,
                arrowprops={"arrowstyle": "->", "color": colour, "lw": 0.8},
            )
    ax = axes[0]
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlim(0, max(float(d["kD"].max()) for d in datasets))
    ax.set_title("(a) all wavenumbers")
    ax = axes[1]
    ax.set_xlim(*zoom)
    ax.set_ylim(-0.01, 0.008)
    ax.set_title(f"(b) long waves, {zoom[0]:g} <= kD <= {zoom[1]:g}")
    for ax in axes:
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("kD")
        ax.set_ylabel(r"$\omega_i\, t_d$")
        ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncol=2, fontsize=7.5, frameon=False)
    Path(output).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, dpi=150)
    plt.close(fig)
    return output


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", help="netCDF files from granpde dispersion -o")
    parser.add_argument("-o", "--output", default="dispersion.png")
    parser.add_argument("--zoom", default="0:0.2", help="kD range of panel (b), MIN:MAX")
    args = parser.parse_args(argv)
    lo, hi = (float(x) for x in args.zoom.split(":"))
    plot(args.files, args.output, zoom=(lo, hi))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
