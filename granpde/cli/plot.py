"""``granpde plot FILE ...``: the figure of any file granpde writes (:mod:`granpde.plotting`).

A run gets a space-time diagram of its compactness (plug train) or pressure
perturbation (paper model) with the amplitude history and profiles; a
dispersion file the growth rate of every branch; a verify report the
measured growth rates on the theory and the fits; a sweep file its results
against the swept key; a regime map the fastest mode against the flow rate.  ``--spectrum`` and ``--movie`` are for runs.
"""

from __future__ import annotations

from pathlib import Path

from ..parameters import CaseError


def _window(text: str | None, flag: str = "--t", ends: tuple[str, str] = ("START", "END"), unit: str = "s"):
    """``LO:HI`` (either may be empty) -> (lo or None, hi or None); None when not given."""
    if not text:
        return None
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = (float(p) if p.strip() else None for p in parts)
    except ValueError:
        raise CaseError(f"{flag}: expected {ends[0]}:{ends[1]} in {unit} (either may be empty), got {text!r}") from None
    if lo is not None and hi is not None and hi <= lo:
        raise CaseError(f"{flag}: {ends[1]} must exceed {ends[0]}, got {text!r}")
    return lo, hi


def _times(text: str | None):
    if not text:
        return None
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CaseError(f"--profiles: expected times in s like 0,10,60, got {text!r}") from None


def _celerity(text: str | None):
    if text is None or text == "v0":
        return text
    try:
        return float(text)
    except ValueError:
        raise CaseError(f"--celerity: a speed in m/s (+ down) or v0, got {text!r}") from None


def cmd_plot(args) -> int:
    from .. import plotting  # matplotlib only when a figure is asked for

    datasets = []
    for path in args.files:
        try:
            ds = plotting.open_file(path)
            plotting.file_kind(ds)
        except (OSError, ValueError) as err:
            raise CaseError(f"{path}: cannot plot ({err})") from None
        datasets.append(ds)
    kind = plotting.file_kind(datasets[0])
    run_only = [flag for flag, given in (("--spectrum", args.spectrum), ("--movie", args.movie), ("--t", args.t),
                                         ("--field", args.field), ("--frame", args.frame != "lab"),
                                         ("--window", args.window)) if given]
    if kind != "run" and run_only:
        raise CaseError(f"{run_only[0]}: only for run files ({args.files[0]} is a {kind} file)")
    out = args.output or f"{Path(args.files[0]).stem}{'_spectrum' if args.spectrum else ''}.png"
    try:
        if kind == "run":
            if len(datasets) > 1:
                raise ValueError("run files: give one file per figure")
            view = plotting.RunView(datasets[0], field=args.field, t=_window(args.t), frame=args.frame,
                                    celerity=_celerity(args.celerity), z=_window(args.window, "--window", ("Z0", "Z1"), "m"))
            if args.movie:
                path, frames = plotting.movie(view, args.movie, fps=args.fps)
                print(f"wrote {path} ({frames} frames)")
                if not args.output:
                    return 0
            fig = (plotting.spectrum(view) if args.spectrum
                   else plotting.overview(view, scale=args.scale, times=_times(args.profiles), mark_plugs=not args.no_plugs))
        else:
            fig = plotting.plot(datasets)
        plotting.save(fig, out)
    except KeyError as err:
        raise CaseError(f"--field: {err.args[0]}") from None
    except ValueError as err:
        raise CaseError(str(err)) from None
    print(f"wrote {out}")
    return 0


def add_parser(sub):
    p = sub.add_parser("plot", help="figure of a run, dispersion, verify, sweep or regime-map file (space-time, spectrum, movie)",
                       description=__doc__.split("\n\n")[1].replace("\n", " "))
    p.add_argument("files", nargs="+", metavar="FILE", help="netCDF written by granpde (several dispersion or verify files share a figure)")
    p.add_argument("-o", "--output", metavar="FIG", help="image; format from the extension: .png, .pdf, .svg (default FILE.png)")
    g = p.add_argument_group("runs")
    g.add_argument("--field", choices=("c", "p", "v", "P"), help="field to draw (default: c if the run has it, else p)")
    g.add_argument("--t", metavar="START:END", help="time window in s (either end may be left empty)")
    g.add_argument("--window", metavar="Z0:Z1", help="only the cells with Z0 <= z <= Z1 (m), a camera window "
                   "(as granpde plugs --window; e.g. a part of an open tube)")
    g.add_argument("--frame", choices=("lab", "comoving"), default="lab",
                   help="comoving: z - c t with the measured celerity (or --celerity)")
    g.add_argument("--celerity", metavar="C|v0", help="speed of the co-moving frame in m/s (+ down), or v0")
    g.add_argument("--scale", choices=("linear", "per-time", "log"), default="linear",
                   help="colour scale: per-time divides each profile by its max |value|; log: symmetric log")
    g.add_argument("--profiles", metavar="T1,T2,...", help="times (s) of the profile panel (default: start, middle, end)")
    g.add_argument("--no-plugs", action="store_true", help="do not mark the detected plugs")
    g.add_argument("--spectrum", action="store_true", help="mode amplitudes |c_m(t)| against t and the k-omega diagram")
    g.add_argument("--movie", metavar="OUT.gif|OUT.mp4", help="animate the profiles (Pillow for .gif; .mp4: ffmpeg on the PATH or from imageio-ffmpeg, granpde[movies])")
    g.add_argument("--fps", type=int, default=15, help="frames per second of --movie (default 15)")
    p.set_defaults(func=cmd_plot)
