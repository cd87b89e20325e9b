"""plugs.saturation on synthetic rms histories: the verdict is a property of the signal, not of its sampling."""

import sys
from pathlib import Path

import numpy as np
import pytest

from granpde.analysis import plugs as dg

# the synthetic histories are the benchmark's own (benchmarks/saturation_sampling.py), stated once
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from saturation_sampling import ou, run_with_rms

DT = 0.01  # the fine output interval, s
T_END = 12.0


@pytest.fixture(scope="module")
def t():
    return np.arange(0.0, T_END + DT / 2, DT)


def test_growing_exponential_never_saturated(t):
    for rate in (0.05, 0.3, 1.0):  # 22 %, 3.3x, 55x over the last third
        ds = run_with_rms(1e-4 * np.exp(rate * t), t)
        for every in (1, 6):
            s = dg.saturation(ds.isel(time=slice(None, None, every)))
            assert not s["saturated"], (rate, every, s)
            assert s["allowance_weight"] == 0  # a smooth residual about a line: no fluctuation to average
            assert s["trend"] > 0.15


# realisations where the session-4 criterion (fixed 5 % bounds) fails: seeds 15, 21, 28 (fast) and
# 10, 23, 32 (slower) flip its verdict between the two intervals, seeds 0, 2 (fast) and 0, 14 (slower)
# are unsaturated at both
@pytest.mark.parametrize(("tau", "sd", "seeds"), [(0.02, 0.1, (0, 2, 15, 21, 28)), (0.08, 0.08, (0, 10, 14, 23, 32))])
def test_stationary_fluctuation_saturated_at_both_intervals(t, tau, sd, seeds):
    """A constant plus a stationary fluctuation (faster than, and slower than, the coarse 0.06 s
    interval): saturated stored every 0.01 s and every 0.06 s."""
    for seed in seeds:
        ds = run_with_rms(0.02 * (1.0 + ou(t, tau, sd, seed)), t)
        fine, coarse = dg.saturation(ds), dg.saturation(ds.isel(time=slice(None, None, 6)))
        for s in (fine, coarse):
            assert s["saturated"], (tau, seed, s)
            assert s["allowance_weight"] > 0
            assert s["fluctuation"] == pytest.approx(sd, rel=0.35)
        if tau > 0.06:  # resolved at both intervals: the same errors, and correlation time (s), from both
            assert fine["window_mean_error"] == pytest.approx(coarse["window_mean_error"], rel=0.2)
            assert fine["trend_error"] == pytest.approx(coarse["trend_error"], rel=0.2)
            # lags within a window only: at 0.06 s a window is 22 samples, so the estimate is coarser
            assert fine["correlation_time"] == pytest.approx(coarse["correlation_time"], rel=0.3)


@pytest.mark.parametrize("rise", [0.07, 0.10])
def test_slow_trend_not_saturated(t, rise):
    """A linear rise over the last third (7 %, 10 %) with a small fast fluctuation: not saturated at
    either interval.  At 7 % the window means agree within their tolerance: the trend decides."""
    last = t >= T_END * 2 / 3
    trend = np.where(last, rise * (t - T_END * 2 / 3) / (T_END / 3), 0.0)
    ds = run_with_rms(0.02 * (1.0 + trend + ou(t, 0.02, 0.01, 0)), t)
    for every in (1, 6):
        s = dg.saturation(ds.isel(time=slice(None, None, every)))
        assert not s["saturated"], (every, s)
        assert s["trend"] == pytest.approx(rise / (1 + rise / 2), abs=0.01)  # relative to the mean level
        assert s["trend_tolerance"] < 0.06
        if rise < 0.08:
            assert s["window_spread"] < s["spread_tolerance"]


def test_white_noise_standard_errors(t):
    """Independent values (0.1 relative std): the errors are the textbook ones, sigma/sqrt(n/3) for a
    window mean and sigma sqrt(T^2 / sum (t - t_mean)^2) for the trend; the bounds are rtol + 3.31 s_w
    and rtol + 2 s_b."""
    rng = np.random.default_rng(7)
    ds = run_with_rms(0.02 * (1.0 + 0.1 * rng.standard_normal(t.size)), t)
    s = dg.saturation(ds)
    n = int((t >= T_END * 2 / 3 - 1e-9).sum())
    tl = t[-n:]
    assert s["window_mean_error"] == pytest.approx(0.1 / np.sqrt(n / 3), rel=0.25)
    assert s["trend_error"] == pytest.approx(0.1 * (tl[-1] - tl[0]) / np.sqrt(((tl - tl.mean()) ** 2).sum()), rel=0.25)
    assert s["spread_tolerance"] == pytest.approx(0.05 + 3.31 * s["window_mean_error"], rel=1e-3)
    assert s["trend_tolerance"] == pytest.approx(0.05 + 2 * s["trend_error"], rel=1e-12)
    assert DT <= s["correlation_time"] < 2 * DT and s["saturated"]


def test_smooth_overshoot_not_saturated(t):
    """A smooth 30 % hump over the last third (an overshoot, no fluctuation): its residual about a line
    is not noise, so no sampling allowance; not saturated at either interval."""
    x = np.clip((t - T_END * 2 / 3) / (T_END / 3), 0.0, 1.0)
    ds = run_with_rms(0.02 * (1.0 + 0.3 * np.sin(np.pi * x)), t)
    for every in (1, 6):
        s = dg.saturation(ds.isel(time=slice(None, None, every)))
        assert not s["saturated"] and s["allowance_weight"] == 0, (every, s)
        assert s["window_spread"] > 0.1 and abs(s["trend"]) < 0.01


def test_exact_constant_and_keys(t):
    """A constant rms: saturated with no fluctuation; the session-4 keys stay."""
    s = dg.saturation(run_with_rms(np.full(t.size, 0.02), t))
    assert s["saturated"] and s["trend_error"] <= 1e-12 and s["window_mean_error"] <= 1e-12
    assert s["amplitude"] == pytest.approx(0.02, rel=1e-12)
    for key in ("saturated", "amplitude", "window_means", "window_spread", "trend"):
        assert key in s
    assert dg.saturation(run_with_rms(np.zeros(t.size), t))["saturated"] is False


def test_a_jump_does_not_widen_its_own_bound(t):
    """A 10 % jump at t = 11 s on a 5 % fluctuation (correlation time 0.02 s): the jump is a change, not
    noise.  About one line over the whole last part it read as fluctuation and widened the bounds: 20 of
    40 realisations came out saturated.  With the noise measured within the windows: 5 of 40."""
    hits = 0
    for seed in range(40):
        rms = 0.02 * (1.0 + ou(t, 0.02, 0.05, seed) + 0.10 * (t >= 11.0))
        hits += dg.saturation(run_with_rms(rms, t))["saturated"]
    assert hits <= 8


def test_too_few_samples_never_saturated(t):
    """A 30 % ramp stored every 2.4 s: the last third's two samples (one window) show a trend under 5 %
    and no spread, yet cannot show stationarity; "not saturated" below plugs.MIN_SAMPLES stored times."""
    ds = run_with_rms(0.02 * (1.0 + 0.3 * t / T_END), t).isel(time=slice(None, None, 240))
    assert not dg.saturation(ds)["saturated"]
    assert dg.MIN_SAMPLES >= 6
