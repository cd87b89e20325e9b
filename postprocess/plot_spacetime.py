"""Space-time diagram of a plug-train run: growth, then saturation.

Reads the netCDF written by ``granpde run`` and draws the compactness (or the
chosen field) as a colour map over (z/D, t), with the rms amplitude against t
on a log axis beside it (the straight part is the linear growth, the plateau
the saturated train).  z points down the tube, so a band sloping towards
smaller z/D as t grows is a plug travelling up.

Usage::

    python postprocess/plot_spacetime.py RUN.nc -o docs/figures/plug_train_spacetime.png [--field c]
"""

from __future__ import annotations

import argparse

import numpy as np


def plot(ds, output, field: str = "c", title: str | None = None):
    """Draw the diagram of a run Dataset (or netCDF path) and save it to ``output``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import xarray as xr

    if not isinstance(ds, xr.Dataset):
        ds = xr.load_dataset(ds, decode_times=False)
    D = float(ds.attrs["D"])
    t = ds["time"].values
    z = ds["z"].values / D
    x = ds[field].values
    rms = x.std(axis=1)

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 5.2), gridspec_kw={"width_ratios": [3, 1]}, sharey=True)
    units = ds[field].attrs.get("units", "")
    mesh = ax.pcolormesh(z, t, x, shading="nearest", cmap="viridis", rasterized=True)
    fig.colorbar(mesh, ax=ax, label=f"{field} ({units})" if units and units != "1" else field, pad=0.01)
    ax.set_xlabel("z / D (downwards)")
    ax.set_ylabel("t (s)")
    ax.set_title(title or f"{ds.attrs.get('case_name', '')}: {ds.attrs.get('closure_model', '')}, {x.shape[1]} points")
    ax2.semilogx(np.maximum(rms, 1e-30), t, color="k")
    ax2.set_xlabel(f"rms of {field}")
    ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(output, dpi=130)
    plt.close(fig)
    return output


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="netCDF output of granpde run")
    p.add_argument("-o", "--output", required=True, help="image file")
    p.add_argument("--field", default="c", help="variable to draw (default c)")
    p.add_argument("--title")
    args = p.parse_args(argv)
    plot(args.run, args.output, args.field, args.title)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
