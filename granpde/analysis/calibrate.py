"""Calibration of the plug-train closure on measured plug wavelengths.

A calibration file (TOML, ``cases/calibration/*.toml``) names a base case, a
table of runs (``data/table1.csv``), the free constants with their bounds and
the objective.  :func:`fit` chooses the free constants so that the linear
theory's fastest mode (:func:`granpde.analysis.regime.fastest`; with
``predictor = "open_tube"`` the wave an open tube fed at the top selects,
:func:`granpde.linear.open_tube_mode`) reproduces
the measured lambda/D of the training runs, subject to the fitted celerity
being >= ``celerity_min`` v_0 (downward or standing waves) at those runs
(``celerity_at = "train"``) or at every run's conditions (``"all"``: uses
the conditions only, never the held-out measurements);
:func:`predict` gives lambda/D and the celerity at every other run.

Objective (``objective``)::

    chi2:  sum_train ((lambda_model - lambda_measured)/sigma)^2
    abs:   sum_train |lambda_model - lambda_measured|/D

plus ``1e6 (1 + celerity_min - c/v_0)`` for each violated celerity bound and
``1e7`` for each bounded or training run with no growing mode, so that any
admissible set of constants beats any inadmissible one.
Search: a coarse grid (``grid_points`` per free constant, log-spaced for
``scale = "log"``) and a Nelder-Mead polish, in the unit cube of the bounds,
from the ``starts`` best grid points.
"""

from __future__ import annotations

import csv
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..case import load_case
from ..parameters import PARAMETERS, CaseError, NoBasicState, coerce, split_key
from . import regime

__all__ = ["Calibration", "Run", "load_calibration", "read_runs", "fit", "predict", "calibrate", "constant_predictor", "constant_bounds", "repeat_scatter",
           "condition_effect", "exact_model_odds"]

#: calibration-file keys: name -> (default, description)
KEYS = {
    "base_case": (None, "case file the runs modify (path relative to the calibration file)"),
    "data": (None, "CSV table of runs (run, d_min_um, d_max_um, W_g_per_s, lambda_over_D, sigma_lambda_over_D), "
                   "relative to the calibration file, the working directory or the source tree"),
    "objective": ("chi2", "chi2 (sum of squared errors over sigma) or abs (sum of |error| in D)"),
    "celerity_min": (0.0, "lower bound of the fitted celerity/v_0"),
    "celerity_at": ("train", "where the celerity bound applies: train (the training runs) or all (every run's conditions)"),
    "grid_points": (5, "points per free constant of the coarse search"),
    "starts": (3, "best grid points polished by Nelder-Mead"),
    "max_evaluations": (150, "Nelder-Mead evaluations per start"),
    "kD": ([0.01, 40.0, 240], "log-spaced kD search grid of the fastest mode: [min, max, points]"),
    "predictor": ("temporal", "which linear wave is compared with the measured lambda/D: temporal (the fastest-growing "
                              "mode of the periodic domain) or open_tube (the wave a tube fed at the top selects: "
                              "granpde.linear.open_tube_mode; forcing.mode is set to gravity)"),
    "free": ({}, "free constants: {\"section.key\" = {min, max, scale = \"log\" | \"linear\"}}"),
    "fixed": ({}, "case overrides applied to every run: {\"section.key\" = value}"),
}
OBJECTIVES = ("chi2", "abs")
PREDICTORS = ("temporal", "open_tube")


@dataclass(frozen=True)
class Run:
    """One measured run: conditions and the measured lambda/D +- sigma."""

    run: int
    grain_diameter: float  # m, mid-range of the sieve range
    mass_flow_rate: float  # kg/s
    lambda_over_D: float
    sigma: float


@dataclass(frozen=True)
class Free:
    key: str
    low: float
    high: float
    scale: str = "log"

    def value(self, x: float) -> float:
        """Unit-cube coordinate -> value."""
        x = min(max(x, 0.0), 1.0)
        if self.scale == "log":
            return math.exp(math.log(self.low) + x * (math.log(self.high) - math.log(self.low)))
        return self.low + x * (self.high - self.low)


@dataclass
class Calibration:
    """A validated calibration file."""

    path: Path
    base: object  # granpde.Case, with ``fixed`` applied
    runs: list[Run]
    free: list[Free]
    objective: str = "chi2"
    celerity_min: float = 0.0
    celerity_at: str = "train"
    grid_points: int = 5
    starts: int = 3
    max_evaluations: int = 150
    kD: np.ndarray = field(default_factory=lambda: regime.DEFAULT_KD)
    fixed: dict = field(default_factory=dict)
    predictor: str = "temporal"

    def run(self, number: int) -> Run:
        for r in self.runs:
            if r.run == number:
                return r
        raise CaseError(f"--train: no run {number} in {self.path.name} (runs: {', '.join(str(r.run) for r in self.runs)})")

    def case_for(self, run: Run, params: dict):
        """The base case at a run's conditions with the constants ``params``."""
        over = {"physics.grain_diameter": run.grain_diameter, "physics.mass_flow_rate": run.mass_flow_rate}
        over.update(params)
        return self.base.with_overrides(over)


def read_runs(path) -> list[Run]:
    """Runs of a Table-1-like CSV (``#`` comment lines; d in um, W in g/s)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    need = ("run", "d_min_um", "d_max_um", "W_g_per_s", "lambda_over_D", "sigma_lambda_over_D")
    if not rows or any(k not in rows[0] for k in need):
        raise CaseError(f"data: {path} must have the columns {', '.join(need)}")
    return [
        Run(
            int(r["run"]),
            0.5e-6 * (float(r["d_min_um"]) + float(r["d_max_um"])),
            1e-3 * float(r["W_g_per_s"]),
            float(r["lambda_over_D"]),
            float(r["sigma_lambda_over_D"]),
        )
        for r in rows
    ]


def _find_data(calib_path: Path, name: str) -> Path:
    """The data file: relative to the calibration file, the working directory, or the source tree's root.

    (The shipped calibration files live in the package, ``granpde/cases/calibration``, while the
    measurements stay in the repository's ``data/``.)
    """
    tried = [calib_path.parent / name, Path(name), Path(__file__).resolve().parents[2] / name]
    for candidate in tried:
        if candidate.is_file():
            return candidate
    raise CaseError(f"data: {name} not found (looked in {', '.join(str(t.parent) for t in tried)})")


def load_calibration(path, overrides: dict | None = None) -> Calibration:
    """Read and check a calibration file; unknown keys and bad values raise :class:`CaseError`."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise CaseError(f"{path}: no such calibration file") from None
    except tomllib.TOMLDecodeError as err:
        raise CaseError(f"{path}: not valid TOML: {err}") from None
    raw.update(overrides or {})
    for key in raw:
        if key not in KEYS:
            raise CaseError(f"{key}: unknown calibration key (allowed: {', '.join(KEYS)})")
    for key in ("base_case", "data"):
        if not isinstance(raw.get(key), str):
            raise CaseError(f"{key}: required, a path relative to {path.name}")
    objective = raw.get("objective", "chi2")
    if objective not in OBJECTIVES:
        raise CaseError(f"objective: must be one of {', '.join(OBJECTIVES)}; got {objective!r}")
    ints = {}
    for key in ("grid_points", "starts", "max_evaluations"):
        val = raw.get(key, KEYS[key][0])
        if not isinstance(val, int) or isinstance(val, bool) or val < 1 or (key == "grid_points" and val < 2):
            raise CaseError(f"{key}: expected an integer >= {2 if key == 'grid_points' else 1}, got {val!r}")
        ints[key] = val
    cmin = raw.get("celerity_min", 0.0)
    if isinstance(cmin, bool) or not isinstance(cmin, (int, float)):
        raise CaseError(f"celerity_min: expected a number, got {cmin!r}")
    where = raw.get("celerity_at", "train")
    if where not in ("train", "all"):
        raise CaseError(f"celerity_at: must be train or all, got {where!r}")
    predictor = raw.get("predictor", "temporal")
    if predictor not in PREDICTORS:
        raise CaseError(f"predictor: must be one of {', '.join(PREDICTORS)}; got {predictor!r}")
    kd = raw.get("kD", KEYS["kD"][0])
    if not (isinstance(kd, list) and len(kd) == 3 and 0 < kd[0] < kd[1] and isinstance(kd[2], int) and kd[2] >= 8):
        raise CaseError(f"kD: expected [min > 0, max > min, points >= 8], got {kd!r}")
    fixed = {}
    for dotted, value in dict(raw.get("fixed", {})).items():
        section, key = split_key(dotted)
        fixed[dotted] = coerce(section, key, value)
    free = []
    for dotted, spec in dict(raw.get("free", {})).items():
        section, key = split_key(dotted)
        if PARAMETERS[section][key].kind != "float":
            raise CaseError(f"free.{dotted}: only numeric keys can be free")
        if not isinstance(spec, dict) or set(spec) - {"min", "max", "scale"} or not {"min", "max"} <= set(spec):
            raise CaseError(f"free.{dotted}: expected {{min, max[, scale]}}, got {spec!r}")
        lo, hi = coerce(section, key, float(spec["min"])), coerce(section, key, float(spec["max"]))
        scale = spec.get("scale", "log")
        if scale not in ("log", "linear"):
            raise CaseError(f"free.{dotted}.scale: must be log or linear, got {scale!r}")
        if not lo < hi or (scale == "log" and lo <= 0):
            raise CaseError(f"free.{dotted}: need 0 < min < max for log scale (min < max for linear), got {lo}, {hi}")
        free.append(Free(dotted, lo, hi, scale))
    if not free:
        raise CaseError("free: no free constants")
    base = load_case(path.parent / raw["base_case"], fixed)
    if base.closure.model != "plug_train":
        raise CaseError(f"base_case: closure.model must be plug_train, got {base.closure.model!r}")
    if predictor == "open_tube":
        _open_tube_case(base)
    runs = read_runs(_find_data(path, raw["data"]))
    return Calibration(
        path=path,
        base=base,
        runs=runs,
        free=free,
        objective=objective,
        celerity_min=float(cmin),
        celerity_at=where,
        kD=np.geomspace(kd[0], kd[1], kd[2]),
        fixed=fixed,
        predictor=predictor,
        **ints,
    )


def _open_tube_case(case):
    """The case the open-tube predictor linearises: real gravity (a held periodic mean acts on k = 0 only).

    Raises CaseError naming ``predictor`` when A(k) is not a polynomial in k
    (the spectral plug-length filter), which the spatial theory needs.
    """
    from .. import linear

    if case.forcing.mode == "flow_rate":
        case = case.with_overrides({"forcing.mode": "gravity"})
    try:
        linear.polynomial_matrix(case)
    except ValueError as err:
        raise CaseError(f"predictor: open_tube needs the spatial theory, which refuses this case: {err}") from None
    return case


def mode(calib: Calibration, case) -> dict:
    """The predictor's wave at one case: ``lambda_over_D``, ``celerity_over_v0``, ``growth`` (1/s) and extras.

    ``temporal``: :func:`granpde.analysis.regime.fastest` on the kD grid;
    ``open_tube``: :func:`granpde.linear.open_tube_mode` (adds ``character``,
    ``omega`` (rad/s) and ``spatial_growth_D`` (-Im k D)); NaN where nothing grows,
    lambda inf and celerity NaN where the selected mode does not oscillate (no train),
    which the fit's penalties treat as no growing wave.
    """
    if calib.predictor == "temporal":
        return regime.fastest(case, calib.kD)
    from .. import linear

    case = _open_tube_case(case)
    m = linear.open_tube_mode(case, full=False)
    return {
        "lambda_over_D": m["wavelength"] / case.D,
        "celerity_over_v0": m["celerity"] / case.v0,
        "growth": m["temporal_growth"],
        "character": m["character"],
        "omega": m["omega"],
        "spatial_growth_D": m["spatial_growth"] * case.D,
    }


def predict(calib: Calibration, params: dict, runs) -> list[dict]:
    """The predictor's linear wave (:func:`mode`) at each run with the constants ``params``.

    Returns
    -------
    list of dict
        ``run``, ``lambda_over_D`` (NaN: no growing mode), ``measured``,
        ``sigma``, ``celerity_over_v0``, ``growth`` (1/s), ``error_D``
        (model minus measured), ``within_sigma``; ``refused`` (the
        :class:`NoBasicState`'s message, lambda NaN) where the constants give
        no basic state at that run; any other :class:`CaseError` is raised.
    """
    out = []
    for r in runs:
        try:
            case = calib.case_for(r, params)
        except NoBasicState as exc:
            # constants with no basic state at this run (physics.air_lag: the air would lift the
            # grains): no wave, which the fit's penalties steer away from; the reason is kept
            out.append({"run": r.run, "lambda_over_D": math.nan, "measured": r.lambda_over_D, "sigma": r.sigma,
                        "celerity_over_v0": math.nan, "growth": math.nan, "error_D": math.nan,
                        "within_sigma": False, "refused": str(exc)})
            continue
        f = mode(calib, case)
        err = f["lambda_over_D"] - r.lambda_over_D
        extra = {k: f[k] for k in ("character", "omega", "spatial_growth_D") if k in f}
        out.append(
            {
                "run": r.run,
                "lambda_over_D": float(f["lambda_over_D"]),
                "measured": r.lambda_over_D,
                "sigma": r.sigma,
                "celerity_over_v0": float(f["celerity_over_v0"]),
                "growth": float(f["growth"]),
                "error_D": float(err),
                "within_sigma": bool(math.isfinite(err) and abs(err) <= r.sigma),
                **extra,
            }
        )
    return out


def _loss(calib: Calibration, rows: list[dict], bound: list[dict]) -> float:
    """Objective of the training rows plus the penalties (see the module docstring)."""
    total = 0.0
    for row in rows:
        if not math.isfinite(row["lambda_over_D"]):
            total += 1e7
            continue
        e = row["error_D"]
        total += (e / row["sigma"]) ** 2 if calib.objective == "chi2" else abs(e)
    for row in bound:
        cel = row["celerity_over_v0"]
        if not math.isfinite(cel):
            total += 1e7
        elif cel < calib.celerity_min:
            total += 1e6 * (1.0 + calib.celerity_min - cel)
    return total


def _bound_runs(calib: Calibration, runs: list[Run]) -> list[Run]:
    """Runs whose celerity is bounded: the training runs, or one run per distinct condition."""
    if calib.celerity_at == "train":
        return runs
    seen, out = set(), []
    for r in calib.runs:
        if (r.grain_diameter, r.mass_flow_rate) not in seen:
            seen.add((r.grain_diameter, r.mass_flow_rate))
            out.append(r)
    return out


def fit(calib: Calibration, train: list[int]) -> dict:
    """Fit the free constants to the training runs (coarse grid, then Nelder-Mead).

    Returns
    -------
    dict
        ``params`` {key: value}, ``loss``, ``evaluations``, ``constraint_satisfied``
        (every bounded run grows with celerity/v_0 >= celerity_min),
        ``train_fit`` (:func:`predict` at the training runs).
    """
    import itertools

    from scipy.optimize import minimize

    runs = [calib.run(n) for n in train]
    bound = _bound_runs(calib, runs)
    conds = {(r.grain_diameter, r.mass_flow_rate) for r in runs}
    extra = [r for r in bound if (r.grain_diameter, r.mass_flow_rate) not in conds]
    nfree = len(calib.free)
    count = [0]
    cache = {}

    def params_of(x):
        return {f.key: f.value(xi) for f, xi in zip(calib.free, x)}

    def loss(x):
        x = tuple(float(min(max(xi, 0.0), 1.0)) for xi in x)
        if x not in cache:
            count[0] += 1
            rows = predict(calib, params_of(x), runs + extra)
            cache[x] = _loss(calib, rows[: len(runs)], rows if calib.celerity_at == "all" else rows[: len(runs)])
        return cache[x]

    axis = np.linspace(0.0, 1.0, calib.grid_points)
    grid = sorted(((loss(x), x) for x in itertools.product(axis, repeat=nfree)), key=lambda t: t[0])
    best = grid[0]
    step = 0.5 / (calib.grid_points - 1)
    for _, x0 in grid[: calib.starts]:
        simplex = [np.array(x0)] + [np.clip(np.array(x0) + step * np.eye(nfree)[i] * (1 if x0[i] < 0.5 else -1), 0, 1) for i in range(nfree)]
        res = minimize(
            loss, x0, method="Nelder-Mead",
            options={"initial_simplex": np.array(simplex), "maxfev": calib.max_evaluations, "xatol": 1e-4, "fatol": 1e-6},
        )
        x = tuple(float(min(max(xi, 0.0), 1.0)) for xi in res.x)
        if loss(x) < best[0]:
            best = (loss(x), x)
    params = params_of(best[1])
    rows = predict(calib, params, runs + extra)
    checked = rows if calib.celerity_at == "all" else rows[: len(runs)]
    ok = all(math.isfinite(r["lambda_over_D"]) and r["celerity_over_v0"] >= calib.celerity_min for r in checked)
    rows = rows[: len(runs)]
    return {"params": params, "loss": best[0], "evaluations": count[0], "constraint_satisfied": ok, "train_fit": rows}


def constant_predictor(calib: Calibration, train: list[int], heldout: list[int]) -> dict:
    """The mean of the training runs' lambda/D as the prediction for every held-out run."""
    mean = float(np.mean([calib.run(n).lambda_over_D for n in train]))
    errs = [(mean - calib.run(n).lambda_over_D, calib.run(n).sigma) for n in heldout]
    return {
        "lambda_over_D": mean,
        "within_sigma": sum(abs(e) <= s for e, s in errs),
        "mean_abs_error_D": float(np.mean([abs(e) for e, _ in errs])) if errs else math.nan,
    }


def constant_bounds(measured, sigma) -> dict:
    """The best any constant prediction can do on runs with means ``measured`` and spreads ``sigma`` (lambda/D).

    A model that predicts nearly the same lambda/D everywhere scores like a constant, so these are the scores it
    takes skill across conditions (the measured ordering) to beat.

    Parameters
    ----------
    measured, sigma : sequence of float, length n >= 1
        The runs' measured lambda/D and its standard deviation.

    Returns
    -------
    dict
        ``mean_abs_error_D``: the least mean |c - measured| over all constants c (the mean absolute deviation
        about the median), reached for c in ``mean_abs_error_at`` = [lo, hi] (the median; for even n the two
        middle values and everything between); ``within_sigma``: the most runs a constant puts within
        +-sigma (the deepest overlap of the intervals [m - sigma, m + sigma]), reached for c in the
        intervals ``within_sigma_at``; ``mean_abs_error_at_max_within_D``: the least mean |error| among the
        constants that reach that count.

    Notes
    -----
    sum_i |c - m_i| is convex and piecewise linear in c, flat between the two middle order statistics, so
    its minimum is at the median.  The count within +-sigma is piecewise constant with jumps at the
    interval ends; a maximal overlap begins at some left end L (the intervals containing L) and ends at
    the least right end among them.  Ends within 1e-9 count as inside (a floating-point end such as
    8.9 - 1.3 = 7.6000000000000005), as in ``open_tube_table1``'s scores; :func:`predict`'s per-run flag is
    exact (|error| <= sigma).
    """
    m = np.asarray(measured, dtype=float)
    s = np.asarray(sigma, dtype=float)
    if m.ndim != 1 or m.size == 0 or s.shape != m.shape:
        raise ValueError("constant_bounds: measured and sigma must be equal-length, non-empty sequences")
    ms = np.sort(m)
    n = m.size
    med = (ms[(n - 1) // 2], ms[n // 2])
    def err(c: float) -> float:
        return float(np.mean(np.abs(c - m)))

    regions = []
    for left in np.unique(m - s):
        inside = np.abs(left - m) <= s + 1e-9
        regions.append((int(inside.sum()), float(left), float(np.min((m + s)[inside]))))
    best = max(k for k, _, _ in regions)
    at = sorted({(lo, hi) for k, lo, hi in regions if k == best})
    # the convex error's least value on [lo, hi]: at the lower median clipped into it (the error is flat
    # up to the upper median, so that point is as good as any)
    best_err = min(err(float(np.clip(med[0], lo, hi))) for lo, hi in at)
    return {
        "n": int(n),
        "mean_abs_error_D": err(med[0]),
        "mean_abs_error_at": [float(med[0]), float(med[1])],
        "within_sigma": best,
        "within_sigma_at": [list(r) for r in at],
        "mean_abs_error_at_max_within_D": best_err,
    }


def repeat_scatter(runs: list[Run]) -> dict:
    """The scatter of one run about its condition's mean, from the runs repeated at the same d and W.

    Returns
    -------
    dict
        ``groups``: the repeated runs' numbers, one list per condition; ``scatter_D``: the pooled standard
        deviation s (in D) of one run's lambda/D about its condition's mean, nan without repeats; ``dof``: its
        degrees of freedom; ``mean_abs_error_D``: s sqrt(2/pi), the mean |error| expected of a model that
        knew every condition's mean exactly, if the scatter is normal.

    Notes
    -----
    s^2 = sum_groups sum_i (x_i - mean_g)^2 / sum_groups (n_g - 1).  The mean lambda/D of a run is itself
    an average over its images, so s is the run-to-run reproducibility, not the spread sigma within a run.
    """
    groups: dict[tuple, list[Run]] = {}
    for r in runs:
        groups.setdefault((r.grain_diameter, r.mass_flow_rate), []).append(r)
    rep = [g for g in groups.values() if len(g) > 1]
    ss = sum(float(np.sum((np.array([r.lambda_over_D for r in g]) - np.mean([r.lambda_over_D for r in g])) ** 2)) for g in rep)
    dof = sum(len(g) - 1 for g in rep)
    sd = math.sqrt(ss / dof) if dof else math.nan
    return {"groups": [[r.run for r in g] for g in rep], "scatter_D": sd, "dof": dof,
            "mean_abs_error_D": sd * math.sqrt(2 / math.pi)}


def condition_effect(runs: list[Run]) -> dict:
    """Whether lambda/D depends on the conditions (d, W) at all, beyond the scatter of repeated runs.

    Returns
    -------
    dict
        ``F``: the one-way analysis-of-variance ratio MS_between/MS_within over the conditions;
        ``dof``: [k - 1, N - k] (k conditions, N runs); ``p_value``: the chance of an F at least this
        large if lambda/D were the same at every condition (normal scatter, equal variances); nan
        without repeats, with a single condition, or with every run equal; F = inf and p = 0 when the
        repeats agree exactly and the conditions differ.

    Notes
    -----
    MS_between = sum_c n_c (mean_c - mean)^2/(k - 1), MS_within = sum_c sum_i (x_i - mean_c)^2/(N - k)
    (the pooled scatter of :func:`repeat_scatter`, squared); p = 1 - F_{k-1, N-k}(F).
    """
    from scipy.stats import f as fisher

    groups: dict[tuple, list[float]] = {}
    for r in runs:
        groups.setdefault((r.grain_diameter, r.mass_flow_rate), []).append(r.lambda_over_D)
    x = np.array([v for g in groups.values() for v in g])
    k, n = len(groups), x.size
    between = sum(len(g) * (np.mean(g) - x.mean()) ** 2 for g in groups.values())
    within = sum(float(np.sum((np.array(g) - np.mean(g)) ** 2)) for g in groups.values())
    if k < 2 or n - k < 1 or (within == 0 and between == 0):
        return {"F": math.nan, "dof": [k - 1, n - k], "p_value": math.nan}
    if within == 0:  # repeats that agree exactly and conditions that differ: the effect is certain
        return {"F": math.inf, "dof": [k - 1, n - k], "p_value": 0.0}
    F = (between / (k - 1)) / (within / (n - k))
    return {"F": float(F), "dof": [k - 1, n - k], "p_value": float(fisher.sf(F, k - 1, n - k))}


def exact_model_odds(sigma, scatter: float, within: int, error_D: float, draws: int = 200_000, seed: int = 15) -> dict:
    """The chance that a model exact on every condition's mean meets a held-out target, given the run scatter.

    A run's measured lambda/D is its condition's mean plus a normal error of standard deviation
    ``scatter`` (D); the exact model's error on a held-out run is that error alone.

    Parameters
    ----------
    sigma : sequence of float, length n
        The held-out runs' measured spread (a prediction within +-sigma counts).
    scatter : float
        One run's scatter about its condition's mean, D (:func:`repeat_scatter`).
    within, error_D : int, float
        The targets: at least ``within`` of the n within +-sigma and a mean |error| under ``error_D``.

    Returns
    -------
    dict
        ``p_within``: P(count >= within), exact; ``p_error``: P(mean |error| < error_D); ``p_both``: both
        at once (Monte Carlo, ``draws`` samples, seeded); ``expected_within``: the mean count.

    Notes
    -----
    Run i is within +-sigma_i with probability p_i = erf(sigma_i/(scatter sqrt 2)); the count is
    Poisson-binomial, its distribution built one run at a time.  With scatter = 0 the model is exact.
    """
    sigma = np.asarray(sigma, dtype=float)
    if scatter == 0:
        return {"p_within": float(np.sum(sigma >= 0) >= within), "p_error": float(error_D > 0),
                "p_both": float(np.sum(sigma >= 0) >= within and error_D > 0), "expected_within": float(sigma.size)}
    p = np.array([math.erf(s / (scatter * math.sqrt(2.0))) for s in sigma])
    dist = np.zeros(sigma.size + 1)
    dist[0] = 1.0
    for pi in p:
        dist[1:] = dist[1:] * (1 - pi) + dist[:-1] * pi
        dist[0] *= 1 - pi
    err = np.abs(np.random.default_rng(seed).normal(0.0, scatter, (draws, sigma.size)))
    count = np.sum(err <= sigma, axis=1)
    small = err.mean(axis=1) < error_D
    return {"p_within": float(dist[within:].sum()), "p_error": float(small.mean()),
            "p_both": float(np.mean(small & (count >= within))), "expected_within": float(p.sum())}


#: issue 15's held-out targets, for six held-out runs: 4 of 6 within +-sigma, a mean |error| under 2.0 D
TARGET_WITHIN_FRACTION = 4 / 6
TARGET_ERROR_D = 2.0


def exact_model(sigma, repeats: dict) -> dict:
    """:func:`exact_model_odds` of the targets at the repeats' pooled scatter and at its upper 95 % bound.

    The targets are :data:`TARGET_WITHIN_FRACTION` of the held-out runs (rounded up) and
    :data:`TARGET_ERROR_D`.  The bound is s sqrt(dof/chi2_{0.05, dof}) (one-sided; the scatter's
    estimate has only the repeats' few degrees of freedom).
    """
    from scipy.stats import chi2

    within = math.ceil(TARGET_WITHIN_FRACTION * len(sigma) - 1e-9)
    s, dof = repeats["scatter_D"], repeats["dof"]
    out = {"targets": {"within_sigma": within, "mean_abs_error_D": TARGET_ERROR_D}, "scatter_D": s}
    if not dof:
        return {**out, "odds": None, "scatter_upper95_D": math.nan, "odds_upper95": None}
    hi = s * math.sqrt(dof / chi2.ppf(0.05, dof))
    return {**out, "odds": exact_model_odds(sigma, s, within, TARGET_ERROR_D),
            "scatter_upper95_D": hi, "odds_upper95": exact_model_odds(sigma, hi, within, TARGET_ERROR_D)}


def calibrate(calib: Calibration, train: list[int]) -> dict:
    """Fit on ``train``, predict every other run; the report ``granpde calibrate --json`` prints."""
    heldout = [r.run for r in calib.runs if r.run not in train]
    res = fit(calib, train)
    preds = predict(calib, res["params"], [calib.run(n) for n in heldout])
    errs = [abs(p["error_D"]) for p in preds]
    out = {
        "calibration": str(calib.path),
        "base_case": calib.base.name,
        "objective": calib.objective,
        "predictor": calib.predictor,
        "celerity_min": calib.celerity_min,
        "celerity_at": calib.celerity_at,
        "free": {f.key: {"min": f.low, "max": f.high, "scale": f.scale} for f in calib.free},
        "fixed": calib.fixed,
        "params": res["params"],
        "loss": res["loss"],
        "evaluations": res["evaluations"],
        "constraint_satisfied": res["constraint_satisfied"],
        "train": list(train),
        "train_fit": res["train_fit"],
        "predictions": preds,
        "n_heldout": len(preds),
        "within_sigma": sum(p["within_sigma"] for p in preds),
        "mean_abs_error_D": float(np.mean(errs)) if errs and all(map(math.isfinite, errs)) else math.nan,
        "celerity_nonnegative_all": all(
            p["celerity_over_v0"] >= 0 for p in [*preds, *res["train_fit"]] if math.isfinite(p["celerity_over_v0"])
        ) and all(math.isfinite(p["celerity_over_v0"]) for p in [*preds, *res["train_fit"]]),
        "constant_predictor": constant_predictor(calib, train, heldout),
        # what no constant can beat: a prediction without the measured trend scores no better
        "repeats": repeat_scatter(calib.runs),
        "best_constant": constant_bounds([calib.run(n).lambda_over_D for n in heldout], [calib.run(n).sigma for n in heldout])
        if heldout else None,
        # and what the data allow at best: is there a condition effect to predict, and how often would a model
        # exact on every condition's mean meet the targets through the run-to-run scatter
        "condition_effect": condition_effect(calib.runs),
        "exact_model": exact_model([calib.run(n).sigma for n in heldout], repeat_scatter(calib.runs)) if heldout else None,
    }
    return out
