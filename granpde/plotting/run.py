"""Figures of a run file: space-time diagram, profiles, amplitude history, spectra, movies.

Conventions: z points down the tube (grains fall with v > 0); the horizontal
axis is z/D, time runs upwards; in the co-moving frame the coordinate is
(z - c t) mod L, so a pattern travelling at the celerity c stands still.  On
an open tube (``domain.boundary = "open"``) or in a camera window (``z`` =
(Z0, Z1): only those cells, as ``granpde plugs --window``) nothing wraps
around: the co-moving frame leaves blank (NaN) what it has not seen, and the
spectra taper the window in z (Hann) before the Fourier transform.
Signed fields are drawn as perturbations about the basic state (p, v - v_0,
P - P_0) with a diverging colour map centred on zero; the compactness c with a
sequential one.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.colors import Normalize, SymLogNorm
from matplotlib.ticker import LogLocator, NullFormatter

from ..analysis import plugs as _plugs
from .common import case_values, finite_range, label, new_figure, scene

__all__ = [
    "RunView",
    "spacetime",
    "profiles",
    "amplitude_history",
    "overview",
    "mode_amplitudes",
    "k_omega",
    "spectrum",
    "movie",
    "ffmpeg_executable",
]

#: colour-scale choices of the space-time diagram
SCALES = ("linear", "per-time", "log")


def measured_celerity(ds, field: str, default: float) -> float:
    """Pattern speed of ``field`` (cross-correlation of successive profiles), m/s; ``default`` if it is flat."""
    x = np.asarray(ds[field].values, dtype=float)
    if ds.sizes["time"] < 3 or not np.ptp(x - x.mean(axis=1, keepdims=True)) > 0:
        return default
    return _plugs.celerity_xcorr(ds, field if field != "P" else "p", last=1.0)


class RunView:
    """One field of a run, in a time window and a frame: what every run figure draws.

    Parameters
    ----------
    ds : xarray.Dataset
        A run (``granpde run`` file or :func:`granpde.simulate` output).
    field : str, optional
        ``c``, ``p``, ``v`` or ``P``; default ``c`` if the run has it, else ``p``.
    t : (float or None, float or None), optional
        Time window, s (None: the run's start or end).
    frame : {"lab", "comoving"}
        Laboratory frame, or moving with ``celerity``.
    celerity : float or "v0" or None
        Speed of the co-moving frame, m/s (+ down); None: measured from the
        field (cross-correlation of successive profiles), or v_0 when it is flat.
    z : (float or None, float or None), optional
        Camera window: the cells with Z0 <= z <= Z1, m (None: the tube's end).
    """

    def __init__(self, ds, field=None, t=None, frame="lab", celerity=None, z=None):
        z_window = z
        if field is None:
            field = "c" if "c" in ds else "p"
        if field not in ds:
            fields = [f for f in ("p", "v", "c", "P") if f in ds]
            raise KeyError(f"the run has no field {field!r} (fields: {', '.join(fields)})")
        if frame not in ("lab", "comoving"):
            raise ValueError(f"frame: 'lab' or 'comoving', got {frame!r}")
        self.ds = ds
        self.field = field
        time = np.asarray(ds["time"].values, dtype=float)
        lo, hi = (None, None) if t is None else t
        lo = time[0] if lo is None else lo
        hi = time[-1] if hi is None else hi
        sel = np.nonzero((time >= lo - 1e-12 * abs(lo)) & (time <= hi + 1e-12 * abs(hi)))[0]
        if sel.size == 0:
            raise ValueError(f"time window {lo:g}:{hi:g} s holds no stored time (the run covers {time[0]:g}..{time[-1]:g} s)")
        self.index = sel
        self.t = time[sel]
        self.D = float(ds.attrs["D"])
        z = np.asarray(ds["z"].values, dtype=float)
        self.dz = float(z[1] - z[0])
        zlo, zhi = (None, None) if z_window is None else z_window
        cells = np.nonzero((z >= (z[0] if zlo is None else zlo)) & (z <= (z[-1] if zhi is None else zhi)))[0]
        if cells.size < 2:
            raise ValueError(f"z window {zlo}:{zhi} m holds {cells.size} cells (the tube covers {z[0] - self.dz / 2:g}.."
                             f"{z[-1] + self.dz / 2:g} m)")
        self.cells = cells
        self.z = z[cells]
        #: edges of the view, m, and its length (the period of a whole periodic tube)
        self.z_lo, self.z_hi = float(self.z[0] - self.dz / 2), float(self.z[-1] + self.dz / 2)
        self.L = self.z_hi - self.z_lo
        self.boundary = case_values(ds).get("domain", {}).get("boundary", "periodic")
        self.whole = cells.size == z.size
        self.periodic = self.boundary == "periodic" and self.whole
        attrs = ds[field].attrs
        raw = np.asarray(ds[field].values, dtype=float)[sel][:, cells]
        units = attrs.get("units", "")
        long_name = attrs.get("long_name", field)
        self.signed = field != "c"
        if field == "v" and "v0" in ds.attrs:
            raw = raw - float(ds.attrs["v0"])
            long_name = "grain speed perturbation v - v_0"
        elif field == "P" and "P0" in ds.attrs:
            raw = raw - float(ds.attrs["P0"])
            long_name = "air-pressure perturbation P - P_0"
        self.long_name, self.units = long_name, units
        self.symbol = {"v": "v - v_0", "P": "P - P_0"}.get(field, field)
        self.frame = frame
        self.celerity = 0.0
        if frame == "comoving":
            self.celerity = self._celerity(celerity)
            raw = self._shift(raw, self.t, self.celerity)
        self.values = raw

    # ---------------------------------------------------------------- frames
    def _celerity(self, celerity) -> float:
        v0 = float(self.ds.attrs.get("v0", 0.0))
        if celerity == "v0":
            return v0
        if celerity is not None:
            return float(celerity)
        return measured_celerity(self.selection(), self.field, v0)

    def selection(self):
        """The Dataset of the view's times and cells."""
        return self.ds.isel(time=self.index, z=self.cells)

    def _shift(self, x, t, c):
        """Rows sampled at z + c (t - t_0): the pattern in the frame moving at c (NaN where an open view has no data)."""
        out = np.empty_like(x)
        for i, ti in enumerate(t):
            if self.periodic:
                out[i] = np.interp(self.z + c * (ti - t[0]), self.z, x[i], period=self.L)
            else:
                out[i] = np.interp(self.z + c * (ti - t[0]), self.z, x[i], left=np.nan, right=np.nan)
        return out

    @property
    def zlim(self) -> tuple[float, float]:
        """Limits of the z/D axis: the edges of the view."""
        return self.z_lo / self.D, self.z_hi / self.D

    def taper(self) -> np.ndarray:
        """Weights in z before a Fourier transform: 1 on a whole periodic tube, else a Hann window."""
        return np.ones(self.z.size) if self.periodic else np.hanning(self.z.size)

    @property
    def zlabel(self) -> str:
        if self.frame == "comoving":
            return f"(z - c t)/D, co-moving with c = {self.celerity:.4g} m/s (+ down)"
        return "z/D (down the tube)"

    @property
    def clabel(self) -> str:
        return label(self.long_name, self.units)

    def plug_centres(self):
        """(t, z) of the plugs detected in each profile that carries a pattern (z in the view's frame, m).

        On an open view a plug cut by both ends (one run of cells wrapping
        around) is not a plug of the view and is left out.
        """
        x, _ = _plugs.indicator(self.ds, "c" if "c" in self.ds else "v")
        x = x[self.index][:, self.cells]
        n = self.cells.size
        ts, zs = [], []
        for i, ti in enumerate(self.t):
            if not _plugs.profile_has_pattern(x[i], self.ds):
                continue
            for p in _plugs.detect_plugs(x[i], self.dz):
                if not self.periodic and p["stop"] > n:
                    continue
                centre = p["centre"] - self.celerity * (ti - self.t[0])
                if self.periodic:
                    centre %= self.L
                elif not 0 <= centre <= self.L:
                    continue
                ts.append(ti)
                zs.append(self.z_lo + centre)
        return np.array(ts), np.array(zs)


# ------------------------------------------------------------------ panels
def _norm(view: RunView, scale: str):
    x = view.values
    if scale == "per-time":
        m = np.max(np.abs(x), axis=1, keepdims=True)
        x = np.where(m > 0, x / np.where(m > 0, m, 1.0), 0.0)
        return x, Normalize(-1, 1), f"{view.long_name} / max over z at each t [1]"
    if scale == "log":
        vmax = float(np.nanmax(np.abs(x))) or 1.0
        rms0 = float(np.std(x[0])) or vmax * 1e-6
        thresh = max(min(rms0, 0.1 * vmax), 1e-12 * vmax)
        if view.signed:
            return x, SymLogNorm(thresh, vmin=-vmax, vmax=vmax, base=10), view.clabel + " (symmetric log)"
        lo, hi = finite_range(x)
        return x, Normalize(lo, hi), view.clabel
    if scale != "linear":
        raise ValueError(f"scale: one of {', '.join(SCALES)}, got {scale!r}")
    lo, hi = finite_range(x, symmetric=view.signed)
    return x, Normalize(lo, hi), view.clabel


def spacetime(view: RunView, ax=None, scale: str = "linear", mark_plugs: bool = True):
    """Colour map of the field over (z/D, t); returns the figure.

    Signed fields: diverging map centred on zero; ``scale`` = ``per-time``
    divides each profile by its largest |value| (growth and saturation at
    once), ``log`` uses a symmetric-log colour scale.
    """
    if ax is None:
        fig = new_figure((8, 5.5))
        ax = fig.add_subplot()
    x, norm, clabel = _norm(view, scale)
    cmap = "RdBu_r" if view.signed else "viridis"
    mesh = ax.pcolormesh(view.z / view.D, view.t, x, shading="nearest", cmap=cmap, norm=norm, rasterized=True)
    ax.figure.colorbar(mesh, ax=ax, label=clabel, pad=0.01)
    if mark_plugs:
        tp, zp = view.plug_centres()
        if tp.size:
            step = max(1, tp.size // 4000)
            ax.plot(zp[::step] / view.D, tp[::step], ls="none", marker=".", ms=1.5, color="k", alpha=0.6,
                    label="plug centres (detected)")
            ax.legend(loc="upper right", fontsize=7, markerscale=4)
    ax.set_xlabel(view.zlabel)
    ax.set_ylabel("t [s]")
    ax.set_xlim(*view.zlim)
    ax.set_ylim(view.t[0], view.t[-1])
    return ax.figure


def profiles(view: RunView, times=None, ax=None):
    """The field against z/D at chosen times (default: start, middle and end of the window)."""
    if ax is None:
        fig = new_figure((8, 3.5))
        ax = fig.add_subplot()
    if times is None:
        picks = sorted({0, len(view.t) // 2, len(view.t) - 1})
    else:
        picks = sorted({int(np.argmin(np.abs(view.t - float(tt)))) for tt in times})
    for i in picks:
        ax.plot(view.z / view.D, view.values[i], lw=1.0, label=f"t = {view.t[i]:.4g} s")
    if view.signed:
        ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel(view.zlabel)
    ax.set_ylabel(f"{view.symbol} [{view.units}]")
    ax.set_xlim(*view.zlim)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"profiles of {view.long_name}", fontsize=9)
    return ax.figure


def amplitude_history(view: RunView, ax=None, vertical: bool = False):
    """rms over z and half-range of the field against t (log scale): growth, then saturation."""
    if ax is None:
        fig = new_figure((6, 3.5))
        ax = fig.add_subplot()
    x = view.values  # NaN where an open view co-moving has no data
    rms = np.nanstd(x, axis=1)
    half = 0.5 * (np.nanmax(x, axis=1) - np.nanmin(x, axis=1))
    tiny = 1e-300
    if vertical:
        ax.semilogx(np.maximum(rms, tiny), view.t, color="k", label="rms over z")
        ax.semilogx(np.maximum(half, tiny), view.t, color="tab:orange", ls="--", label="(max - min)/2")
        ax.set_xlabel(f"amplitude of {view.symbol} [{view.units}]")
        ax.set_ylim(view.t[0], view.t[-1])
        ax.xaxis.set_major_locator(LogLocator(numticks=4))
        ax.xaxis.set_minor_formatter(NullFormatter())  # minor labels of a narrow log range overlap
    else:
        ax.semilogy(view.t, np.maximum(rms, tiny), color="k", label="rms over z")
        ax.semilogy(view.t, np.maximum(half, tiny), color="tab:orange", ls="--", label="(max - min)/2")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"amplitude of {view.field} [{view.units}]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return ax.figure


def _suptitle(fig, view: RunView, what: str):
    ds = view.ds
    name = ds.attrs.get("case_name", "")
    top = f"{what}: {name}" if name else what
    n = ds.sizes["z"]
    where = f"L = {n * view.dz / view.D:.4g} D, N = {n}" + ("" if view.boundary == "periodic" else f", {view.boundary} tube")
    if not view.whole:
        where += f"; window z/D = {view.zlim[0]:.4g}..{view.zlim[1]:.4g} ({view.z.size} cells)"
    fig.suptitle(f"{top}\n{scene(ds)}; {where}", fontsize=9)


def overview(view: RunView, scale: str = "linear", times=None, mark_plugs: bool = True):
    """The default figure of a run: space-time diagram, amplitude history beside it, profiles below."""
    fig = new_figure((11, 8))
    gs = fig.add_gridspec(2, 2, width_ratios=(3.2, 1), height_ratios=(2.6, 1))
    ax = fig.add_subplot(gs[0, 0])
    spacetime(view, ax=ax, scale=scale, mark_plugs=mark_plugs)
    ax2 = fig.add_subplot(gs[0, 1], sharey=ax)
    amplitude_history(view, ax=ax2, vertical=True)
    ax2.tick_params(labelleft=False)
    profiles(view, times=times, ax=fig.add_subplot(gs[1, :]))
    _suptitle(fig, view, f"{view.long_name}, space-time")
    return fig


# --------------------------------------------------------------- spectra
def mode_amplitudes(view: RunView):
    """|c^_m(t)|: amplitude of each Fourier mode m (k = 2 pi m/L) at every time, field units.

    Returns ``(m, amp)`` with ``amp`` of shape (n_times, N/2 + 1); the
    amplitude of a wave A cos(kz) is A (on an open view: of the Hann-tapered
    window, L its length, so a mode leaks into its neighbours).
    """
    w = view.taper()
    x = np.nan_to_num(view.values - np.nanmean(view.values, axis=1, keepdims=True))  # unseen (NaN): no signal
    amp = 2.0 * np.abs(np.fft.rfft(x * w, axis=1)) / w.sum()
    return np.arange(amp.shape[1]), amp


def _uniform_part(t):
    """Indices of the longest leading run of equally spaced times."""
    if t.size < 3:
        return np.arange(t.size)
    dt = np.diff(t)
    ok = np.abs(dt - dt[0]) <= 1e-6 * dt[0]
    n = int(np.argmin(ok)) if not ok.all() else dt.size
    return np.arange(n + 1)


def k_omega(view: RunView, ax=None):
    """Power of the field on the (kD, omega) plane, with the lines omega = v_0 k and omega = c k.

    Convention: a wave exp(i(kz - omega t)) sits at omega/k = its phase speed,
    positive for waves travelling down the tube.
    """
    if ax is None:
        fig = new_figure((7, 5))
        ax = fig.add_subplot()
    idx = _uniform_part(view.t)
    if idx.size < 4:
        raise ValueError("k-omega diagram: needs at least 4 equally spaced stored times in the window")
    t = view.t[idx]
    x = view.values[idx]
    x = np.nan_to_num(x - np.nanmean(x, axis=1, keepdims=True))
    dt = float(t[1] - t[0])
    w = view.taper()
    xk = np.fft.rfft(x * w, axis=1) / w.sum()
    win = np.hanning(t.size)[:, None]
    # ifft over t: exp(-i omega0 t) lands at +omega0 (the sign of the convention above)
    spec = np.fft.fftshift(np.fft.ifft(xk * win, axis=0) * t.size, axes=0)
    omega = np.fft.fftshift(2 * np.pi * np.fft.fftfreq(t.size, dt))
    kD = 2 * np.pi * np.arange(xk.shape[1]) / view.L * view.D
    power = np.abs(spec) ** 2
    power[:, 0] = np.nan
    top = np.nanmax(power)
    floor = top * 1e-8 if top > 0 else 1e-300
    mesh = ax.pcolormesh(kD, omega, np.log10(np.maximum(power, floor)), shading="nearest", cmap="magma", rasterized=True)
    unit = "" if view.units in ("", "1") else f" in ({view.units})^2"
    ax.figure.colorbar(mesh, ax=ax, label=f"log10 of the power of {view.symbol}{unit}", pad=0.01)
    v0 = float(view.ds.attrs.get("v0", 0.0))
    k = kD / view.D
    lines = [(v0, "omega = v_0 k", "w--")]
    if view.frame == "lab":
        c = measured_celerity(view.selection(), view.field, math.nan)
        if math.isfinite(c):
            lines.append((c, f"omega = c k (measured c = {c:.3g} m/s)", "c:"))
    for speed, text, style in lines:
        ax.plot(kD, speed * k, style, lw=1.0, label=text)
    ax.set_ylim(omega[0], omega[-1])
    ax.set_xlim(0, kD[-1])
    ax.set_xlabel("kD")
    ax.set_ylabel("omega [rad s-1] (omega/k > 0: down the tube)")
    ax.legend(fontsize=7, loc="upper left")
    return ax.figure


def spectrum(view: RunView, modes: int = 6):
    """Mode amplitudes |c^_m(t)| of the strongest modes (growth and saturation) and the k-omega power."""
    fig = new_figure((12, 5))
    ax, ax2 = fig.subplots(1, 2)
    m, amp = mode_amplitudes(view)
    peak = amp[:, 1:].max(axis=0)
    order = 1 + np.argsort(-peak)[: max(1, modes)]
    for j in sorted(order):
        lam = view.L / j / view.D
        ax.semilogy(view.t, np.maximum(amp[:, j], 1e-300), lw=1.2, label=f"m = {j} (kD = {2 * np.pi * j * view.D / view.L:.3g}, lambda = {lam:.3g} D)")
    finite = amp[:, order]
    lo = finite[finite > 0].min() if (finite > 0).any() else 1e-300
    ax.set_ylim(max(lo, finite.max() * 1e-14), finite.max() * 3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"amplitude of mode m of {view.symbol} [{view.units}]")
    ax.set_title("strongest Fourier modes (k = 2 pi m / L)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    k_omega(view, ax=ax2)
    ax2.set_title("k-omega power (Hann window in t)", fontsize=9)
    _suptitle(fig, view, f"{view.long_name}, spectrum")
    return fig


# ----------------------------------------------------------------- movies
def ffmpeg_executable() -> str | None:
    """The ffmpeg that writes .mp4 movies: matplotlib's ``animation.ffmpeg_path`` if it runs (``ffmpeg`` on
    the PATH by default), else the binary the imageio-ffmpeg wheel ships (``pip install granpde[movies]``,
    part of ``[test]``), else None."""
    import shutil

    from matplotlib import rcParams

    found = shutil.which(rcParams["animation.ffmpeg_path"])
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:  # the wheel has no binary for this platform
        return None


def movie(view: RunView, path, fps: int = 15, max_frames: int = 300):
    """Animate the profiles of the window into ``path`` (.gif with Pillow, .mp4 with ffmpeg: H.264, yuv420p).

    The ffmpeg is :func:`ffmpeg_executable`'s: on the PATH, or the one the
    imageio-ffmpeg wheel ships, so a plain ``pip install granpde[movies]``
    writes mp4 on a machine without a system ffmpeg.

    Raises
    ------
    ValueError
        Unknown extension, or .mp4 with no ffmpeg found.
    """
    from pathlib import Path

    from matplotlib import animation, rc_context

    path = Path(path)
    ext = path.suffix.lower()
    settings = {}
    if ext == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif ext in (".mp4", ".m4v", ".mov"):
        exe = ffmpeg_executable()
        if exe is None:
            raise ValueError(f"{path}: writing {ext} needs ffmpeg: pip install 'granpde[movies]' (imageio-ffmpeg "
                             f"ships one) or put ffmpeg on the PATH; or write a .gif (Pillow)")
        settings["animation.ffmpeg_path"] = exe
        writer = animation.FFMpegWriter(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])
    else:
        raise ValueError(f"{path}: movie format from the extension: .gif (Pillow) or .mp4 (ffmpeg), got {ext!r}")
    step = max(1, math.ceil(len(view.t) / max_frames))
    frames = list(range(0, len(view.t), step))
    fig = new_figure((8, 4))
    ax = fig.add_subplot()
    lo, hi = finite_range(view.values, symmetric=view.signed)
    pad = 0.05 * (hi - lo)
    (line,) = ax.plot(view.z / view.D, view.values[0], color="tab:blue", lw=1.2)
    ax.set_xlim(*view.zlim)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel(view.zlabel)
    ax.set_ylabel(f"{view.symbol} [{view.units}]")
    stamp = ax.set_title("", fontsize=9)
    head = f"{view.ds.attrs.get('case_name', '')}: {scene(view.ds)}"
    fig.suptitle(head, fontsize=8)

    def draw(i):
        line.set_ydata(view.values[i])
        stamp.set_text(f"t = {view.t[i]:.4g} s")
        return line, stamp

    anim = animation.FuncAnimation(fig, draw, frames=frames, blit=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    with rc_context(settings):  # FFMpegWriter runs rcParams["animation.ffmpeg_path"]
        anim.save(str(path), writer=writer, dpi=100)
    return path, len(frames)
