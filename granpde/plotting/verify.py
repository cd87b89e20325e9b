"""Figure of ``granpde verify`` reports: measured growth rates on the theory, and the fits themselves.

Per report, one row: (a) omega_i(kD) of the continuous theory (lines), of the
semi-discrete theory on the grid wavenumbers (dots) and the measured modes
(open symbols with the error estimate); (b) omega_r(kD) likewise; (c) the
relative error of the measured omega_i against both theories with the
tolerance; (d) the evidence: ln|a_b(t)| of every measured mode with the fitted
straight line over its fit window (dashed) and the semi-discrete slope (dotted).
"""

from __future__ import annotations

import numpy as np

from .common import new_figure, scene

__all__ = ["verify", "fits"]

BRANCH_COLOURS = ("tab:red", "tab:blue", "tab:green")
BRANCH_MARKERS = ("o", "s", "^")


def _title(ds) -> str:
    a = ds.attrs
    return (f"{a.get('case_name', '')}: {a.get('numerics_scheme', '')}, {int(a['points'])} points, "
            f"solver {a.get('solver_name', '')}, amplitude {float(a['amplitude']):g}")


def fits(ds, ax=None):
    """ln|a_b(t)| of each measured mode with its fitted line and the semi-discrete slope."""
    if ax is None:
        fig = new_figure((7, 5))
        ax = fig.add_subplot()
    if "amplitude_abs" not in ds:
        raise ValueError("this verify report holds no amplitude time series (written by an older granpde)")
    t = ds["t_sample"].values
    amp = ds["amplitude_abs"].values
    kD = ds["kD"].values
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    lo, hi = float(np.nanmin(kD)), float(np.nanmax(kD))
    for j in range(amp.shape[0]):
        colour = cmap(0.0 if hi == lo else (kD[j] - lo) / (hi - lo))
        a = amp[j]
        ok = np.isfinite(a) & (a > 0)
        if not ok.any():
            continue
        ls = "-" if int(ds["branch"].values[j]) == 0 else (0, (1, 1))
        ax.plot(t[ok], np.log(a[ok]), color=colour, lw=0.9, ls=ls)
        t0, t1 = float(ds["window_start"].values[j]), float(ds["window_end"].values[j])
        c0 = float(ds["fit_log_amplitude0"].values[j])
        wi = float(ds["omega_i_measured"].values[j])
        wsd = float(ds["omega_i_semidiscrete"].values[j])
        if np.isfinite(wi) and t1 > t0:
            tt = np.array([t0, t1])
            ax.plot(tt, c0 + wi * tt, color="k", ls="--", lw=1.0)
            ax.plot(tt, c0 + wsd * tt, color="tab:orange", ls=":", lw=1.2)
    ax.plot([], [], color="k", ls="--", label="fitted line over the fit window")
    ax.plot([], [], color="tab:orange", ls=":", label="semi-discrete theory slope")
    ax.plot([], [], color="0.4", ls="-", label="branch 0")
    ax.plot([], [], color="0.4", ls=(0, (1, 1)), label="other branches")
    sm = matplotlib.cm.ScalarMappable(cmap=cmap, norm=matplotlib.colors.Normalize(lo, hi))
    ax.figure.colorbar(sm, ax=ax, label="kD of the mode [1]", pad=0.01)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ln |a_b(t)| (relative modal amplitude) [1]")
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    return ax.figure


def verify(reports):
    """One row per verify report Dataset; returns the figure."""
    if not isinstance(reports, (list, tuple)):
        reports = [reports]
    fig = new_figure((19, 4.6 * len(reports)))
    axes = np.atleast_2d(fig.subplots(len(reports), 4, squeeze=False))
    for row, ds in zip(axes, reports):
        D = float(ds.attrs["D"])
        kc = ds["k_curve"].values * D
        kg = ds["k_grid"].values * D
        br = ds["branch"].values.astype(int)
        for part, ax, ylabel in (("i", row[0], r"growth rate $\omega_i$ [rad s-1]"),
                                 ("r", row[1], r"angular frequency $\omega_r$ [rad s-1]")):
            curve_c = ds[f"curve_omega_{part}_continuous"].values
            curve_d = ds[f"curve_omega_{part}_semidiscrete"].values
            for b in range(curve_c.shape[0]):
                colour = BRANCH_COLOURS[b % 3]
                ax.plot(kc, curve_c[b], color=colour, lw=1.2, label=f"continuous theory, branch {b}")
                ax.plot(kg, curve_d[b], ls="none", marker=".", ms=3, color="k", alpha=0.6,
                        label="semi-discrete theory (grid wavenumbers)" if b == 0 else None)
            for b in np.unique(br):
                sel = br == b
                ax.errorbar(ds["kD"].values[sel], ds[f"omega_{part}_measured"].values[sel],
                            yerr=np.abs(ds[f"omega_{part}_error"].values[sel]), ls="none",
                            marker=BRANCH_MARKERS[b % 3], mfc="none", ms=8, mew=1.3, color=BRANCH_COLOURS[b % 3],
                            label=f"measured, branch {b}")
            ax.axhline(0.0, color="0.6", lw=0.6)
            ax.set_xlabel("kD [1]")
            ax.set_ylabel(ylabel)
            ax.set_xlim(0, kc.max())
        row[0].legend(fontsize=7, loc="best")
        ax = row[2]
        floor = 1e-16  # an exact match would not show on the log axis
        for b in np.unique(br):
            sel = br == b
            colour = BRANCH_COLOURS[b % 3]
            ax.semilogy(ds["kD"].values[sel], np.maximum(ds["rel_error_semidiscrete"].values[sel], floor), ls="none",
                        marker=BRANCH_MARKERS[b % 3], color=colour, label=f"vs semi-discrete, branch {b}")
            ax.semilogy(ds["kD"].values[sel], np.maximum(ds["rel_error_continuous"].values[sel], floor), ls="none",
                        marker=BRANCH_MARKERS[b % 3], mfc="none", color=colour, label=f"vs continuous, branch {b}")
        tol = float(ds.attrs.get("tolerance", 1e-3))
        ax.axhline(tol, color="k", ls="--", lw=0.8, label=f"tolerance {tol:g}")
        ax.set_xlabel("kD [1]")
        ax.set_ylabel(r"relative error of $\omega_i$ [1]")
        ax.set_xlim(0, kc.max())
        ax.legend(fontsize=7, loc="best")
        if "amplitude_abs" in ds:
            fits(ds, ax=row[3])
        else:
            row[3].set_axis_off()
        row[1].set_title(_title(ds), fontsize=9)
    fig.suptitle(f"granpde verify: {scene(reports[0])}", fontsize=9)
    return fig
