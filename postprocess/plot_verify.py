"""Measured growth rates on the theoretical curves (``granpde verify`` reports).

Reads report files written by ``granpde verify CASE -o REPORT.nc`` and draws,
one row per report: omega_i(kD) and omega_r(kD) of the continuous theory
(lines), of the semi-discrete theory on the grid wavenumbers (small dots) and
the measured modes (open symbols, one per branch, with the error estimate
as error bars), and the relative error of the measured omega_i against both
theories (log axis).

Usage::

    python postprocess/plot_verify.py growth.nc stable.nc -o docs/figures/verification.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

BRANCH_COLOURS = ("tab:red", "tab:blue", "tab:green")
BRANCH_MARKERS = ("o", "s", "^")


def _open(item):
    import xarray as xr

    if isinstance(item, (str, Path)):
        return xr.load_dataset(item)
    return item


def _title(ds) -> str:
    a = ds.attrs
    sign = {"published": "published (anti-damping) sign", "resistive": "resistive sign"}.get(a["wall_stress_sign"], a["wall_stress_sign"])
    return (
        f"{a['case_name']}: {sign}; {a['numerics_scheme']}, {int(a['points'])} points, "
        f"solver {a['solver_name']}, amplitude {a['amplitude']:g}"
    )


def plot(reports, output):
    """Draw each verify report (Dataset or netCDF path) as one row and save to ``output``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reports = [_open(r) for r in reports]
    fig, axes = plt.subplots(len(reports), 3, figsize=(15, 4.2 * len(reports)), squeeze=False)
    for row, ds in zip(axes, reports):
        D = float(ds.attrs["D"])
        kc = ds["k_curve"].values * D
        kg = ds["k_grid"].values * D
        for part, ax, label in (("i", row[0], r"growth rate $\omega_i$ (rad/s)"), ("r", row[1], r"angular frequency $\omega_r$ (rad/s)")):
            curve_c = ds[f"curve_omega_{part}_continuous"].values
            curve_d = ds[f"curve_omega_{part}_semidiscrete"].values
            for b in range(curve_c.shape[0]):
                colour = BRANCH_COLOURS[b % len(BRANCH_COLOURS)]
                style = "-" if part == "i" else "none"
                ax.plot(kc, curve_c[b], ls=style, marker="" if part == "i" else ".", ms=1.5, color=colour, lw=1.2,
                        label=f"continuous, branch {b}")
                ax.plot(kg, curve_d[b], ls="none", marker=".", ms=3, color="k", alpha=0.6,
                        label="semi-discrete (grid wavenumbers)" if b == 0 else None)
            for b in np.unique(ds["branch"].values):
                sel = ds["branch"].values == b
                ax.errorbar(
                    ds["kD"].values[sel], ds[f"omega_{part}_measured"].values[sel], yerr=np.abs(ds[f"omega_{part}_error"].values[sel]),
                    ls="none", marker=BRANCH_MARKERS[int(b) % 3], mfc="none", ms=8, mew=1.3,
                    color=BRANCH_COLOURS[int(b) % 3], label=f"measured, branch {int(b)}",
                )
            ax.axhline(0.0, color="0.6", lw=0.6)
            ax.set_xlabel("kD")
            ax.set_ylabel(label)
            ax.set_xlim(0, kc.max())
        row[0].legend(fontsize=7, loc="best")
        ax = row[2]
        for b in np.unique(ds["branch"].values):
            sel = ds["branch"].values == b
            colour = BRANCH_COLOURS[int(b) % 3]
            floor = 1e-16  # an exact match would not show on the log axis
            ax.semilogy(ds["kD"].values[sel], np.maximum(ds["rel_error_semidiscrete"].values[sel], floor), ls="none",
                        marker=BRANCH_MARKERS[int(b) % 3], color=colour, label=f"vs semi-discrete, branch {int(b)}")
            ax.semilogy(ds["kD"].values[sel], np.maximum(ds["rel_error_continuous"].values[sel], floor), ls="none",
                        marker=BRANCH_MARKERS[int(b) % 3], mfc="none", color=colour, label=f"vs continuous, branch {int(b)}")
        ax.axhline(1e-3, color="k", ls="--", lw=0.8, label="tolerance 1e-3")
        ax.set_xlabel("kD")
        ax.set_ylabel(r"relative error of $\omega_i$")
        ax.set_xlim(0, kc.max())
        ax.legend(fontsize=7, loc="best")
        row[1].set_title(_title(ds), fontsize=9)
    fig.tight_layout()
    fig.savefig(output, dpi=130)
    plt.close(fig)
    return output


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", help="netCDF reports of granpde verify -o")
    parser.add_argument("-o", "--output", required=True, help="figure file (png, pdf, ...)")
    args = parser.parse_args(argv)
    plot(args.reports, args.output)


if __name__ == "__main__":
    main()
