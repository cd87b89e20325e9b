"""Celerity and wavelength of the fastest linear mode against the flow rate (regime maps).

Reads maps written by ``granpde regime CASE --map AXES.toml -o MAP.nc`` and
draws celerity/v_0 and lambda/D against W, one line per grain diameter, for
one point of every other axis (``--sel key=value``, nearest value); several
maps (``FILE[@key=value,...]``) overlay with their own line style.  The
shaded band is the W range of Table 1 (0.39-0.80 g/s).

Usage::

    python postprocess/plot_regime.py "map.nc@wall_exponent=20,granular_pressure=2,grain_viscosity=100" \
        calibrated.nc -o docs/figures/regime_table1.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

STYLES = ("-", "--", ":", "-.")
COLOURS = {125e-6: "tab:blue", 159e-6: "tab:orange", 256e-6: "tab:green"}


def _select(spec):
    """``path@key=value,...`` -> (Dataset reduced to grain_diameter x mass_flow_rate, label)."""
    import xarray as xr

    if isinstance(spec, tuple):
        ds, sel = spec
    else:
        path, _, rest = str(spec).partition("@")
        ds = xr.load_dataset(path)
        sel = dict(item.split("=") for item in rest.split(",") if item)
    sel = {k: float(v) for k, v in sel.items()}
    for dim in list(ds.dims):
        if dim not in ("grain_diameter", "mass_flow_rate") and dim not in sel:
            sel[dim] = float(ds[dim].values[0])
    ds = ds.sel({k: v for k, v in sel.items() if k in ds.dims}, method="nearest")
    label = ", ".join(f"{k} = {float(ds[k]):g}" for k in sel if k in ds.coords)
    if not label:  # a map of d and W only: its closure constants are the overrides it was made with
        label = ds.attrs.get("overrides", "").replace("physics.", "") or "base case"
    return ds, label


def plot(specs, output, table_range=(0.39e-3, 0.80e-3)):
    """Draw celerity/v_0 and lambda/D against W for each map (path@sel or (Dataset, sel))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    for n, spec in enumerate(specs):
        ds, label = _select(spec)
        style = STYLES[n % len(STYLES)]
        W = ds["mass_flow_rate"].values * 1e3
        for d in np.atleast_1d(ds["grain_diameter"].values):
            one = ds.sel(grain_diameter=d) if "grain_diameter" in ds.dims else ds
            colour = COLOURS.get(round(float(d), 7), None)
            axes[0].plot(W, one["celerity_over_v0"].values, ls=style, color=colour,
                         label=f"d = {d * 1e6:.0f} um; {label}")
            axes[1].plot(W, one["lambda_over_D"].values, ls=style, color=colour)
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    for ax in axes:
        ax.axvspan(table_range[0] * 1e3, table_range[1] * 1e3, color="0.85", zorder=0)
        ax.set_xscale("log")
        ax.set_xticks([0.3, 0.5, 1, 2, 3, 5])
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("W (g/s)")
        ax.grid(alpha=0.3)
    axes[0].axhline(0.0, color="k", lw=0.7)
    axes[0].set_ylabel("celerity / v_0 of the fastest mode (> 0: down)")
    axes[1].set_ylabel("lambda / D of the fastest mode")
    axes[1].set_yscale("log")
    axes[1].set_yticks([3, 5, 10, 20, 30, 50])
    axes[1].yaxis.set_major_formatter(ScalarFormatter())
    axes[1].yaxis.set_minor_formatter(NullFormatter())
    axes[0].set_title("(a) celerity (grey: Table 1 flow rates)")
    axes[1].set_title("(b) wavelength")
    fig.legend(loc="outside lower center", ncol=1, fontsize=7, frameon=False)
    Path(output).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, dpi=140)
    plt.close(fig)
    return output


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("maps", nargs="+", help="MAP.nc[@key=value,...] from granpde regime --map")
    parser.add_argument("-o", "--output", default="regime.png")
    args = parser.parse_args(argv)
    plot(args.maps, args.output)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
