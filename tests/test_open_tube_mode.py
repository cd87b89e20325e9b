"""The open tube's selected wave (granpde.linear.open_tube_mode) against exact answers and the spatial theory."""

import math

import numpy as np
import pytest

from granpde import CaseError, linear, load_case
from granpde.analysis import calibrate as cal

from .conftest import CASES, ROOT

OPEN = CASES / "open_tube.toml"
CONVECTIVE = CASES / "open_tube_convective.toml"


def _gl(mu, U, q, Omega, c1=0.0):
    """1x1 coefficients of lambda(k) = mu - iU(k - q) - (1 + i c1)(k - q)^2 - i Omega (omega = i lambda).

    The complex Ginzburg-Landau symbol: temporal maximum mu at k = q, group velocity U;
    saddle k_0 = q - iU/(2(1 + i c1)), omega_0 = Omega + i mu - i U^2/(4(1 + i c1)).
    """
    d = 1.0 + 1j * c1
    A0 = mu + 1j * U * q - d * q * q - 1j * Omega
    A1 = -1j * U + 2.0 * d * q
    A2 = -d
    return [np.array([[A0]]), np.array([[A1]]), np.array([[A2]])]


def _gl_saddle(mu, U, q, Omega, c1=0.0):
    d = 1.0 + 1j * c1
    return q - 1j * U / (2.0 * d), Omega + 1j * mu - 1j * U * U / (4.0 * d)


def test_convective_ginzburg_landau_selects_the_most_amplified_frequency():
    """mu < U^2/4: the largest spatial growth of the k+ root is at omega = Omega, -Im k = (U - (U^2 - 4 mu)^1/2)/2."""
    mu, U, q, Omega = 1.0, 3.0, 2.0, 5.0
    m = linear._open_tube_mode(_gl(mu, U, q, Omega), 1.0)
    k0, w0 = _gl_saddle(mu, U, q, Omega)
    assert m["character"] == "convective"
    assert m["omega0"] == pytest.approx(w0, abs=1e-8) and m["k0"] == pytest.approx(k0, abs=1e-8)
    assert m["omega"] == pytest.approx(Omega, abs=1e-6)
    assert m["k"] == pytest.approx(q - 0.5j * (U - math.sqrt(U * U - 4 * mu)), abs=1e-8)
    assert m["wavelength"] == pytest.approx(2 * math.pi / q, rel=1e-8)
    assert m["celerity"] == pytest.approx(Omega / q, rel=1e-6)
    assert m["temporal_growth"] == pytest.approx(mu, rel=1e-9) and m["group_velocity"] == pytest.approx(U, rel=1e-7)
    assert m["method"] == "continuation"


@pytest.mark.parametrize("c1", [0.0, 0.7])
def test_absolute_ginzburg_landau_selects_the_saddle(c1):
    """mu > U^2/(4(1 + c1^2)): the global mode oscillates at Re omega_0 with the saddle's k_0 (exact)."""
    mu, U, q, Omega = 3.0, 2.0, 2.0, 5.0
    m = linear._open_tube_mode(_gl(mu, U, q, Omega, c1), 1.0)
    k0, w0 = _gl_saddle(mu, U, q, Omega, c1)
    assert m["character"] == "absolute" and m["method"] == "pinch"
    assert m["omega0"] == pytest.approx(w0, abs=1e-8) and m["k0"] == pytest.approx(k0, abs=1e-8)
    assert m["omega"] == pytest.approx(w0.real, abs=1e-8)
    assert m["wavelength"] == pytest.approx(2 * math.pi / k0.real, rel=1e-8)
    assert m["celerity"] == pytest.approx(w0.real / k0.real, rel=1e-8)


def test_the_two_rules_meet_at_the_convective_absolute_boundary():
    """On either side of mu = U^2/4 the selected k tends to the saddle k_0 = q - iU/2."""
    U, q, Omega = 2.0, 2.0, 5.0
    below = linear._open_tube_mode(_gl(1.0 - 1e-6, U, q, Omega), 1.0)
    above = linear._open_tube_mode(_gl(1.0 + 1e-6, U, q, Omega), 1.0)
    assert below["character"] == "convective" and above["character"] == "absolute"
    assert abs(below["k"] - above["k"]) < 3e-3 and abs(above["k"] - (q - 1j)) < 1e-6
    assert below["omega"] == pytest.approx(above["omega"], abs=1e-5)  # the growth is flat there: sqrt(omega)


def test_stable_symbol_gives_nan():
    m = linear._open_tube_mode(_gl(-1.0, 2.0, 2.0, 5.0), 1.0)
    assert m["character"] == "stable" and math.isnan(m["wavelength"]) and math.isnan(m["celerity"])


def test_run1_tube_is_absolute_at_pinch_points_saddle():
    """cases/open_tube.toml: the same omega_0, k_0 as pinch_point (its saddle pinches); lambda = 2 pi/Re k_0."""
    case = load_case(OPEN)
    p = linear.pinch_point(case)
    m = linear.open_tube_mode(case)
    assert p["pinch"] and m["character"] == p["character"] == "absolute"
    assert p["k_continued"] == pytest.approx(p["k0"], rel=1e-9)  # the continuation itself reached this saddle
    assert m["omega0"] == pytest.approx(p["omega0"], rel=1e-9) and m["k0"] == pytest.approx(p["k0"], rel=1e-9)
    assert m["omega"] == pytest.approx(p["omega0"].real, rel=1e-9)
    assert m["wavelength"] / case.D == pytest.approx(2 * math.pi / (p["k0"].real * case.D), rel=1e-9)
    assert m["wavelength"] / case.D == pytest.approx(29.1128, rel=1e-4)


def test_pinch_point_reports_the_highest_pinch_not_where_its_continuation_ends():
    """cases/open_tube_convective.toml: the continuation ends on a pinch at -173.45i 1/s (k D = -1.398i);
    the highest pinch, the absolute growth rate, is the long-wave saddle at -0.0611i that the
    multi-start search finds: pinch_point reports that one (still convective)."""
    case = load_case(CASES / "open_tube_convective.toml")
    p = linear.pinch_point(case)
    m = linear.open_tube_mode(case)
    assert p["pinch"] and p["character"] == "convective" == m["character"]
    assert p["omega0"] == pytest.approx(m["omega0"], rel=1e-9, abs=1e-12)
    assert p["absolute_growth"] == pytest.approx(-0.061133, rel=1e-4)
    assert abs(p["k_continued"] * case.D - (-1.3979j)) < 1e-3  # where the continuation stopped


def test_downstream_root_jumps_at_the_absolute_frequency():
    """Why k_0 and not the k+ root at real Re omega_0: on an absolutely unstable tube that root jumps there."""
    case = load_case(OPEN)
    w = linear.open_tube_mode(case)["omega"]
    br = linear.spatial_branches(case, [w * (1 - 1e-3), w * (1 + 1e-3)])
    kD = br["k_growing"] * case.D
    assert abs(kD[0] - kD[1]) > 0.1  # measured: 0.333 - 0.087i against -0.005 + 0.005i


def test_convective_tube_is_the_maximum_of_spatial_branches():
    """cases/open_tube_convective.toml: the selected root is the most amplified k+ root of spatial_branches,
    and no sampled real frequency amplifies more."""
    case = load_case(CONVECTIVE)
    m = linear.open_tube_mode(case)
    assert m["character"] == "convective" and not m["at_edge"]
    assert m["method"] == "continuation"  # found by its own continuation, not by the spatial_branches fallback
    br = linear.spatial_branches(case, [m["omega"]])
    assert br["k_growing"][0] == pytest.approx(m["k"], rel=1e-8)
    scan = linear.spatial_branches(case, np.linspace(0.5, 2.0, 7) * m["omega"])
    assert scan["spatial_growth"].max() <= m["spatial_growth"] * (1 + 1e-9)
    # measured: 4.316 Hz, -Im k = 10.017 1/m, lambda = 34.53 D, celerity 0.948 v_0
    assert m["wavelength"] / case.D == pytest.approx(34.530, rel=1e-3)


def test_predictor_key_is_validated(tmp_path):
    base = CASES / "table1" / "run01.toml"
    (tmp_path / "t.csv").write_text((ROOT / "data" / "table1.csv").read_text())
    free = '[free."physics.grain_viscosity"]\nmin = 2.0\nmax = 200.0\n'
    path = tmp_path / "c.toml"
    path.write_text(f'base_case = "{base.as_posix()}"\ndata = "t.csv"\npredictor = "spatial"\n{free}')
    with pytest.raises(CaseError, match="predictor"):
        cal.load_calibration(path)
    path.write_text(f'base_case = "{base.as_posix()}"\ndata = "t.csv"\npredictor = "open_tube"\n'
                    '[fixed]\n"closure.plug_length" = "spectral"\n"physics.plug_length_a" = 1e-3\n' + free)
    with pytest.raises(CaseError, match="predictor: open_tube"):
        cal.load_calibration(path)
    path.write_text(f'base_case = "{base.as_posix()}"\ndata = "t.csv"\n{free}')
    assert cal.load_calibration(path).predictor == "temporal"


def test_open_tube_predictor_rows():
    """The open_tube predictor's rows: the linear.open_tube_mode wave of the run with gravity forcing."""
    calib = cal.load_calibration(CASES / "calibration" / "table1_open_tube.toml")
    params = {"physics.wall_exponent": 2.0, "physics.granular_pressure": 0.114, "physics.grain_viscosity": 2.01}
    row = cal.predict(calib, params, [calib.run(1)])[0]
    case = calib.case_for(calib.run(1), params).with_overrides({"forcing.mode": "gravity"})
    m = linear.open_tube_mode(case)
    assert row["character"] == m["character"] == "convective"
    assert row["lambda_over_D"] == pytest.approx(m["wavelength"] / case.D, rel=1e-12)
    assert row["celerity_over_v0"] == pytest.approx(m["celerity"] / case.v0, rel=1e-12)
    assert row["omega"] == pytest.approx(m["omega"], rel=1e-12)


def test_non_oscillating_absolute_mode_is_no_train():
    """q = 0, Omega = 0: the saddle k_0 = -iU/2 has Re k_0 = 0; the tube grows in place without a wavelength."""
    m = linear._open_tube_mode(_gl(3.0, 2.0, 0.0, 0.0), 1.0)
    assert m["character"] == "absolute" and not m["oscillating"]
    assert m["wavelength"] == math.inf and math.isnan(m["celerity"])


@pytest.mark.slow
def test_open_tube_calibration_recovers_eta(tmp_path):
    """Synthetic 'measured' wavelengths from the open-tube predictor at eta = 17 Pa s: the fit finds eta again."""
    base = CASES / "table1" / "run01.toml"
    free = '[free."physics.grain_viscosity"]\nmin = 2.0\nmax = 200.0\nscale = "log"\n'
    fixed = '[fixed]\n"physics.granular_pressure" = 0.2\n"physics.wall_exponent" = 4.0\n'
    head = f'base_case = "{base.as_posix()}"\npredictor = "open_tube"\ngrid_points = 3\nstarts = 1\nmax_evaluations = 60\ncelerity_min = -100.0\n'
    (tmp_path / "t.csv").write_text((ROOT / "data" / "table1.csv").read_text())
    path = tmp_path / "c.toml"
    path.write_text(head + 'data = "t.csv"\n' + fixed + free)
    calib = cal.load_calibration(path)
    truth = {"physics.grain_viscosity": 17.0}
    lines = ["run,d_min_um,d_max_um,W_g_per_s,lambda_over_D,sigma_lambda_over_D"]
    for run, lo, hi, W in [(1, 212, 300, 0.52), (2, 212, 300, 0.67), (3, 106, 212, 0.60), (4, 106, 212, 0.80)]:
        r = cal.Run(run, 0.5e-6 * (lo + hi), 1e-3 * W, 0.0, 1.0)
        lines.append(f"{run},{lo},{hi},{W},{cal.predict(calib, truth, [r])[0]['lambda_over_D']!r},1.0")
    (tmp_path / "s.csv").write_text("\n".join(lines) + "\n")
    path.write_text(head + 'data = "s.csv"\n' + fixed + free)
    calib = cal.load_calibration(path)
    res = cal.fit(calib, [1, 3, 4])
    assert res["params"]["physics.grain_viscosity"] == pytest.approx(17.0, rel=2e-3)
    out = cal.predict(calib, res["params"], [calib.run(2)])[0]
    assert abs(out["error_D"]) < 1e-2
