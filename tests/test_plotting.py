"""granpde plot: every figure kind on tiny files (Agg), checked for content, and its exact pieces.

Exact answers first: the co-moving frame of a travelling wave f(z - c t) is
steady, the mode amplitudes of a sum of cosines are their amplitudes, the
k-omega power of a travelling wave peaks on omega = c k, and the growth fit
of an exponentially growing travelling wave returns its rate and speed.
"""

import numpy as np
import pytest
from PIL import Image

from granpde import plotting
from granpde.analysis.plugs import mode_growth
from granpde.cli import main
from granpde.io import dataset_from_arrays

from .conftest import CASES

D, L, N = 0.01, 0.5, 64


def synthetic(times, profile, field="p", **attrs):
    """A run Dataset with ``field(t, z) = profile(t, z)`` (v at v_0 + p when field is p)."""
    z = (np.arange(N) + 0.5) * L / N
    t = np.asarray(times, dtype=float)
    x = np.array([profile(ti, z) for ti in t])
    fields = ("p", "v") if field == "p" else ("p", "v", "c")
    rows = {"p": x if field == "p" else 0 * x, "v": 0.04 + (0 * x), "c": x if field == "c" else 0 * x}
    states = np.stack([rows[f] for f in fields], axis=1)
    base = {"D": D, "v0": 0.04, "P0": 1e5, "t_d": 1e-4, "case_name": "synthetic", "granpde_file": "run"}
    return dataset_from_arrays(t, states, z, fields, {**base, **attrs}, 1e5)


def png_pixels(path):
    img = np.asarray(Image.open(path).convert("RGB"), dtype=float)
    assert img.std() > 5, "blank image"
    return img


# ------------------------------------------------------------ exact pieces
def test_comoving_frame_of_a_travelling_wave_is_steady():
    c = -0.03
    ds = synthetic(np.linspace(0, 2, 41), lambda t, z: 1e-3 * np.cos(2 * np.pi * 3 * (z - c * t) / L))
    lab = plotting.RunView(ds)
    com = plotting.RunView(ds, frame="comoving", celerity=c)
    assert np.ptp(lab.values, axis=0).max() > 1e-3  # moves in the lab frame
    assert np.ptp(com.values, axis=0).max() < 2e-5  # stands still co-moving (linear interpolation error only)
    measured = plotting.RunView(ds, frame="comoving")  # celerity measured from the pattern
    assert measured.celerity == pytest.approx(c, rel=1e-2)  # sub-cell parabola of the cross-correlation
    assert "co-moving" in measured.zlabel


def test_mode_amplitudes_are_the_cosine_amplitudes():
    ds = synthetic([0.0, 1.0], lambda t, z: 2e-3 * np.cos(2 * np.pi * 2 * z / L) + 5e-4 * np.sin(2 * np.pi * 7 * z / L))
    m, amp = plotting.mode_amplitudes(plotting.RunView(ds))
    np.testing.assert_allclose(amp[0, [2, 7]], [2e-3, 5e-4], rtol=1e-12)
    assert np.delete(amp[0], [2, 7]).max() < 1e-15


def test_k_omega_peaks_on_the_phase_speed():
    c, m = 0.05, 4
    k = 2 * np.pi * m / L
    ds = synthetic(np.arange(128) * 0.02, lambda t, z: np.cos(k * (z - c * t)))
    fig = plotting.k_omega(plotting.RunView(ds))
    ax = fig.axes[0]
    mesh = ax.collections[0]
    power = np.asarray(mesh.get_array()).reshape(128, N // 2 + 1)
    i, j = np.unravel_index(np.nanargmax(power), power.shape)
    omega = np.fft.fftshift(2 * np.pi * np.fft.fftfreq(128, 0.02))
    assert j == m
    assert omega[i] == pytest.approx(c * k, abs=2 * np.pi / (128 * 0.02))  # one frequency bin
    assert "rad s-1" in ax.get_ylabel() and ax.get_xlabel() == "kD"


def test_growth_fit_of_a_growing_travelling_wave():
    sigma, c, m = 3.0, -0.02, 5
    k = 2 * np.pi * m / L
    ds = synthetic(np.linspace(0, 1, 51), lambda t, z: 1e-6 * np.exp(sigma * t) * np.cos(k * (z - c * t)))
    res = mode_growth(ds, "p", window=(None, None), modes=1)
    top = res["modes"][0]
    assert top["m"] == m
    assert top["growth"] == pytest.approx(sigma, rel=1e-9)
    assert top["celerity"] == pytest.approx(c, rel=1e-9)
    assert top["wavelength_over_D"] == pytest.approx(L / m / D)


# ------------------------------------------------------------ figures of real files
def _labels(fig):
    return [ax.get_xlabel() for ax in fig.axes] + [ax.get_ylabel() for ax in fig.axes]


def test_run_overview_of_the_paper_model(granpde_files, tmp_path):
    ds = plotting.open_file(granpde_files["run"])
    fig = plotting.plot(ds)
    labels = _labels(fig)
    assert "z/D (down the tube)" in labels and "t [s]" in labels
    bar = next(lab for lab in labels if "relative air-pressure perturbation" in lab)
    assert bar.endswith("[1]")
    mesh = fig.axes[0].collections[0]
    p = ds["p"].values
    assert mesh.get_cmap().name == "RdBu_r"
    assert mesh.norm.vmin == -mesh.norm.vmax == pytest.approx(-np.abs(p).max())  # centred on zero, the data's range
    assert "D = 10 mm" in fig._suptitle.get_text() and "W = 5 g/s" in fig._suptitle.get_text()
    png_pixels(plotting.save(fig, tmp_path / "run.png"))


def test_plug_train_overview_and_window(granpde_files, tmp_path):
    ds = plotting.open_file(granpde_files["plug_run"])
    view = plotting.RunView(ds, t=(0.5, None))
    fig = plotting.overview(view)
    mesh = fig.axes[0].collections[0]
    c = ds["c"].values[ds["time"].values >= 0.5]
    assert mesh.get_cmap().name == "viridis"
    assert (mesh.norm.vmin, mesh.norm.vmax) == pytest.approx((c.min(), c.max()))
    assert fig.axes[0].get_ylim() == pytest.approx((0.5, ds["time"].values[-1]))
    assert any("compactness" in lab and "[1]" in lab for lab in _labels(fig))
    assert "plug-train closure" in fig._suptitle.get_text()
    png_pixels(plotting.save(fig, tmp_path / "plugs.png"))


def test_spectrum_shows_the_mode_amplitudes(granpde_files, tmp_path):
    ds = plotting.open_file(granpde_files["plug_run"])
    fig = plotting.plot(ds, spectrum_view=True)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log" and ax.get_xlabel() == "t [s]"
    m, amp = plotting.mode_amplitudes(plotting.RunView(ds))
    lines = ax.get_lines()
    strongest = int(np.argmax(amp[:, 1:].max(axis=0))) + 1
    assert any(np.allclose(line.get_ydata(), amp[:, strongest]) for line in lines)
    png_pixels(plotting.save(fig, tmp_path / "spectrum.png"))


@pytest.mark.slow
def test_movie_gif_has_every_frame(granpde_files, tmp_path):
    ds = plotting.open_file(granpde_files["plug_run"])
    path, frames = plotting.movie(plotting.RunView(ds), tmp_path / "m.gif", fps=5)
    assert frames == ds.sizes["time"]
    with Image.open(path) as gif:
        assert gif.n_frames == frames
    with pytest.raises(ValueError, match="extension"):
        plotting.movie(plotting.RunView(ds), tmp_path / "m.avi")



@pytest.mark.slow
def test_movie_mp4_is_a_valid_h264_file_without_a_system_ffmpeg(tmp_path, monkeypatch, capsys):
    """``granpde plot RUN --movie m.mp4`` with no ffmpeg on the PATH: the imageio-ffmpeg binary writes it;
    the file is an MP4 (ftyp, moov, avc1) whose decoded frames are the movie's, non-blank, and move."""
    import imageio_ffmpeg

    monkeypatch.setenv("PATH", str(tmp_path / "empty"))  # no system ffmpeg
    assert plotting.ffmpeg_executable() == imageio_ffmpeg.get_ffmpeg_exe()
    c = 0.05
    ds = synthetic(np.linspace(0, 1, 12), lambda t, z: 1e-3 * np.cos(2 * np.pi * 2 * (z - c * t) / L))
    run = tmp_path / "wave.nc"
    ds.to_netcdf(run)
    out = tmp_path / "m.mp4"
    assert main(["plot", str(run), "--movie", str(out), "--fps", "6"]) == 0
    assert "(12 frames)" in capsys.readouterr().out
    data = out.read_bytes()
    assert data[4:8] == b"ftyp" and b"moov" in data and b"avc1" in data
    assert imageio_ffmpeg.count_frames_and_secs(str(out)) == (12, pytest.approx(2.0))
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3).astype(float) for f in reader]
    assert len(frames) == 12
    assert frames[0].std() > 5  # not blank
    assert np.abs(frames[-1] - frames[0]).mean() > 0.1  # the profile moved between the first and last frame


def test_dispersion_figure_limits_follow_the_data(granpde_files, tmp_path):
    ds = plotting.open_file(granpde_files["dispersion"])
    fig = plotting.plot(ds)
    zoom = fig.axes[1]
    hi = float(np.atleast_1d(ds.attrs["band_kD_high"])[0])
    assert zoom.get_xlim()[1] > hi  # the cut-off is inside the long-wave panel
    kD, g = ds["kD"].values, ds["omega_i_td"].values[0]
    inside = (kD > 0) & (kD <= zoom.get_xlim()[1])
    lo_, hi_ = zoom.get_ylim()
    assert lo_ < g[inside].min() and g[inside].max() < hi_
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("continuous" in t for t in texts) and any("printed quartic" in t for t in texts)
    png_pixels(plotting.save(fig, tmp_path / "disp.png"))


def test_verify_figure_shows_the_fits(granpde_files, tmp_path):
    ds = plotting.open_file(granpde_files["verify"])
    assert "amplitude_abs" in ds and ds.attrs["verdict"].startswith(("PASS", "FAIL"))
    fig = plotting.plot(ds)
    fits = next(ax for ax in fig.axes if ax.get_ylabel().startswith("ln |a_b(t)|"))
    dashed = [line for line in fits.get_lines() if line.get_linestyle() == "--" and len(line.get_xdata()) == 2]
    assert len(dashed) == int(np.isfinite(ds["omega_i_measured"].values).sum())
    for line, wi in zip(dashed, ds["omega_i_measured"].values[np.isfinite(ds["omega_i_measured"].values)]):
        (t0, t1), (y0, y1) = line.get_xdata(), line.get_ydata()
        assert (y1 - y0) / (t1 - t0) == pytest.approx(wi, rel=1e-9)
    png_pixels(plotting.save(fig, tmp_path / "verify.png"))



def test_regime_map_figure_draws_the_file(granpde_files, tmp_path):
    """granpde regime --map file: celerity/v_0 (with c_kin/v_0 dashed), lambda/D and growth against W, one line
    per grain diameter, W_c marked; every line is the file's data."""
    ds = plotting.open_file(granpde_files["regime"])
    assert plotting.file_kind(ds) == "regime"
    fig = plotting.plot(ds)
    cel, lam, growth = fig.axes[:3]
    W = ds["mass_flow_rate"].values
    assert "kg/s" in cel.get_xlabel() and "[1]" in cel.get_ylabel() and "s-1" in growth.get_ylabel()
    for ax, name in ((cel, "celerity_over_v0"), (lam, "lambda_over_D"), (growth, "growth")):
        solid = [line for line in ax.get_lines() if line.get_linestyle() == "-" and len(line.get_xdata()) == W.size]
        assert len(solid) == ds.sizes["grain_diameter"]
        for line, d in zip(solid, ds["grain_diameter"].values):
            np.testing.assert_array_equal(line.get_xdata(), W)
            np.testing.assert_array_equal(line.get_ydata(), ds[name].sel(grain_diameter=d).values)
            assert f"{d:.4g}" in line.get_label()
    dashed = [line.get_ydata() for line in cel.get_lines() if line.get_linestyle() == "--" and len(line.get_xdata())]
    np.testing.assert_array_equal(dashed, ds["c_kin_over_v0"].values)
    marks = sorted(line.get_xdata()[0] for line in cel.get_lines() if line.get_linestyle() == ":" and len(line.get_xdata()))
    assert marks == sorted(v for v in ds["W_c"].values if np.isfinite(v))
    out = tmp_path / "map.png"
    assert main(["plot", str(granpde_files["regime"]), "-o", str(out)]) == 0
    png_pixels(out)


@pytest.mark.slow  # nine panels: ~4 s of drawing
def test_linear_sweep_figure_draws_the_file(granpde_files, tmp_path):
    ds = plotting.open_file(granpde_files["sweep"])
    fig = plotting.plot(ds)
    growth = next(ax for ax in fig.axes if ax.get_ylabel().startswith("growth rate of the fastest mode"))
    W = ds["mass_flow_rate"].values
    lines = growth.get_lines()
    assert len(lines) == ds.sizes["grain_diameter"]
    for line, j in zip(lines, range(ds.sizes["grain_diameter"])):
        np.testing.assert_array_equal(line.get_xdata(), W)
        np.testing.assert_array_equal(line.get_ydata(), ds["growth_rate"].isel(grain_diameter=j).values)
    out = tmp_path / "sweep.png"
    assert main(["plot", str(granpde_files["sweep"]), "-o", str(out)]) == 0
    png_pixels(out)

# ------------------------------------------------------------ the command
@pytest.mark.slow
def test_plot_command(granpde_files, tmp_path, capsys):
    out = tmp_path / "r.svg"
    assert main(["plot", str(granpde_files["plug_run"]), "-o", str(out), "--frame", "comoving", "--scale", "per-time"]) == 0
    assert out.read_text().lstrip().startswith("<?xml")
    assert main(["plot", str(granpde_files["dispersion"]), "-o", str(tmp_path / "d.pdf")]) == 0
    assert (tmp_path / "d.pdf").read_bytes()[:4] == b"%PDF"
    capsys.readouterr()
    assert main(["plot", str(granpde_files["run"]), "-o", str(tmp_path / "x.bmp")]) == 2
    assert "unknown image format" in capsys.readouterr().err
    assert main(["plot", str(granpde_files["dispersion"]), "--spectrum"]) == 2
    assert "only for run files" in capsys.readouterr().err
    assert main(["plot", str(granpde_files["run"]), "--field", "c"]) == 2
    assert "no field 'c'" in capsys.readouterr().err


def test_unwritable_figures_and_unreadable_files_are_one_line_errors(tmp_path, capsys):
    """A figure that cannot be written there (under a regular file) is named in one line (a traceback: the
    save's OSError got past the commands); a file xarray cannot read gave its multi-line message (its IO
    backends and two links) inside the one-line error."""
    (tmp_path / "plain").write_text("")
    assert main(["dispersion", str(CASES / "default.toml"), "--plot", str(tmp_path / "plain" / "d.png")]) == 2
    err = capsys.readouterr().err
    assert "plain/d.png: cannot write the figure" in err and err.count("\n") == 1, err
    for command in ("plot", "plugs", "growth"):
        assert main([command, str(CASES / "default.toml")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("granpde: error: ") and "default.toml" in err and err.count("\n") == 1, err


def test_growth_and_plugs_commands(granpde_files, capsys):
    assert main(["growth", str(granpde_files["plug_run"]), "--modes", "2"]) == 0
    out = capsys.readouterr().out
    assert "omega_i [rad/s]" in out and "theory: semi-discrete" in out and "celerity [m/s]" in out
    assert main(["plugs", str(granpde_files["plug_run"])]) == 0
    out = capsys.readouterr().out
    assert "sign convention" in out and "[1]" in out


def test_plugs_says_no_pattern_on_a_flat_run(tmp_path, capsys):
    ds = synthetic(np.linspace(0, 1, 11), lambda t, z: 1e-7 * np.cos(2 * np.pi * 2 * z / L), field="c")
    ds["c"] = ds["c"] + 0.6
    path = tmp_path / "flat.nc"
    ds.to_netcdf(path)
    assert main(["plugs", str(path)]) == 0
    out = capsys.readouterr().out
    assert "no pattern" in out and "plugs per profile" not in out


@pytest.mark.slow
# every shipped case, hard/ and the open tubes included: on this tiny grid and time all of them complete (the hard
# ones' stops need their full runs, tests/test_hard_cases.py); what stopped the open tubes at t = 0 in the last
# session was a stale numba cache of boundary.py, fixed in c4eb7ca
@pytest.mark.parametrize("name", list(__import__("granpde.case", fromlist=["x"]).shipped_cases()))
def test_plot_a_run_of_every_shipped_case(name, tmp_path):
    from granpde import load_case
    from granpde.run import simulate

    case = load_case(name)
    t_end = min(case.output.t_end, 2e-3)
    tiny = case.with_overrides({"domain.points": min(case.domain.points, 64), "output.t_end": t_end,
                                "output.interval": t_end / 4})
    run = tmp_path / "run.nc"
    ds = simulate(tiny, output=run)
    assert ds.attrs["status"] == "complete" and float(ds.time[-1]) == pytest.approx(t_end)  # it stepped
    assert main(["plot", str(run), "-o", str(tmp_path / "fig.png")]) == 0
    png_pixels(tmp_path / "fig.png")


# ------------------------------------------------------------ open tube
#: a short open tube at 5 g/s, wall exponent 5 (every characteristic points down, tests/test_open_tube.py), quiet
#: feed, 64 cells; a compactness bump starts at z = 2 cm and is carried down through a camera window 3-8 cm
OPEN_TINY = {"inlet.perturbation": "none", "inlet.amplitude": 0.0, "inlet.frequency": None, "inlet.speed": "feed",
             "physics.wall_exponent": 5.0, "physics.mass_flow_rate": 5e-3, "domain.length": 0.1,
             "domain.points": 64, "output.t_end": 0.1, "output.interval": 0.01}
WINDOW = (0.03, 0.08)


@pytest.fixture(scope="module")
def open_run(tmp_path_factory):
    from granpde import load_case
    from granpde.model import GranularFlowPDE
    from granpde.run import simulate

    from .conftest import CASES

    case = load_case(CASES / "open_tube.toml", OPEN_TINY)
    model = GranularFlowPDE(case)
    u = model.initial_data()
    u[2, : case.domain.points] *= 1 + 0.04 * np.exp(-(((model.z - 0.02) / 0.005) ** 2))
    path = tmp_path_factory.mktemp("open") / "open.nc"
    ds = simulate(case, initial=u, output=path)
    assert ds.attrs["status"] == "complete" and ds.sizes["time"] == 11  # it steps to t_end
    return path


@pytest.mark.slow
def test_open_tube_space_time_over_a_camera_window(open_run, tmp_path):
    """The window's cells only, its edges as the z/D limits, the colour range = the window's data range, the
    detected plug = the bump (on its maximum, inside the window, moving down); co-moving, the bump stands still."""
    ds = plotting.open_file(open_run)
    D = float(ds.attrs["D"])
    view = plotting.RunView(ds, z=WINDOW)
    assert not view.periodic and view.boundary == "open"
    z = ds.z.values
    inside = (z >= WINDOW[0]) & (z <= WINDOW[1])
    np.testing.assert_array_equal(view.z, z[inside])
    fig = plotting.spacetime(view)
    ax = fig.axes[0]
    dz = z[1] - z[0]
    assert ax.get_xlim() == pytest.approx(((z[inside][0] - dz / 2) / D, (z[inside][-1] + dz / 2) / D))
    c = ds.c.values[:, inside]
    norm = ax.collections[0].norm
    assert (norm.vmin, norm.vmax) == (c.min(), c.max())
    tp, zp = view.plug_centres()
    assert tp.size >= 5  # the bump is seen in the window at several times
    assert np.all((zp > WINDOW[0] - dz) & (zp < WINDOW[1] + dz))
    for ti, zi in zip(tp, zp):  # on the bump's maximum within two cells
        i = int(np.argmin(np.abs(ds.time.values - ti)))
        assert abs(zi - z[inside][np.argmax(c[i])]) < 2 * dz
    assert np.all(np.diff(zp[np.argsort(tp)]) > 0)  # carried down the tube
    # co-moving from t = 0.04 s, when the bump is inside the window (the celerity is measured there)
    moving = plotting.RunView(ds, t=(0.04, None), z=WINDOW, frame="comoving")
    speed = np.polyfit(tp, zp, 1)[0]
    assert moving.celerity == pytest.approx(speed, rel=0.02)
    peaks = [moving.z[np.nanargmax(row)] for row in moving.values if np.isfinite(row).sum() > 10]
    assert np.ptp(peaks) <= 2 * dz  # stands still co-moving; nothing wraps around (NaN where unseen)
    assert np.isnan(moving.values[-1]).any()
    rms = next(line for line in plotting.amplitude_history(moving).axes[0].get_lines() if line.get_label() == "rms over z")
    np.testing.assert_allclose(rms.get_ydata(), np.nanstd(moving.values, axis=1))  # unseen cells left out
    assert np.isfinite(rms.get_ydata()).all()
    for extra in ([], ["--frame", "comoving"], ["--spectrum"]):
        out = tmp_path / f"open{len(extra)}.png"
        assert main(["plot", str(open_run), "--window", "0.03:0.08", "--t", "0.04:", *extra, "-o", str(out)]) == 0
        png_pixels(out)
    assert main(["plot", str(open_run), "--window", "0.08:0.03"]) == 2
    assert main(["plugs", str(open_run), "--window", "0.03:0.08"]) == 0
