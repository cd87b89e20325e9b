"""The linear theory of a case as results: branches, band, fastest mode, and their Dataset.

Built on :mod:`granpde.linear` (which derives the normal-mode matrix from the
running closures); :func:`dispersion_dataset` is what ``granpde dispersion -o``
writes, with the seed paper's printed quartic beside the correct one
(:mod:`granpde.analysis.paper`).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .. import io
from ..linear import _as_model, dispersion, fastest_mode, unstable_band
from . import paper

__all__ = ["analyse", "dispersion_dataset"]


def analyse(case_or_model, k, discrete: bool = False) -> dict:
    """Branches, unstable band and fastest mode, in SI and in the paper's units.

    Returns
    -------
    dict
        ``k`` (1/m), ``kD``, ``omega`` (n_branches, nk), ``eigenvectors``,
        ``bands`` [(k_lo, k_hi)], ``bands_kD``, ``fastest`` (see
        :func:`fastest_mode`, plus ``kD``, ``wavelength_over_D``,
        ``growth_td`` = omega_i t_d), ``t_d`` (s), ``D`` (m).
    """
    model = _as_model(case_or_model)
    case = model.case
    k = np.asarray(k, dtype=float)
    omega, vec = dispersion(model, k, discrete)
    D, td = case.D, case.t_d
    bands = unstable_band(model, k, discrete)
    fast = fastest_mode(model, k, discrete)
    fast.update(kD=fast["k"] * D, wavelength_over_D=fast["wavelength"] / D, growth_td=fast["growth"] * td)
    if "long_wave_limit" in fast:
        fast["long_wave_limit_td"] = fast["long_wave_limit"] * td
    return {
        "k": k,
        "kD": k * D,
        "omega": omega,
        "eigenvectors": vec,
        "bands": bands,
        "bands_kD": [(lo * D, hi * D) for lo, hi in bands],
        "fastest": fast,
        "t_d": td,
        "D": D,
        "discrete": discrete,
    }


_PAPER_TERMS = (
    "pressure_advection",
    "compression",
    "pressure_diffusion",
    "pressure_gradient",
    "grain_advection",
    "grain_stress",
    "wall_stress",
)


def dispersion_dataset(case_or_model, k, discrete: bool = False):
    """:func:`analyse` as an :class:`xarray.Dataset` (what ``granpde dispersion -o`` writes).

    Variables (dimensions ``branch``, ``field``, ``kD``; ``root`` for the
    quartics): ``k`` (1/m), ``omega_r``, ``omega_i`` (rad/s),
    ``omega_i_td`` (1), ``celerity`` (m/s), ``eigenvector_re/_im``; for the
    paper family with every term on, ``quartic_printed`` and
    ``quartic_correct``: the real roots omega_i (rad/s) of the paper's printed
    quartic and of the correct one (:mod:`granpde.paper`).  Attributes hold
    the case text, the band edges and the fastest mode.
    """
    model = _as_model(case_or_model)
    case = model.case
    res = analyse(model, k, discrete)
    kD = res["kD"]
    td = res["t_d"]
    omega = res["omega"]
    with np.errstate(divide="ignore", invalid="ignore"):
        celerity = np.where(res["k"] > 0, omega.real / res["k"], np.nan)
    nb = omega.shape[0]
    # the components' names go in an attribute: a string coordinate is not CF
    fields = " ".join(model.fields)
    data = {
        "k": (("kD",), res["k"], {"units": "m-1", "long_name": "wavenumber"}),
        "omega_r": (("branch", "kD"), omega.real, {"units": "rad s-1", "long_name": "angular frequency omega_r"}),
        "omega_i": (("branch", "kD"), omega.imag, {"units": "rad s-1", "long_name": "growth rate omega_i (imaginary part of omega)"}),
        "omega_i_td": (("branch", "kD"), omega.imag * td, {"units": "1", "long_name": "growth rate times t_d"}),
        "celerity": (("branch", "kD"), celerity, {"units": "m s-1", "long_name": "phase speed omega_r/k, positive downwards"}),
        "eigenvector_re": (("branch", "field", "kD"), res["eigenvectors"].real, {"units": "1", "long_name": "eigenvector, real part", "fields": fields}),
        "eigenvector_im": (("branch", "field", "kD"), res["eigenvectors"].imag, {"units": "1", "long_name": "eigenvector, imaginary part", "fields": fields}),
    }
    if case.closure.model == "paper" and all(getattr(case.terms, t) for t in _PAPER_TERMS):
        for name, quartic in (("printed", paper.printed_quartic), ("correct", paper.correct_quartic)):
            data[f"quartic_{name}"] = (
                ("root", "kD"),
                paper.quartic_real_roots(quartic(case, res["k"])),
                {"units": "rad s-1", "long_name": f"real roots omega_i of the paper's {name} quartic (NaN: fewer real roots)"},
            )
    fast = res["fastest"]
    attrs = io.file_attributes(case, "dispersion")
    attrs.update({
        "terms": " ".join(dict.fromkeys(t.name for t in [*model.family.terms, *getattr(model.family, "flux_terms", [])])),
        "discrete": int(discrete),
        "points": case.domain.points,
        "dz": case.dz,
        "fields": fields,
        "band_kD_low": np.array([b[0] for b in res["bands_kD"]], dtype=float),
        "band_kD_high": np.array([b[1] for b in res["bands_kD"]], dtype=float),
        "fastest_kD": fast["kD"],
        "fastest_wavelength_over_D": fast["wavelength_over_D"],
        "fastest_growth": fast["growth"],
        "fastest_growth_td": fast["growth_td"],
        "fastest_celerity": fast["celerity"],
        "fastest_at_long_wave_end": int(fast["at_long_wave_end"]),
    })
    if "long_wave_limit" in fast:
        attrs["long_wave_limit_growth_td"] = fast["long_wave_limit_td"]
    ds = xr.Dataset(
        {name: xr.Variable(*spec) for name, spec in data.items()},
        coords={
            "kD": ("kD", kD, {"units": "1", "long_name": "wavenumber times tube diameter"}),
            "branch": ("branch", np.arange(nb), {"units": "1", "long_name": "branch, by growth rate, descending"}),
        },
        attrs=attrs,
    )
    return ds
