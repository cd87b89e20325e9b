"""Linear growth rates measured from the full nonlinear model (``granpde verify``).

The uniform basic state plus small perturbations is integrated with the
case's own solver; every seeded Fourier mode then evolves on its own, and each
mode's complex angular frequency omega is measured from its complex amplitude
and compared with the semi-discrete linear theory (the grid's own dispersion
relation, :func:`granpde.linear.semidiscrete_dispersion`) and with the
continuous one (:func:`granpde.linear.dispersion`).

Method
------
1. Seeding.  For every requested mode number n (k = 2 pi n / L) and every
   branch b the semi-discrete eigenvector e_b(k) is added to the basic state,
   ``u = u_0 + sum Re(eps s e_b exp(i(kz + phi_nb)))`` with ``s`` the field
   scales (1 for p, v_0 for v, c_0 for c) and e_b normalised to a largest
   relative component of 1, so ``eps`` (``--amplitude``) is the relative
   amplitude of each seeded wave.  Phases are fixed pseudo-random numbers.
2. Separation.  The complex amplitude u^(k, t) = 2 rfft(u)/N of each mode is
   expanded on the eigenvectors, ``u^/s = sum_b a_b e_b``; a pure branch
   gives ``a_b(t) = a_b(0) exp(-i omega_b t)`` exactly in the linear regime
   and under any time integrator (which does not change eigenvectors).  The
   separation uses the theory's eigenvectors but not its eigenvalues: a wrong
   eigenvector leaves the other branch in a_b, which beats and shows up in the
   error estimate.
3. Runs.  The modes are split into :func:`triad_free_groups` (no n equals a
   sum or difference of two others), one run each: quadratic products of the
   seeded waves then never reach a measured wavenumber, and the first
   contamination is cubic (relative size A^2, A the summed relative
   amplitude of the run's waves).  ``single_run`` seeds all modes in one run
   (quadratic contamination, relative size A^2/|a_b|).
4. Fit.  ``ln|a_b|`` and the unwrapped phase of ``a_b`` are fitted by straight
   lines in t over a window where the mode is exponential: from t = 0 until
   the products that can reach it (A^3, or A^2 for a single run) exceed
   ``nonlinear_ratio`` times ``|a_b|``, or the mode has decayed below
   ``decay_floor`` of its start (:func:`fit_window`).  Error estimate: the
   standard error of the slope combined with half the difference of the
   slopes fitted on the two halves of the window (a non-exponential signal
   makes them differ).
5. Comparison.  Relative error ``|omega_i - omega_i^theory| / |omega_i^theory|``
   against the semi-discrete and the continuous theory.

Time discretisation: a fixed step h with stability function R gives the
eigenvalue ``ln R(h lambda)/h`` instead of lambda; for RK4 the relative error
of the growth rate is about ``|h lambda|^4 |lambda| / (120 |omega_i|)``, so h
must be chosen for it to stay below the tolerance (the report lists that
fully discrete prediction for the fixed-step explicit solvers).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from .. import linear
from ..io import file_attributes
from ..model import GranularFlowPDE
from ..parameters import CaseError
from ..run import RunStopped, simulate
from ..solvers import SOLVERS, fit_dt_to_interval, resolve_dt

__all__ = ["fit_exponential", "matrix_pencil", "measure", "report_dataset", "report_json", "seed_state"]

#: JSON keys of one measured mode (``--json``), in order
JSON_MODE_KEYS = (
    "kD",
    "branch",
    "omega_i_measured",
    "omega_r_measured",
    "omega_i_semidiscrete",
    "omega_i_continuous",
    "rel_error_semidiscrete",
    "rel_error_continuous",
)

MIN_POINTS = 8  # fewest samples in a fit window


@dataclass
class ModeResult:
    """One measured (mode number, branch)."""

    n: int
    k: float  # 1/m
    branch: int
    omega: complex  # measured, rad/s
    error: complex  # error estimate (real part on omega_r, imaginary part on omega_i), rad/s
    omega_semidiscrete: complex
    omega_continuous: complex
    omega_fully_discrete: complex  # time-stepper's prediction (nan if not a fixed-step explicit solver)
    window: tuple[float, float]  # s
    points: int
    times: np.ndarray | None = None  # s: the stored times of the run that measured it
    amplitude: np.ndarray | None = None  # complex a_b(t) on ``times``: the evidence of the fit

    @property
    def log_amplitude0(self) -> float:
        """Intercept ln|a_b(0)| of the fitted line ln|a_b(t)| = ln|a_b(0)| + omega_i t (least squares, slope fixed)."""
        if self.amplitude is None or self.points < 1 or not np.isfinite(self.omega.imag):
            return math.nan
        t, a = self.times[: self.points], self.amplitude[: self.points]
        return float(np.mean(np.log(np.abs(a)) - self.omega.imag * t))

    @property
    def rel_error_semidiscrete(self) -> float:
        return _rel(self.omega.imag, self.omega_semidiscrete.imag)

    @property
    def rel_error_continuous(self) -> float:
        return _rel(self.omega.imag, self.omega_continuous.imag)


def _rel(measured: float, theory: float) -> float:
    if not np.isfinite(measured):
        return math.inf
    if theory == 0.0:
        return 0.0 if measured == 0.0 else math.inf
    return abs(measured - theory) / abs(theory)


@dataclass
class Measurement:
    """Everything ``granpde verify`` reports."""

    case: object
    modes: list[ModeResult]
    amplitude: float
    dt: float | None
    wall_time: float
    status: str
    stop_reason: str
    notes: list[str] = field(default_factory=list)
    runs: int = 1

    @property
    def max_rel_error_semidiscrete(self) -> float:
        return max((m.rel_error_semidiscrete for m in self.modes), default=math.inf)

    @property
    def max_rel_error_continuous(self) -> float:
        return max((m.rel_error_continuous for m in self.modes), default=math.inf)


# --------------------------------------------------------------------- seeding
def mode_numbers(case, modes=None) -> list[int]:
    """Mode numbers to measure: ``modes`` or the n of the case's ``initial.modes``."""
    key = "initial.modes" if modes is None else "--modes"
    if modes is None:
        modes = sorted({int(m["n"]) for m in case.initial.modes})
    modes = sorted({int(n) for n in modes})
    nmax = case.domain.points // 2 - 1
    if not modes:
        raise CaseError("initial.modes: verify needs mode numbers: list them in [initial] modes or pass --modes")
    bad = [n for n in modes if not 1 <= n <= nmax]
    if bad:
        raise CaseError(f"{key}: mode number n = {bad[0]} outside 1..{nmax} (N/2 - 1 for domain.points = {case.domain.points})")
    return modes


def _relative_basis(vec: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Eigenvectors in relative units, columns = branches, largest |component| 1.

    ``vec``: (n_branches, n_fields) physical eigenvectors of one k.
    """
    rel = vec.T / scale[:, None]  # (n_fields, n_branches)
    i = np.argmax(np.abs(rel), axis=0)
    return rel / rel[i, np.arange(rel.shape[1])][None, :]


def seed_state(model, ns, amplitude: float, seed: int = 0):
    """Basic state plus each branch's semi-discrete eigenvector at each mode.

    Parameters
    ----------
    model : GranularFlowPDE
    ns : sequence of int
        Mode numbers (k = 2 pi n / L).
    amplitude : float
        Relative amplitude eps of each seeded wave (1).
    seed : int
        Seed of the fixed pseudo-random phases.

    Returns
    -------
    u : ndarray, shape (n_fields, N)
    bases : dict n -> (n_fields, n_branches) complex
        Relative eigenvector basis used for seeding and separation.
    """
    k_grid, omega, vec = linear.semidiscrete_dispersion(model)
    scale = model.basic_state_scale()
    z = model.grid.axes_coords[0]
    u = model.uniform_state().astype(float)
    rng = np.random.default_rng(seed)
    bases = {}
    for n in ns:
        basis = _relative_basis(vec[:, :, n], scale)
        bases[n] = basis
        for b in range(basis.shape[1]):
            phase = np.exp(1j * rng.uniform(0, 2 * np.pi))
            wave = np.exp(1j * k_grid[n] * z)
            u += amplitude * scale[:, None] * np.real(phase * basis[:, b, None] * wave[None, :])
    return u, bases


def branch_amplitudes(model, states: np.ndarray, bases: dict) -> dict:
    """Complex relative amplitude a_b(t) of each branch of each mode.

    ``states``: (n_times, n_fields, N).  Returns ``{n: (n_branches, n_times)}``.
    """
    n_pts = states.shape[-1]
    scale = model.basic_state_scale()
    uh = 2.0 * np.fft.rfft(states, axis=-1) / n_pts  # (time, field, k)
    out = {}
    for n, basis in bases.items():
        rel = uh[:, :, n] / scale[None, :]  # (time, field)
        out[n] = np.linalg.solve(basis, rel.T)  # (branch, time)
    return out


# ------------------------------------------------------------------------ fits
def fit_exponential(t: np.ndarray, a: np.ndarray):
    """omega of ``a(t) = a0 exp(-i omega t)`` by straight-line fits.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Times, s; samples must resolve the phase (|omega_r| dt < pi).
    a : complex ndarray, shape (m,)

    Returns
    -------
    omega : complex
        omega_r + i omega_i, rad/s.
    error : complex
        Error estimates (on omega_r) + i (on omega_i), rad/s: standard error
        of the slope combined with half the difference of the two half-window
        slopes.
    """
    t = np.asarray(t, dtype=float)
    logamp = np.log(np.abs(a))
    phase = np.unwrap(np.angle(a))

    def slope(tt, yy):
        A = np.vstack([tt - tt.mean(), np.ones_like(tt)]).T
        coef, *_ = np.linalg.lstsq(A, yy, rcond=None)
        res = yy - A @ coef
        dof = max(tt.size - 2, 1)
        se = math.sqrt(float(res @ res) / dof / float(((tt - tt.mean()) ** 2).sum()))
        return coef[0], se

    out, err = [], []
    m = t.size
    for y in (logamp, -phase):
        s, se = slope(t, y)
        h = m // 2
        s1, _ = slope(t[: h + 1], y[: h + 1])
        s2, _ = slope(t[h:], y[h:])
        out.append(s)
        err.append(math.hypot(se, 0.5 * (s1 - s2)))
    # ln a = ln a0 + omega_i t - i omega_r t
    return complex(out[1], out[0]), complex(err[1], err[0])


def matrix_pencil(t: np.ndarray, y: np.ndarray, order: int) -> np.ndarray:
    """Complex frequencies of a sum of ``order`` exponentials (matrix pencil).

    Parameters
    ----------
    t : ndarray, shape (m,)
        Equally spaced times, s.
    y : complex ndarray, shape (m,) or (channels, m)
        Samples of ``sum_j c_j exp(-i omega_j t)`` (several channels share
        the omegas, e.g. the p and v amplitudes of one wavenumber).
    order : int
        Number of exponentials.

    Returns
    -------
    omega : complex ndarray, shape (order,)
        Sorted by omega_i descending, rad/s.

    Notes
    -----
    Hankel matrices of pencil parameter L = m/2 of all channels are stacked,
    truncated to their ``order`` leading right singular vectors, and the
    eigenvalues z_j of the shifted pencil give omega_j = i ln(z_j)/dt.

    References
    ----------
    Y. Hua and T. K. Sarkar, IEEE Trans. Acoust. Speech Signal Process. 38,
    814-824 (1990).
    """
    y = np.atleast_2d(np.asarray(y, dtype=complex))
    m = y.shape[1]
    dt = float(t[1] - t[0])
    L = m // 2
    H = np.vstack([np.array([row[i : i + L + 1] for i in range(m - L)]) for row in y])
    _, _, vh = np.linalg.svd(H, full_matrices=False)
    V = vh[:order].T  # (L+1, order): rows of H, hence the z_j^l, lie in the span of vh
    z = np.linalg.eigvals(np.linalg.pinv(V[:-1]) @ V[1:])
    omega = 1j * np.log(z) / dt
    return omega[np.argsort(-omega.imag)]


def fit_window(a: np.ndarray, total: np.ndarray, order: int, nonlinear_ratio: float, decay_floor: float) -> int:
    """Number of leading samples where the mode ``a`` is exponential.

    The window ends at the first sample where the nonlinear products that can
    reach the mode, of relative size ``total**order`` (``total``: summed
    relative amplitude of the waves of the run), exceed ``nonlinear_ratio``
    times ``|a|``, or where ``|a|`` falls below ``decay_floor |a(0)|``
    (round-off).
    """
    mag = np.abs(a)
    ok = (total**order <= nonlinear_ratio * mag) & (mag >= decay_floor * mag[0])
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if bad.size else a.size


def triad_free_groups(ns) -> list[list[int]]:
    """Split mode numbers into groups without quadratic interactions.

    In a group no n_k equals n_i + n_j or |n_i - n_j| (i = j included), so
    quadratic products of the seeded waves never land on a seeded wavenumber
    and a mode's first nonlinear contamination is cubic (relative size A^2
    rather than A^2/|a|).  Greedy first fit: odd numbers share one group.
    """
    groups: list[list[int]] = []
    for n in sorted(set(ns)):
        for g in groups:
            members = g + [n]
            sums = {a + b for a in members for b in members} | {abs(a - b) for a in members for b in members}
            if not sums & set(members):
                g.append(n)
                break
        else:
            groups.append([n])
    return groups


# ------------------------------------------------------------------ measuring
def _fully_discrete(spec, dt, omega):
    """Eigenvalue of the fixed-step map: i ln R(h lambda)/h, lambda = -i omega."""
    if spec is None or spec.stability is None or dt is None:
        return complex(math.nan, math.nan)
    lam = -1j * omega
    return complex(1j * np.log(spec.stability(dt * lam)) / dt)


def _solver_notes(case, amplitude, scale_min) -> list[str]:
    spec = SOLVERS[case.solver.name]
    notes = []
    if not spec.fixed_step:
        s = case.solver
        size = amplitude * scale_min
        if s.atol > 1e-3 * size or s.rtol > 1e-3 * amplitude:
            notes.append(
                f"note: solver {s.name!r} controls the error of the full state (rtol = {s.rtol:g}, atol = {s.atol:g}) "
                f"while the perturbation is {amplitude:g} of it: the measured rates may be limited by the "
                f"tolerances; lower solver.rtol and solver.atol (e.g. --set solver.rtol={1e-5 * amplitude:.0e} --set solver.atol={2.5e-8 * size:.0e})"
            )
    return notes


def run_seeded(model, case, group, amplitude: float, seed: int):
    """One run from the basic state seeded with the eigenvectors of the modes ``group``.

    Returns
    -------
    t : ndarray
        Stored times, s.
    amps : dict n -> complex ndarray (n_branches, n_times)
        Relative branch amplitudes a_b(t) (:func:`branch_amplitudes`).
    status, reason : str
        How the run ended.
    wall : float
        Wall time of the run, s.
    """
    u0, bases = seed_state(model, group, amplitude, seed=seed)
    status, reason = "complete", "reached t_end"
    start = _time.perf_counter()
    try:
        ds = simulate(case, initial=u0)
    except RunStopped as err:
        ds, status, reason = err.dataset, "stopped", str(err)
    wall = _time.perf_counter() - start
    if ds is None or ds.sizes["time"] < MIN_POINTS:
        raise RunStopped(f"verify: the run of modes {group} produced too few states ({reason})")
    states = np.stack([ds[f].values for f in model.fields], axis=1)
    return ds["time"].values, branch_amplitudes(model, states, bases), status, reason, wall


def fit_modes(t, amps: dict, order: int, nonlinear_ratio: float, decay_floor: float) -> dict:
    """``{(n, b): (omega, error, window samples)}``: each branch of one run fitted over its linear window.

    The window (:func:`fit_window`) ends where the products of all the run's
    waves, of relative size (summed amplitude)^order, could reach the mode.
    """
    total = np.sum([np.abs(a).sum(axis=0) for a in amps.values()], axis=0)
    out = {}
    for n, a_n in amps.items():
        for b, a in enumerate(a_n):
            m = fit_window(a, total, order, nonlinear_ratio, decay_floor)
            if m >= MIN_POINTS:
                omega, error = fit_exponential(t[:m], a[:m])
            else:
                omega = error = complex(math.nan, math.nan)
            out[(n, b)] = (omega, error, m)
    return out


def measure(
    case,
    modes=None,
    amplitude: float = 1e-6,
    single_run: bool = False,
    nonlinear_ratio: float = 1e-6,
    decay_floor: float = 1e-4,
    seed: int = 0,
) -> Measurement:
    """Run the case from seeded small perturbations and measure each mode's omega.

    Parameters
    ----------
    case : granpde.Case
        Scene, grid, solver and output times (``output.interval`` must resolve
        the fastest phase: |omega_r| interval < pi/2; ``output.t_end`` bounds
        the fit windows).  Its ``[initial]`` section is not used except for
        the mode numbers.
    modes : sequence of int, optional
        Mode numbers n; default the n of ``initial.modes``.
    amplitude : float
        Relative amplitude of each seeded wave (1).
    single_run : bool
        Seed every mode in one run; by default the modes are split into
        :func:`triad_free_groups`, one run each, so that quadratic products
        never reach a measured mode.
    nonlinear_ratio, decay_floor : float
        Window limits of :func:`fit_window`.
    seed : int
        Seed of the pseudo-random phases.
    """
    if not (0 < amplitude < 1):
        raise CaseError(f"--amplitude: must lie in (0, 1), got {amplitude!r}")
    ns = mode_numbers(case, modes)
    model = GranularFlowPDE(case)
    k_grid, om_sd, _ = linear.semidiscrete_dispersion(model)
    om_c, _ = linear.dispersion(model, k_grid[ns], discrete=False)
    cont = {n: list(om_c[:, j]) for j, n in enumerate(ns)}
    interval = case.output.interval
    fastest = float(np.abs(om_sd[:, ns].real).max())
    if fastest * interval >= 0.5 * np.pi:
        raise CaseError(
            f"output.interval: {interval:g} s does not resolve the fastest phase (|omega_r| = {fastest:.4g} rad/s); "
            f"use at most {0.25 * np.pi / fastest:.2g} s"
        )
    scale = model.basic_state_scale()
    notes = _solver_notes(case, amplitude, float(scale.min()))
    spec = SOLVERS[case.solver.name]
    dt = resolve_dt(model, case, spec)
    if spec.fixed_step and dt is not None:
        dt = fit_dt_to_interval(dt, interval)
    groups = [ns] if single_run else triad_free_groups(ns)
    order = 2 if single_run else 3

    results, wall, status, reason = {}, 0.0, "complete", "reached t_end"
    for gi, group in enumerate(groups):
        t, amps, run_status, run_reason, run_wall = run_seeded(model, case, group, amplitude, seed + gi)
        wall += run_wall
        if run_status != "complete":
            status, reason = run_status, run_reason
        for (n, b), (omega, error, m) in fit_modes(t, amps, order, nonlinear_ratio, decay_floor).items():
            w_sd = complex(om_sd[b, n])
            # continuous branches matched to the semi-discrete ones by nearest omega
            ic = int(np.argmin([abs(c - w_sd) for c in cont[n]]))
            w_c = complex(cont[n].pop(ic))
            results[(n, b)] = ModeResult(
                n=n, k=float(k_grid[n]), branch=b, omega=omega, error=error,
                omega_semidiscrete=w_sd, omega_continuous=w_c,
                omega_fully_discrete=_fully_discrete(spec if spec.fixed_step else None, dt, w_sd),
                window=(float(t[0]), float(t[max(m - 1, 0)])), points=m,
                times=t, amplitude=amps[n][b],
            )
    ordered = [results[key] for key in sorted(results)]
    short = [f"n={m.n} branch {m.branch}" for m in ordered if m.points < MIN_POINTS]
    if short:
        notes.append(
            f"note: no linear window of >= {MIN_POINTS} samples for {', '.join(short)}: the seeded waves are too large "
            f"for their products to stay below {nonlinear_ratio:g} of the mode (lower --amplitude), or the mode decays "
            f"too fast for output.interval"
        )
    return Measurement(case, ordered, amplitude, dt, wall, status, reason, notes, runs=len(groups))


# -------------------------------------------------------------------- reports
def time_discretisation_error(meas: Measurement) -> float:
    """Largest relative difference of omega_i between the fixed-step map and the semi-discrete theory (nan if adaptive)."""
    vals = [_rel(m.omega_fully_discrete.imag, m.omega_semidiscrete.imag) for m in meas.modes]
    vals = [v for v in vals if math.isfinite(v)]
    return max(vals) if vals else math.nan


def report_json(meas: Measurement) -> dict:
    """The ``--json`` object (omega in rad/s)."""
    D = meas.case.D

    def num(x):
        x = float(x)
        return x if math.isfinite(x) else None

    modes = []
    for m in meas.modes:
        values = (
            m.k * D, m.branch, m.omega.imag, m.omega.real, m.omega_semidiscrete.imag,
            m.omega_continuous.imag, m.rel_error_semidiscrete, m.rel_error_continuous,
        )
        modes.append({key: (val if key == "branch" else num(val)) for key, val in zip(JSON_MODE_KEYS, values)})
    return {
        "modes": modes,
        "max_rel_error_semidiscrete": num(meas.max_rel_error_semidiscrete),
        "max_rel_error_continuous": num(meas.max_rel_error_continuous),
    }


def report_dataset(meas: Measurement, curve_points: int = 400, tol: float | None = None):
    """The report as an :class:`xarray.Dataset`: measured modes and theory curves.

    Dimensions ``mode`` (measured (n, branch) pairs), ``branch``, ``k_grid``
    (the grid's rfft wavenumbers: semi-discrete curves), ``k_curve`` (a fine
    kD axis: continuous curves) and ``t_sample`` (the stored times): each
    mode's amplitude time series ``amplitude_abs``, ``amplitude_phase`` and
    the fitted line's intercept ``fit_log_amplitude0``, the evidence of its fit.
    """
    case = meas.case
    D = case.D
    ms = meas.modes
    col = lambda f: np.array([f(m) for m in ms])  # noqa: E731
    k_grid, om_sd, _ = linear.semidiscrete_dispersion(case)
    kmax = max(m.k for m in ms) if ms else k_grid[-1]
    k_curve = np.linspace(0.0, 1.25 * kmax, curve_points)
    om_c, _ = linear.dispersion(case, k_curve)
    sel = k_grid <= 1.25 * kmax
    data = {
        "n": ("mode", col(lambda m: m.n), {"units": "1", "long_name": "mode number (k = 2 pi n / L)"}),
        "branch": ("mode", col(lambda m: m.branch), {"units": "1", "long_name": "branch (0: largest semi-discrete growth rate)"}),
        "kD": ("mode", col(lambda m: m.k * D), {"units": "1", "long_name": "wavenumber times tube diameter"}),
        "lambda_over_D": ("mode", col(lambda m: 2 * np.pi / (m.k * D)), {"units": "1", "long_name": "wavelength over tube diameter"}),
        "window_start": ("mode", col(lambda m: m.window[0]), {"units": "s", "long_name": "start of the fit window"}),
        "window_end": ("mode", col(lambda m: m.window[1]), {"units": "s", "long_name": "end of the fit window"}),
        "window_points": ("mode", col(lambda m: m.points), {"units": "1", "long_name": "samples in the fit window"}),
        "rel_error_semidiscrete": ("mode", col(lambda m: m.rel_error_semidiscrete), {"units": "1", "long_name": "relative error of omega_i vs semi-discrete theory"}),
        "rel_error_continuous": ("mode", col(lambda m: m.rel_error_continuous), {"units": "1", "long_name": "relative error of omega_i vs continuous theory"}),
    }
    for part in ("i", "r"):
        get = (lambda w: w.imag) if part == "i" else (lambda w: w.real)
        what = "growth rate" if part == "i" else "angular frequency"
        data[f"omega_{part}_measured"] = ("mode", col(lambda m: get(m.omega)), {"units": "rad s-1", "long_name": f"measured {what}"})
        data[f"omega_{part}_error"] = ("mode", col(lambda m: get(m.error)), {"units": "rad s-1", "long_name": f"error estimate of the measured {what}"})
        for name, attr in (("semidiscrete", "omega_semidiscrete"), ("continuous", "omega_continuous"), ("fully_discrete", "omega_fully_discrete")):
            data[f"omega_{part}_{name}"] = ("mode", col(lambda m: get(getattr(m, attr))), {"units": "rad s-1", "long_name": f"{name.replace('_', ' ')} theory {what}"})
        data[f"curve_omega_{part}_semidiscrete"] = (("branch_curve", "k_grid"), get(om_sd[:, sel]), {"units": "rad s-1", "long_name": f"semi-discrete {what} on the grid wavenumbers"})
        data[f"curve_omega_{part}_continuous"] = (("branch_curve", "k_curve"), get(om_c), {"units": "rad s-1", "long_name": f"continuous {what}"})
    series = [m for m in ms if m.times is not None]
    if series:
        # every run of a report stores the same output times; the shortest one bounds the common axis
        n_t = min(m.times.size for m in series)
        t_axis = series[0].times[:n_t]
        amp = np.full((len(ms), n_t), np.nan)
        phase = np.full((len(ms), n_t), np.nan)
        for j, m in enumerate(ms):
            if m.amplitude is not None:
                amp[j] = np.abs(m.amplitude[:n_t])
                phase[j] = np.unwrap(np.angle(m.amplitude[:n_t]))
        data["amplitude_abs"] = (("mode", "t_sample"), amp, {"units": "1", "long_name": "modulus |a_b(t)| of the relative modal amplitude"})
        data["amplitude_phase"] = (("mode", "t_sample"), phase, {"units": "rad", "long_name": "unwrapped phase of a_b(t)"})
        data["fit_log_amplitude0"] = ("mode", col(lambda m: m.log_amplitude0), {"units": "1", "long_name": "intercept ln|a_b(0)| of the fitted line ln|a_b| = ln|a_b(0)| + omega_i t"})
    coords = {
        "k_grid": ("k_grid", k_grid[sel], {"units": "m-1", "long_name": "grid wavenumber"}),
        "k_curve": ("k_curve", k_curve, {"units": "m-1", "long_name": "wavenumber"}),
    }
    if series:
        coords["t_sample"] = ("t_sample", t_axis, {"units": "s", "long_name": "time since the start of each verification run"})
    attrs = file_attributes(
        case, "verify",
        solver_name=case.solver.name,
        solver_dt=meas.dt if meas.dt is not None else "adaptive",
        points=case.domain.points,
        length=case.length,
        amplitude=meas.amplitude,
        wall_time_s=meas.wall_time,
        runs=meas.runs,
        run_status=meas.status,
        stop_reason=meas.stop_reason,
        max_rel_error_semidiscrete=meas.max_rel_error_semidiscrete,
        max_rel_error_continuous=meas.max_rel_error_continuous,
        max_rel_time_discretisation_error=time_discretisation_error(meas),
        notes="\n".join(meas.notes),
    )
    if tol is not None:
        attrs["tolerance"] = tol
        attrs["verdict"] = verdict(meas, tol)
    return xr.Dataset({k: (v[0], v[1], v[2]) for k, v in data.items()}, coords=coords, attrs=attrs)


def report_table(meas: Measurement, tol: float | None = None) -> str:
    """The human-readable table (omega in rad/s)."""
    case = meas.case
    D = case.D
    head = (
        f"{'n':>3} {'kD':>7} {'lam/D':>7} {'br':>2} | {'omega_i meas':>13} {'+-':>8} {'semi-disc':>11} {'contin.':>11} "
        f"{'rel.err sd':>10} {'rel.err c':>10} | {'omega_r meas':>12} {'semi-disc':>11} {'contin.':>11}"
    )
    lines = [
        f"granpde verify {case.name}: {case.domain.points} points, dz = {case.dz:.4g} m = {case.dz / D:.4g} D, "
        f"scheme {case.numerics.scheme}, solver {case.solver.name}"
        + (f" (dt = {meas.dt:.4g} s)" if meas.dt is not None else " (adaptive)")
        + f", amplitude {meas.amplitude:g}",
        head,
        "-" * len(head),
    ]
    for m in meas.modes:
        flag = " *" if tol is not None and not m.rel_error_semidiscrete <= tol else ""
        lines.append(
            f"{m.n:3d} {m.k * D:7.4f} {2 * np.pi / (m.k * D):7.2f} {m.branch:2d} | {m.omega.imag:13.6f} {m.error.imag:8.1e} "
            f"{m.omega_semidiscrete.imag:11.6f} {m.omega_continuous.imag:11.6f} {m.rel_error_semidiscrete:10.2e} "
            f"{m.rel_error_continuous:10.2e} | {m.omega.real:12.5f} {m.omega_semidiscrete.real:11.5f} {m.omega_continuous.real:11.5f}{flag}"
        )
    td = time_discretisation_error(meas)
    if math.isfinite(td):
        lines.append(
            f"time step: the {case.solver.name} map's own growth rates ln R(h lambda)/h differ from the "
            f"semi-discrete ones by at most {td:.2e} (relative)"
        )
    lines.append(
        f"max rel. error of omega_i: {meas.max_rel_error_semidiscrete:.2e} vs semi-discrete, "
        f"{meas.max_rel_error_continuous:.2e} vs continuous; run {meas.wall_time:.1f} s ({meas.status})"
    )
    if tol is not None:
        lines.append(verdict(meas, tol))
    return "\n".join(lines)


def failures(meas: Measurement, tol: float) -> list[ModeResult]:
    """The modes whose omega_i differs from the semi-discrete theory by more than ``tol`` (relative)."""
    return [m for m in meas.modes if not m.rel_error_semidiscrete <= tol]


def verdict(meas: Measurement, tol: float) -> str:
    """``PASS: ...`` or ``FAIL: ...``: every mode within ``tol`` of the semi-discrete growth rate or not."""
    bad = failures(meas, tol)
    worst = f"largest relative error {meas.max_rel_error_semidiscrete:.2e}"
    if not meas.modes:
        return f"FAIL: no mode measured (tolerance {tol:g})"
    if bad:
        return (f"FAIL: {len(bad)} of {len(meas.modes)} modes differ from the semi-discrete growth rate by more than "
                f"the tolerance {tol:g} ({worst})")
    return f"PASS: all {len(meas.modes)} modes within {tol:g} of the semi-discrete growth rate ({worst})"
