"""Plug diagnostics on synthetic Datasets with known wavelength, celerity and plugs."""

import json
import math

import numpy as np
import pytest
import xarray as xr

from granpde.analysis import plugs as dg

from .conftest import RUNNERS

D = 0.01


def synthetic(n_plugs=5, celerity=-0.03, length_D=40.0, points=400, t_end=10.0, nt=201, growth=None, width=0.3):
    """Compactness c = 0.6 + A(t) f(z - celerity t), f a periodic train of smooth plugs.

    f is 1 inside the plugs (a fraction ``width`` of each wavelength) and 0
    outside, with tanh edges; A is constant (saturated) or grows.
    """
    L = length_D * D
    z = (np.arange(points) + 0.5) * L / points
    t = np.linspace(0.0, t_end, nt)
    lam = L / n_plugs
    amp = np.full(nt, 0.02) if growth is None else 1e-4 * np.exp(growth * t)
    c = np.empty((nt, points))
    for i, ti in enumerate(t):
        phase = ((z - celerity * ti) / lam) % 1.0  # in [0, 1)
        f = 0.5 * (np.tanh((phase - 0.2) / 0.02) - np.tanh((phase - 0.2 - width) / 0.02))
        c[i] = 0.55 + amp[i] * f
    v = 0.6 * 0.0424 / c  # holds c v
    p = np.zeros_like(c)
    ds = xr.Dataset(
        {"c": (("time", "z"), c), "v": (("time", "z"), v), "p": (("time", "z"), p)},
        coords={"time": t, "z": z},
        attrs={"D": D, "v0": 0.0424, "case_text": "[physics]\ngamma = 1.4\n"},
    )
    return ds


@pytest.fixture(scope="module")
def train():
    return synthetic()


def test_wavelength_from_spectrum_and_spacing(train):
    s = dg.summary(train)
    assert s["wavelength_over_D"] == pytest.approx(8.0)
    assert s["wavelength_spacing_over_D"] == pytest.approx(8.0, rel=1e-6)
    assert s["n_plugs"] == 5
    assert s["spacing_std_over_D"] < 1e-6


def test_plug_and_bubble_lengths(train):
    s = dg.plug_statistics(train)
    # plugs occupy 30 % of each 8 D wavelength (threshold half-way: tanh edges cross at 0.5)
    assert s["plug_length_over_D"] == pytest.approx(0.3 * 8.0, abs=2 * 0.1)  # two cells of 0.1 D
    assert s["bubble_length_over_D"] == pytest.approx(0.7 * 8.0, abs=2 * 0.1)


def test_celerity_both_methods(train):
    assert dg.celerity_xcorr(train) == pytest.approx(-0.03, rel=1e-3)
    assert dg.celerity_phase(train) == pytest.approx(-0.03, rel=1e-6)
    down = synthetic(celerity=0.02)
    assert dg.celerity_xcorr(down) == pytest.approx(0.02, rel=1e-3)


def test_saturation_detected(train):
    assert dg.saturation(train)["saturated"]
    growing = synthetic(growth=0.5)
    sat = dg.saturation(growing)
    assert not sat["saturated"] and sat["trend"] > 0.5
    assert dg.growth_rate(growing) == pytest.approx(0.5, rel=1e-3)


def test_amplitude_over_time():
    ds = synthetic(growth=0.3)
    amp = dg.amplitude(ds)
    t = ds["time"].values
    assert np.allclose(amp["half_range"], 0.5 * 1e-4 * np.exp(0.3 * t), rtol=1e-3)


def test_conservation_checks(train):
    cons = dg.conservation(train)
    assert cons["flux_drift"] < 1e-14
    assert cons["grain_mass_drift"] < 1e-12  # a translated profile keeps its mean
    bad = train.copy(deep=True)
    bad["c"][-1] = bad["c"][-1] * 1.01
    assert dg.conservation(bad)["grain_mass_drift"] == pytest.approx(0.01, rel=1e-6)


def test_detect_plugs_wrapping():
    """A plug across the periodic boundary is one plug with its centre near 0."""
    n, dz = 100, 1.0
    x = np.zeros(n)
    x[:5] = 1
    x[-5:] = 1
    plugs = dg.detect_plugs(x, dz)
    assert len(plugs) == 1
    assert plugs[0]["length"] == 10
    assert min(plugs[0]["centre"], n - plugs[0]["centre"]) < 1e-9
    assert dg.detect_plugs(np.ones(n), dz) == []


def test_frozen_c_uses_slowness():
    ds = synthetic().drop_vars("c")
    x, name = dg.indicator(ds)
    assert name == "v" and np.allclose(x, -ds["v"].values)
    assert dg.summary(ds)["wavelength_over_D"] == pytest.approx(8.0)


@pytest.mark.parametrize("runner", RUNNERS)
def test_cli_json(tmp_path, request, runner, train):
    granpde_cli = request.getfixturevalue(runner)
    path = tmp_path / "train.nc"
    train.to_netcdf(path)
    res = granpde_cli("plugs", path, "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for key in ("wavelength_over_D", "celerity", "saturated", "amplitude", "n_plugs"):
        assert key in out
    assert out["saturated"] is True and out["n_plugs"] == 5
    assert math.isclose(out["wavelength_over_D"], 8.0)
    bad = granpde_cli("plugs", path, "--last", "2")
    assert bad.returncode == 2 and "--last" in bad.stderr
