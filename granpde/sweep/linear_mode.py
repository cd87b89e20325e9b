"""``granpde sweep --linear``: the sweep's points through the linear module only.

Per point: the unstable band (kD edges), the fastest mode (lambda/D, growth
rate, celerity) from :func:`granpde.linear.fastest_mode` and
:func:`granpde.linear.unstable_band` on the sweep's ``[linear] kD`` samples.
No kernel is compiled (:class:`granpde.linear.LinearisedCase`), so points
are evaluated in this process, or in chunks on dask workers for big sweeps.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .spec import SweepSpec

__all__ = ["linear_point", "linear_sweep"]


def linear_point(case, kD, discrete: bool = False) -> dict:
    """Linear diagnostics of one validated case (the ``--linear`` record's ``diagnostics``)."""
    from .. import linear

    model = linear.LinearisedCase(case)
    k = np.asarray(kD, dtype=float) / case.D
    best = linear.fastest_mode(model, k, discrete)
    bands = linear.unstable_band(model, k, discrete)
    return {
        "growth_rate": best["growth"],
        "wavelength_over_D": best["wavelength"] / case.D,
        "fastest_kD": best["k"] * case.D,
        "celerity": best["celerity"],
        "celerity_over_v0": best["celerity"] / case.v0,
        "at_long_wave_end": float(best["at_long_wave_end"]),
        "band_kD_low": bands[0][0] * case.D if bands else float("nan"),
        "band_kD_high": bands[-1][1] * case.D if bands else float("nan"),
        "n_bands": float(len(bands)),
    }


def _chunk(items: list, kD, discrete) -> list[tuple[str, dict]]:
    from ..case import Case

    out = []
    for rid, values, text, name in items:
        try:
            out.append((rid, {"status": "complete", "message": "",
                              "diagnostics": linear_point(Case(values, text=text, name=name), kD, discrete)}))
        except Exception as err:  # one point's failure is recorded, the others go on
            out.append((rid, {"status": "failed", "message": f"{type(err).__name__}: {err}", "diagnostics": {}}))
    return out


def linear_sweep(spec: SweepSpec, out_dir=None, client=None, chunk: int = 50):
    """Evaluate every point of ``spec`` with linear theory.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : str or Path, optional
        Write the Dataset to ``out_dir/sweep.nc``.
    client : distributed.Client, optional
        Spread the points over its workers in chunks of ``chunk``; default:
        this process (a point costs a fraction of a second).

    Returns
    -------
    xarray.Dataset
        As :func:`granpde.sweep.results.sweep_dataset` with ``mode = "linear"``.
    """
    from .results import sweep_dataset, write_dataset

    t0 = time.perf_counter()
    points = spec.points()
    unique = {}
    for p in points:
        if p.case is not None and p.run_id not in unique:
            unique[p.run_id] = (p.run_id, p.case.as_dict(), p.case.text, p.case.name)
    items = list(unique.values())
    kD = np.asarray(spec.kD)
    if client is None:
        results = _chunk(items, kD, spec.discrete)
    else:
        futures = [client.submit(_chunk, items[i:i + chunk], kD, spec.discrete, pure=False)
                   for i in range(0, len(items), chunk)]
        results = [r for f in futures for r in f.result()]
    records = dict(results)
    ds = sweep_dataset(spec, points, records, mode="linear", wall_s=time.perf_counter() - t0)
    if out_dir is not None:
        write_dataset(ds, Path(out_dir) / "sweep.nc")
    return ds
