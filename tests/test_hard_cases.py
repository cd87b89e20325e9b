"""Every case in cases/hard/ completes and passes its stated check, or stops
with its documented diagnosis (short versions; the header comment of each
case file states the check, benchmarks/hard_cases.py runs the full ones).

The reference for the small-amplitude cases is the semi-discrete linear
theory: each rfft coefficient of the initial perturbation evolved exactly by
exp(A(k) t), with A(k) of :func:`granpde.linear.matrix` on the case's grid
(``discrete=True``).  It shares the closure terms with the model but none of
the time stepping, so it checks the integrator on stiff, marginal and long
runs; tolerances are stated per case (the nonlinear terms alone contribute
about the relative amplitude of the waves).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from granpde import linear, load_case, stencils
from granpde.run import RunStopped, simulate

from .conftest import slow_except

HARD = Path(__file__).resolve().parents[1] / "cases" / "hard"

#: the diagnosis line of a run stopped by a non-physical state
DIAGNOSIS = {
    "pressure": r"pressure P = -?[0-9.e+-]+ Pa <= 0 at t = [0-9.e+-]+ s, z = [0-9.e+-]+ m",
    "compactness": r"compactness c = -?[0-9.e+-]+ outside \[0, 1\) at t = [0-9.e+-]+ s, z = [0-9.e+-]+ m",
    # seen at an output time by a solver that does not check every step
    "nonfinite": r"non-finite [pvc] at t = [0-9.e+-]+ s, z = [0-9.e+-]+ m",
    # a solver giving up (the time named is that of the last stored state)
    "solver": r"[A-Za-z]+Error: .+ \(after t = [0-9.e+-]+ s, the last stored state\)",
    # rodas4 rejects every non-physical step, so near a singularity its step
    # collapses instead; it names the time and the limit being approached
    "stall": r"rodas4: step size fell below [0-9.e+-]+ s at t = [0-9.e+-]+ s \(.+\); last good state: "
             r"(pressure P -> 0: |compactness c -> c_max: )min P = .+",
}

#: solvers whose compiled steppers check every step (granpde.integrators, granpde.etd);
#: the others are checked by the recorder at output times only
PER_STEP_CHECK = {"euler", "rk4", "etdrk4"}


# ------------------------------------------------------------------ helpers
def states(ds) -> np.ndarray:
    """Stored states, shape (n_times, n_fields, N), fields in model order."""
    return np.stack([ds[f].values for f in ("p", "v", "c") if f in ds], axis=1)


def basic_state(case) -> np.ndarray:
    model = linear.LinearisedCase(case)
    return model.family.basic_state(case)


def linear_solution(case, u_start: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Semi-discrete linear evolution of u_start (n_fields, N) to each time (from times[0]).

    Returns
    -------
    ndarray, shape (len(times), n_fields, N)
    """
    model = linear.LinearisedCase(case)
    u0 = model.family.basic_state(case)[:, None]
    n = case.domain.points
    k = stencils.grid_wavenumbers(n, case.dz)
    A = linear.matrix(model, k, discrete=True)
    uh = np.fft.rfft(u_start - u0, axis=-1).T  # (nk, nf)
    # exp(A t) by eigen-decomposition (A(k) has distinct eigenvalues except at
    # a few k); scipy's expm where the eigenvectors are ill-conditioned
    lam, V = np.linalg.eig(A)
    good = np.linalg.cond(V) < 1e6
    coef = np.zeros_like(uh)
    coef[good] = np.linalg.solve(V[good], uh[good][..., None])[..., 0]
    out = []
    for t in np.asarray(times) - times[0]:
        vh = np.einsum("kij,kj->ki", V, np.exp(lam * t) * coef)
        for j in np.flatnonzero(~good):
            vh[j] = sla.expm(A[j] * t) @ uh[j]
        out.append(u0 + np.fft.irfft(vh.T, n=n, axis=-1))
    return np.array(out)


def linear_error(case, ds) -> np.ndarray:
    """Largest deviation from linear theory over (t, z), per field, relative to
    the largest perturbation of that field in the linear solution."""
    U = states(ds)
    L = linear_solution(case, U[0], ds.time.values)
    u0 = basic_state(case)[None, :, None]
    scale = np.abs(L - u0).max(axis=(0, 2))
    return np.abs(U - L).max(axis=(0, 2)) / scale


def assert_physical(case, ds):
    """Every stored value finite, P > 0, 0 <= c < 1 (c < c_max for the plug train)."""
    U = states(ds)
    assert np.isfinite(U).all(), "non-finite value in a stored state"
    assert (U[:, 0] > -1).all(), "P <= 0 in a stored state"
    if U.shape[1] > 2:
        c = U[:, 2]
        assert (c > 0).all() and (c < case.physics.max_compactness).all(), f"c in [{c.min():.4g}, {c.max():.4g}]"


def mode_amplitudes(case, ds, n: int) -> np.ndarray:
    """Branch amplitudes of grid mode n: rfft coefficient on the eigenvectors of A(k_n).

    Returns
    -------
    complex ndarray, shape (n_branches, n_times), branches by growth rate (descending)
    """
    k = stencils.grid_wavenumbers(case.domain.points, case.dz)[n]
    _, vec = linear.dispersion(case, [k], discrete=True)
    V = vec[:, :, 0].T  # columns: eigenvectors
    uh = np.fft.rfft(states(ds), axis=-1)[:, :, n]  # (time, field)
    return np.linalg.solve(V, uh.T)


def ranges(ds, name: str) -> np.ndarray:
    x = ds[name].values
    return x.max(axis=1) - x.min(axis=1)


# --------------------------------------------------------------- the checks
# Each takes (case, ds, full) and asserts the case's stated check; ``full`` is
# False for the short versions, where a statement about t_end is checked at
# the short t_end with the bound stated there.
def _linear_within(case, ds, tol):
    err = linear_error(case, ds).max()
    assert err < tol, f"deviation from linear theory {err:.2g} >= {tol:g}"


def check_fine_grid(case, ds, full):
    _linear_within(case, ds, 1e-3)


def check_high_flow_rate(case, ds, full):
    _linear_within(case, ds, 1e-2)
    v = ds.v.values
    decay = np.abs(v[-1] - case.v0).max() / np.abs(v[0] - case.v0).max()
    assert decay < 1e-2, f"max |v - v_0| only decayed by {decay:.2g}"
    # the balanced force holds v_0 only to second order in the waves (1e-6)
    np.testing.assert_allclose(v.mean(axis=1), case.v0, rtol=1e-6)


def check_cutoff_mode(case, ds, full):
    a = mode_amplitudes(case, ds, 4)[0]  # the upper branch
    ratio = np.abs(a) / np.abs(a[0])
    change = np.abs(ratio - 1).max()
    assert change < 1e-3, f"neutral mode amplitude changed by {change:.2g}"
    _linear_within(case, ds, 1e-2)


def check_large_amplitude(case, ds, full):
    assert_physical(case, ds)
    assert (ds.v.values > 0).all(), f"grains reversed: v min {ds.v.values.min():.3g} m/s"
    for name in ("p", "v"):
        r = ranges(ds, name)
        assert r[-1] < 1e-3 * r[0], f"{name} range only decayed by {r[-1] / r[0]:.2g}"
    drift = abs(ds.v.values[-1].mean() / case.v0 - 1)
    assert drift < 1e-3, f"<v>/v_0 - 1 = {drift:.2g} at t_end"


def check_long_run(case, ds, full):
    U = states(ds)
    u0 = basic_state(case)
    scale = np.array([1.0, case.v0])
    pert = (np.abs(U - u0[None, :, None]).max(axis=2) / scale).max(axis=1)
    # linear theory while the waves stand above round-off (1e-9 of the basic state)
    live = pert > 1e-9
    sub = ds.isel(time=np.flatnonzero(live))
    assert sub.sizes["time"] >= 5
    _linear_within(case, sub, 1e-3)
    if full:
        spread = ((U.max(axis=2) - U.min(axis=2)) / scale)[-1].max()
        assert spread < 1e-13, f"state not uniform at t_end: spread {spread:.2g}"
        change = (np.abs(U[-1] - U[-2]).max(axis=1) / scale).max()
        assert change < 1e-13, f"state still changing at t_end by {change:.2g}"


def check_hyperbolic(case, ds, full):
    dt, limit = ds.attrs["solver_dt"], case.dz**2 / (2 * case.B1)
    if isinstance(dt, float):  # adaptive solvers store "adaptive"
        assert dt > 10 * limit, f"step {dt:.3g} s not above 10 dz^2/(2 B_1) = {10 * limit:.3g} s"
    _linear_within(case, ds, 1e-2)
    assert_physical(case, ds)


def _plug_invariants(case, ds, flux_rtol):
    """Grain mass (linear invariant: kept to round-off by the flux form and by
    BDF) and the held grain flux (quadratic: kept to the solver tolerance)."""
    c, v = ds.c.values, ds.v.values
    np.testing.assert_allclose(c.mean(axis=1), case.physics.compactness, rtol=1e-10)
    np.testing.assert_allclose((c * v).mean(axis=1), case.physics.compactness * case.v0, rtol=flux_rtol)


def check_plug_train_dilute(case, ds, full):
    _plug_invariants(case, ds, 1e-8)
    assert_physical(case, ds)
    early = ds.sel(time=slice(0, 0.3 + 1e-9))
    assert early.sizes["time"] >= 5
    _linear_within(case, early, 1e-2)


def check_plug_train_dense(case, ds, full):
    _plug_invariants(case, ds, 1e-6)
    assert_physical(case, ds)
    c = ds.c.values
    assert c[-1].max() <= c[0].max(), f"max c grew from {c[0].max():.6g} to {c[-1].max():.6g}"


@dataclass(frozen=True)
class HardCase:
    """A hard case: its short overrides and its check or expected diagnosis.

    ``stop``: key of :data:`DIAGNOSIS` when the case must stop (then ``check``
    is not used), with ``full_stop`` the diagnosis of the full-size run when
    it differs (None: completes).
    """

    short: dict
    check: Callable | None = None
    stop: str | None = None
    full_stop: str | None = "same"


HARD_CASES: dict[str, HardCase] = {
    "fine_grid": HardCase({"output.t_end": 1e-4, "output.interval": 1e-5}, check_fine_grid),
    "high_flow_rate": HardCase({"output.t_end": 0.01, "output.interval": 1e-3}, check_high_flow_rate),
    "cutoff_mode": HardCase({"output.t_end": 0.1, "output.interval": 5e-3}, check_cutoff_mode),
    "large_amplitude": HardCase({}, check_large_amplitude),
    "large_pressure": HardCase({}, stop="pressure"),
    "long_run": HardCase({"output.t_end": 0.072, "output.interval": 0.0072}, check_long_run),
    "hyperbolic": HardCase({}, check_hyperbolic),
    "hyperbolic_blowup": HardCase({}, stop="pressure"),
    "plug_train_dilute": HardCase(
        {"domain.points": 32, "output.t_end": 0.3, "output.interval": 0.03}, check_plug_train_dilute,
        full_stop="solver",
    ),
    "plug_train_dense": HardCase({"domain.points": 32, "output.t_end": 0.5, "output.interval": 0.05}, check_plug_train_dense),
}


def run_hard(name: str, full: bool = False, overrides: dict | None = None, output=None):
    """Run a hard case; returns (case, dataset, stop message or None)."""
    spec = HARD_CASES[name]
    ovr = {} if full else dict(spec.short)
    ovr.update(overrides or {})
    case = load_case(HARD / f"{name}.toml", ovr)
    try:
        return case, simulate(case, output=output), None
    except RunStopped as err:
        return case, err.dataset, str(err)


def expected_stop(name: str, full: bool) -> str | None:
    spec = HARD_CASES[name]
    if full and spec.full_stop != "same":
        return spec.full_stop
    return spec.stop


def verify(name: str, case, ds, message, full: bool = False) -> None:
    """Assert the case's stated outcome (its check, or its diagnosis).

    A case documented to stop on a non-physical state may, with a solver
    that is only checked at output times, instead stop on a non-finite value
    (the blow-up went past P <= 0 between two output times) or with the
    solver giving up (its step collapses as the blow-up starts).
    """
    stop = expected_stop(name, full)
    if stop is None:
        assert message is None, message
        HARD_CASES[name].check(case, ds, full)
        return
    assert message is not None, "the run should have stopped"
    allowed = [stop] if case.solver.name in PER_STEP_CHECK else [stop, "nonfinite", "solver", "stall"]
    stop = next((s for s in allowed if re.search("^run stopped: " + DIAGNOSIS[s] + "$", message)), None)
    assert stop is not None, message
    assert ds is not None and ds.sizes["time"] >= 1
    assert ds.attrs["status"] == "stopped"
    assert_physical(case, ds)
    t_named = float(message.split("t = ")[1].split(" s")[0])
    if stop in ("solver", "stall"):
        assert t_named == pytest.approx(float(ds.time[-1]), rel=1e-5)
    else:
        assert t_named > float(ds.time[-1])


def test_every_hard_case_has_a_test():
    files = {p.stem for p in HARD.glob("*.toml")}
    assert files == set(HARD_CASES)
    for name in files:
        text = (HARD / f"{name}.toml").read_text()
        assert "A correct run" in text, name  # the header states the check
        load_case(HARD / f"{name}.toml")  # and the full case is valid


#: the hyperbolic scenes compile a kernel variant of their own: slow set
OWN_KERNELS = {"hyperbolic", "hyperbolic_blowup"}


@pytest.mark.parametrize("name", slow_except([n for n, s in HARD_CASES.items() if s.stop is None], set(HARD_CASES) - OWN_KERNELS))
def test_hard_case_passes_its_check(name):
    case, ds, message = run_hard(name)
    verify(name, case, ds, message)


@pytest.mark.parametrize("name", slow_except([n for n, s in HARD_CASES.items() if s.stop is not None], set(HARD_CASES) - OWN_KERNELS))
def test_hard_case_stops_with_its_diagnosis(name, tmp_path):
    import xarray as xr

    out = tmp_path / f"{name}.nc"
    case, ds, message = run_hard(name, output=out)
    verify(name, case, ds, message)
    with xr.open_dataset(out, decode_times=False) as f:
        assert f.attrs["status"] == "stopped"
        assert f.attrs["stop_reason"] == message.removeprefix("run stopped: ")
        np.testing.assert_array_equal(f.p.values, ds.p.values)
        assert np.isfinite(f.v.values).all() and (f.pressure.values > 0).all()


@pytest.mark.slow  # hyperbolic_blowup: a kernel variant of its own
def test_hard_blowup_from_the_command_line(granpde_cli, tmp_path):
    out = tmp_path / "b.nc"
    r = granpde_cli("run", HARD / "hyperbolic_blowup.toml", "-o", out, "-q")
    assert r.returncode == 1
    assert "Traceback" not in r.stderr
    assert re.search(DIAGNOSIS["pressure"], r.stderr), r.stderr


def test_linear_reference_is_exact_for_a_decoupled_mode():
    """The reference itself: a pure diffusion mode (all coupling switched off) decays
    at the semi-discrete rate B_1 (2 - 2 cos(k dz))/dz^2, independently computed."""
    over = {f"terms.{t}": False for t in ("pressure_advection", "compression", "pressure_gradient",
                                          "grain_advection", "grain_stress", "wall_stress",
                                          "nonlinear_diffusion")}
    case = load_case(HARD / "fine_grid.toml", {**over, "domain.points": 32, "initial.modes": []})
    u0 = basic_state(case)
    z = (np.arange(32) + 0.5) * case.dz
    start = u0[:, None] + np.array([1e-3 * np.cos(2 * np.pi * 3 * z / case.length), 0 * z])
    t = np.array([0.0, 1e-5, 3e-5])
    L = linear_solution(case, start, t)
    kdz = 2 * np.pi * 3 / 32
    rate = case.B1 * (2 - 2 * math.cos(kdz)) / case.dz**2
    np.testing.assert_allclose(L[:, 0], u0[0] + (start[0] - u0[0])[None, :] * np.exp(-rate * t)[:, None],
                               rtol=0, atol=1e-15)


def test_cutoff_mode_sits_on_the_semidiscrete_cutoff():
    """The case's length puts grid mode n = 4 on the upper edge of the band (to 1e-9)."""
    case = load_case(HARD / "cutoff_mode.toml")
    k4 = 2 * np.pi * 4 / case.length
    band = linear.unstable_band(case, np.linspace(0.05, 0.3, 200) / case.D, discrete=True)
    assert band[-1][1] == pytest.approx(k4, rel=1e-9)
    growth = linear.top_growth(case, [3 * k4 / 4, k4, 5 * k4 / 4], discrete=True)
    assert growth[0] > 10 and abs(growth[1]) < 1e-9 and growth[2] < -10
