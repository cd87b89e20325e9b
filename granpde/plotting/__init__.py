"""granpde's figures: the only package code that imports matplotlib.

Every function takes Datasets (as granpde writes them: runs, dispersion
files, verify reports, sweeps), draws on a :class:`matplotlib.figure.Figure`
not tied to a GUI, and returns the figure; :func:`plot` picks the sensible
default for a file's kind.  ``granpde plot FILE`` is the command line.
"""

from __future__ import annotations

from .common import FORMATS, case_values, file_kind, open_file, save, scene
from .dispersion import dispersion
from .regime import regime
from .run import (
    RunView,
    amplitude_history,
    ffmpeg_executable,
    k_omega,
    mode_amplitudes,
    movie,
    overview,
    profiles,
    spacetime,
    spectrum,
)
from .sweep import sweep
from .verify import fits, verify

__all__ = [
    "FORMATS",
    "plot",
    "open_file",
    "file_kind",
    "case_values",
    "scene",
    "save",
    "RunView",
    "overview",
    "spacetime",
    "profiles",
    "amplitude_history",
    "mode_amplitudes",
    "k_omega",
    "spectrum",
    "movie",
    "ffmpeg_executable",
    "dispersion",
    "verify",
    "fits",
    "sweep",
    "regime",
]


def plot(datasets, spectrum_view: bool = False, **run_options):
    """The default figure of one or more Datasets of one kind.

    Parameters
    ----------
    datasets : Dataset or list of Dataset
        Several dispersion files or verify reports share one figure; runs,
        sweeps and regime maps take one.
    spectrum_view : bool
        Runs: mode amplitudes and the k-omega diagram instead of the space-time overview.
    **run_options
        Runs: ``field``, ``t``, ``frame``, ``celerity`` (:class:`RunView`),
        ``scale``, ``times``, ``mark_plugs`` (:func:`overview`).
    """
    if not isinstance(datasets, (list, tuple)):
        datasets = [datasets]
    kinds = {file_kind(ds) for ds in datasets}
    if len(kinds) != 1:
        raise ValueError(f"files of different kinds in one figure: {', '.join(sorted(kinds))}")
    kind = kinds.pop()
    if kind == "dispersion":
        return dispersion(list(datasets))
    if kind == "verify":
        return verify(list(datasets))
    if len(datasets) != 1:
        raise ValueError(f"{kind} files: give one file per figure")
    ds = datasets[0]
    if kind == "sweep":
        return sweep(ds)
    if kind == "regime":
        return regime(ds)
    if kind != "run":
        raise ValueError(f"unknown granpde file kind {kind!r}")
    view_keys = ("field", "t", "frame", "celerity")
    view = RunView(ds, **{k: run_options.pop(k) for k in view_keys if k in run_options})
    if spectrum_view:
        return spectrum(view)
    return overview(view, **run_options)
