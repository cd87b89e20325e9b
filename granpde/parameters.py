"""The parameter table: every case-file key with its default, unit and meaning.

This table is the single source of truth for the case schema (in the spirit of
veros' ``SETTINGS``): the loader rejects keys that are not listed here, checks
each value against its entry, and types ``--set section.key=value`` overrides
from it.  ``granpde info --keys`` prints it.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["MODEL_FIELDS", "PARAMETERS", "SCHEMES", "SECTIONS", "SOLVER_NAMES", "CaseError", "NoBasicState", "Param"]

#: fields of each closure family (``closure.model``), in state-row order
MODEL_FIELDS = {"paper": ("p", "v"), "plug_train": ("p", "v", "c")}
#: spatial schemes (``numerics.scheme``), implemented in :mod:`granpde.stencils`
SCHEMES = ("upwind1", "upwind2", "centred", "spectral")
#: the Rosenbrock solvers' error scales (``solver.error_norm``, :class:`granpde.solvers.rodas4.StepController`)
ERROR_NORMS = ("state", "perturbation")
#: names of the registered solvers (``solver.name``): the keys of
#: :data:`granpde.solvers.SOLVERS`, which checks on import that they agree
SOLVER_NAMES = (
    "euler", "rk4", "pypde-euler", "pypde-rk4", "pypde-euler-adaptive", "pypde-rk45", "pypde-implicit",
    "pypde-crank-nicolson", "scipy-bdf", "scipy-lsoda", "scipy-rk45", "rodas4", "rodas5p", "etdrk4",
)


class CaseError(ValueError):
    """An invalid case: the message names the key and the reason, on one line."""


class NoBasicState(CaseError):
    """A well-formed case whose conditions have no basic state (``physics.air_lag``: the air's counterflow would
    carry the whole weight).  The analyses that range over conditions or constants (calibrate, regime) count it
    as no wave; every other :class:`CaseError` (a wrong key or combination) still stops them."""


@dataclass(frozen=True)
class Param:
    """One case-file key.

    Parameters
    ----------
    default
        Value used when the key is absent (``None``: optional, no value).
    unit : str
        SI unit of the value ("1" for dimensionless, "" for non-numeric).
    description : str
        One line for users.
    kind : str
        ``float``, ``int``, ``bool``, ``str``, ``choice`` or ``modes``.
    choices : tuple of str
        Allowed values for ``kind == "choice"``.
    check : callable, optional
        ``check(value) -> str | None``; returns the reason when the value is
        physically impossible.
    """

    default: Any
    unit: str
    description: str
    kind: str = "float"
    choices: tuple[str, ...] = ()
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)


def _positive(x):
    return None if x > 0 else "must be > 0"


def _nonneg(x):
    return None if x >= 0 else "must be >= 0"


def _open_unit(x):
    return None if 0 < x < 1 else "must lie in (0, 1)"


def _angle(x):
    return None if 0 < x < 90 else "must lie in (0, 90) degrees"


def _gamma(x):
    return None if x >= 1 else "must be >= 1"


#: bytes per grid point below which no run goes (3 fields, about 100 working
#: copies of the state in the solvers): with the physical memory, the upper
#: bound of ``domain.points``
BYTES_PER_POINT_MIN = 3 * 8 * 100


def max_points() -> int:
    """Upper bound of ``domain.points``: the machine's physical memory over :data:`BYTES_PER_POINT_MIN`."""
    import os

    try:
        memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # not a POSIX system: no bound from here
        return 2**62
    return int(memory // BYTES_PER_POINT_MIN)


def _points(n):
    if n < 8:
        return "must be >= 8"
    top = max_points()
    return None if n <= top else f"must be at most {top} on this machine (its memory at {BYTES_PER_POINT_MIN} bytes per point)"


def _fraction(x):
    return None if 0 < x <= 1 else "must lie in (0, 1]"


def _cmax(x):
    return None if 0 < x < 1 else "must lie in (0, 1)"


_F, _I, _B, _S, _C = "float", "int", "bool", "str", "choice"

#: Every key of a case file, by section.
PARAMETERS: dict[str, dict[str, Param]] = {
    "physics": {
        "grain_diameter": Param(1.25e-4, "m", "grain diameter d", check=_positive),
        "tube_diameter": Param(1.0e-2, "m", "tube diameter D = 2R", check=_positive),
        "mass_flow_rate": Param(5.0e-3, "kg/s", "grain mass flow rate W", check=_positive),
        "grain_density": Param(2500.0, "kg/m^3", "grain material density rho_s", check=_positive),
        "compactness": Param(0.6, "1", "basic-state compactness c_0", check=_open_unit),
        "redirection": Param(0.5, "1", "Janssen redirection coefficient kappa", check=_positive),
        "friction_angle_deg": Param(32.0, "degree", "grain friction angle; mu_s = tan(angle)", check=_angle),
        "surface_tension": Param(0.072, "N/m", "air-water surface tension Gamma; b = Gamma/D", check=_nonneg),
        "capillary_b": Param(None, "1", "capillary factor b of the closures as a pure number, as eq. 6 needs (overrides Gamma/D, whose SI value in Pa is used as that number)", check=_nonneg),
        "capillary_law": Param("gamma_over_D", "", "how b follows from Gamma: gamma_over_D (the paper's b = Gamma/D, its SI value in Pa used as a number) "
                               "or weber (b = Gamma/(rho_s v_0^2 D), the inverse Weber number of the basic flow: a pure number, "
                               "and the basic grain stress rho_s b v_0^2/(2 kappa) is the capillary stress Gamma/(2 kappa D)), "
                               "or weber_bond (b = Gamma/(rho_s D (v_0^2 + g d)) = 1/(We + Bo): the capillary stress over the grains' "
                               "dynamic pressure plus their weight per grain layer)",
                               _C, ("gamma_over_D", "weber", "weber_bond")),
        "plug_length_a": Param(0.0, "m", "plug-length constant a of the factor exp(-a k)", check=_nonneg),
        "p_atm": Param(1.0e5, "Pa", "basic-state (atmospheric) pressure P_0", check=_positive),
        "gamma": Param(1.4, "1", "ratio of specific heats of the air (isentropic)", check=_gamma),
        "air_viscosity": Param(1.8e-5, "Pa s", "dynamic viscosity of the air mu_a", check=_positive),
        "gravity": Param(9.81, "m/s^2", "gravitational acceleration g (z points down)", check=_nonneg),
        # plug-train closure (closure.model = "plug_train")
        "wall_exponent": Param(20.0, "1", "plug-train wall stress exponent n in (c/c_0)^n", check=_nonneg),
        "granular_pressure": Param(0.2, "Pa", "plug-train granular pressure scale Pi_0", check=_nonneg),
        "max_compactness": Param(0.64, "1", "random close packing c_max of the plug-train closure", check=_cmax),
        "grain_viscosity": Param(100.0, "Pa s", "plug-train grain viscosity eta (viscosity_law = constant)", check=_nonneg),
        "viscosity_law": Param("constant", "", "plug-train grain viscosity: constant (eta = grain_viscosity) or inertial "
                               "(eta = grain_viscosity_number rho_s d (g d)^(1/2), the grain-inertia scale of dense granular flow)",
                               _C, ("constant", "inertial")),
        "grain_viscosity_number": Param(None, "1", "eta/(rho_s d (g d)^(1/2)) for viscosity_law = inertial", check=_nonneg),
        "dense_viscosity_exponent": Param(0.0, "1", "plug train: beta of the dense-limit viscosity eta(c) = eta ((c_max - c_0)/(c_max - c))^beta "
                                          "(Krieger-Dougherty; dense granular rheology), which diverges at random close packing; "
                                          "eta(c_0) = eta, so the linear theory is unchanged; 0 = constant eta", check=_nonneg),
        "grain_diffusivity": Param(0.0, "m^2/s", "plug train: diffusivity D_c of the compactness, a grain flux -D_c c_z added to c v "
                                   "(a grain-scale front width, about D_c/v_0; 0 = none)", check=_nonneg),
        "grain_diffusivity_number": Param(None, "1", "plug train: D_c/(d v_0), the compactness diffusivity in grain diameters times the "
                                          "basic speed (overrides grain_diffusivity: give one of them)", check=_nonneg),
        "air_weight_share": Param(0.0, "1", "plug train, periodic domain: share phi of the grains' weight carried in the basic state by a mean air-pressure gradient (the wall carries 1 - phi)",
                                  check=lambda x: None if 0 <= x < 1 else "must lie in [0, 1)"),
        "air_lag": Param(None, "1", "plug train: share xi of the basic grain speed by which the mean air lags the grains (air at "
                         "(1 - xi) v_0; 1 = air at rest, no net air flow; 1/(1 - c_0) = a hopper sealed to the air, refilled by air drawn "
                         "up the tube): its Darcy counterflow carries "
                         "phi = xi (1 - c_0) Lambda v_0/g of the weight, Lambda = mu_a/(rho_s c_0 K(c_0)) (sets air_weight_share "
                         "from the conditions: give one of them)", check=_nonneg),
    },
    "closure": {
        "model": Param("paper", "", "closure family: frozen-c paper model or variable-c plug train", _C, tuple(MODEL_FIELDS)),
        "wall_stress_sign": Param("resistive", "", "wall stress resists motion, or the published (anti-damping) sign", _C, ("resistive", "published")),
        "coefficients": Param("exact", "", "wall term as written, or scaled to the printed B_5", _C, ("exact", "published")),
        "plug_length": Param("fixed", "", "exp(-a k): constant with k = 2 pi/plug_wavelength, or Fourier multiplier exp(-a|k|)", _C, ("fixed", "spectral")),
        "plug_wavelength": Param(None, "m", "plug wavelength for plug_length = fixed (default: domain length)", check=_positive),
        "filter_grain_stress": Param(True, "", "apply the plug-length factor to the grain-stress closure", _B),
        "filter_wall_stress": Param(True, "", "apply the plug-length factor to the wall-stress closure", _B),
    },
    "terms": {
        "pressure_advection": Param(True, "", "-v dP/dz in the air-pressure equation", _B),
        "compression": Param(True, "", "-gamma P/(1-c) dv/dz in the air-pressure equation", _B),
        "pressure_diffusion": Param(True, "", "Darcy diffusion B(P) d2P/dz2 in the air-pressure equation", _B),
        "nonlinear_diffusion": Param(True, "", "B follows the local P (false: B = B_1 frozen at P_0)", _B),
        "pressure_gradient": Param(True, "", "-dP/dz force on the grains", _B),
        "grain_advection": Param(True, "", "-v dv/dz grain inertia", _B),
        "grain_stress": Param(True, "", "-d(sigma_zz)/dz grain-stress closure", _B),
        "wall_stress": Param(True, "", "-(2/R) sigma_zr wall-stress closure", _B),
    },
    "forcing": {
        "mode": Param("balanced", "", "body force: balance the basic state, real gravity, or hold the mean grain speed at v_0", _C, ("balanced", "gravity", "flow_rate")),
    },
    "domain": {
        "length": Param(None, "m", "length of the periodic domain (overrides length_over_D)", check=_positive),
        "length_over_D": Param(64.0, "1", "length of the periodic domain in tube diameters", check=_positive),
        "points": Param(256, "1", "number of grid points", _I, check=_points),
        "boundary": Param("periodic", "", "periodic domain, or the open tube (inlet at z = 0, outlet at z = L: [inlet], [outlet])",
                          _C, ("periodic", "open")),
    },
    # the open tube (domain.boundary = "open"; granpde/boundary.py)
    "inlet": {
        "compactness": Param(None, "1", "compactness of the grains fed at z = 0 (default: physics.compactness)", check=_open_unit),
        "perturbation": Param("none", "", "inlet compactness signal: none, a tone, or band-limited white noise", _C,
                              ("none", "tone", "noise")),
        "amplitude": Param(0.0, "1", "rms (noise) or peak (tone) of the relative inlet compactness signal", check=_nonneg),
        "frequency": Param(None, "Hz", "tone frequency, or the upper edge of the noise band", check=_positive),
        "noise_modes": Param(64, "1", "number of equally spaced frequencies of the inlet noise", _I, check=_positive),
        "noise_seed": Param(0, "1", "seed of the inlet noise phases", _I, check=_nonneg),
        "ramp": Param(0.0, "s", "time scale T of a smooth switch-on of the inlet signal, s(t) (1 - exp(-(t/T)^2)); 0: switched on at t = 0",
                      check=_nonneg),
        "speed": Param("free", "", "grain speed at z = 0: free (dv/dz = 0: the column sets the feed, as a hopper), or fed at "
                       "W/(rho_s c_in A) (a feeder that keeps pushing W: jams at Table 1's flow rate)", _C, ("free", "feed")),
    },
    "outlet": {
        "condition": Param("atmospheric", "", "air pressure at z = L: P_atm, P_atm + pressure_drop, or a porous plug (Moriyama's restriction)",
                           _C, ("atmospheric", "pressure_drop", "porous_plug")),
        "pressure_drop": Param(0.0, "Pa", "P(z = L) - P_atm for condition = pressure_drop"),
        "resistance": Param(0.0, "Pa s/m", "porous plug: P(z = L) - P_atm per unit air superficial velocity leaving", check=_nonneg),
        "grains": Param("relaxed", "", "grains at z = L: relaxed (the free exit with the exit's contact stress relaxed to Pi(c_0) "
                        "over relaxation_length), free_exit (no contact-stress gradient across the last cell: a dense front can grow "
                        "up from the exit), extrapolated (c, v linear: jams when a plug reaches the outlet) or basic_stress (the exit's "
                        "contact stress is Pi(c_0): reflects 2 %)",
                        _C, ("relaxed", "free_exit", "extrapolated", "basic_stress")),
        "relaxation_length": Param(0.03, "m", "grains = relaxed: l in the Robin condition l dS/dz = Pi(c_0) - S at z = L "
                                   "(S = Pi - eta v_z: the basic stress reached l below the exit)", check=_positive),
    },
    "numerics": {
        "scheme": Param("upwind2", "", "spatial scheme: centred 2nd order with 1st/2nd-order upwind advection, all centred, or pseudo-spectral", _C, SCHEMES),
        "contact_pressure": Param("chain", "", "plug train: the contact-pressure force -Pi(c)_z/(rho_s c) as the chain rule Pi'(c_j) (c_{j+1} - c_{j-1})/(2 dz) "
                                  "at the cell (chain), or conservative and centred: the difference of Pi((c_j + c_{j+1})/2) on the faces (faces) "
                                  "or (Pi(c_{j+1}) - Pi(c_{j-1}))/(2 dz) (cells); the same linear theory", _C, ("chain", "faces", "cells")),
    },
    "initial": {
        "modes": Param([], "", "Fourier modes [{field, n, amplitude, phase}] added to the basic state (amplitude relative: p to P_0, v to v_0, c to c_0)", "modes"),
        "noise_amplitude": Param(0.0, "1", "white-noise amplitude relative to the basic state", check=_nonneg),
        "noise_seed": Param(0, "1", "seed of the white noise", _I, check=_nonneg),
    },
    "solver": {
        "name": Param("rk4", "", "solver, from the registry granpde.solvers.SOLVERS (granpde info --solvers)", _C, SOLVER_NAMES),
        "dt": Param(None, "s", "time step (fixed-step solvers) or initial step (adaptive)", check=_positive),
        "dt_safety": Param(0.5, "1", "fraction of the explicit stability limit used when dt is not given (at most 1 for the explicit fixed-step solvers)", check=_positive),
        "rtol": Param(1e-6, "1", "relative tolerance of adaptive solvers", check=_positive),
        "atol": Param(1e-9, "1", "absolute tolerance of adaptive solvers (state units: p, m/s, 1)", check=_positive),
        "max_steps": Param(1e8, "1", "pre-flight: refuse a fixed-step run needing more steps (granpde run --force runs it)", check=_positive),
        "max_memory": Param(0.8, "1", "pre-flight: refuse a run needing more than this fraction of the available memory (--force)", check=_fraction),
        "jacobian": Param("auto", "", "rodas4/rodas5p's Jacobian: analytic (the kernels' symbolic derivatives, exact), forward or central "
                          "differences (1 or 2 rhs per colour, ~1e-8 or ~1e-11); auto: analytic where it exists (periodic, "
                          "non-spectral, no filter), else forward", _C, ("auto", "analytic", "forward", "central")),
        "error_norm": Param("state", "", "rodas4/rodas5p's error scale: state (atol + rtol |u| per component) or "
                            "perturbation (each field's scale 1, v_0, c_0 times atol + rtol A, A the rms perturbation of the uniform "
                            "state in those scales: the pattern resolved to rtol of its own size, also while it grows from noise)", _C,
                            ERROR_NORMS),
        "stall_rate": Param(0.0, "1", "stall guard: stop the run (status stopped, its last state kept, the reason saying where the "
                            "solution is sharpest) when it simulates fewer than this many seconds per CPU second over the last "
                            "stall_window CPU seconds (a step-size collapse); 0: no guard", check=_nonneg),
        "stall_window": Param(150.0, "s", "stall guard: the CPU time (of the process, all its threads) over which solver.stall_rate is judged", check=_positive),
        "threads": Param(1, "1", "rodas4/rodas5p: numba threads inside one run (the banded system in as many parts, factored "
                         "and solved in parallel; the fused rhs and the stage sums on the threads). 1: serial (a sweep runs one "
                         "run per core); > 1 changes the results in the rounding (another separator); a grid too short to cut into that many "
                         "parts runs on one thread, with a warning", _I, check=_positive),
    },
    "output": {
        "t_end": Param(0.05, "s", "end time of the run", check=_positive),
        "interval": Param(1e-3, "s", "time between stored states", check=_positive),
        "file": Param("", "", "netCDF output path (empty: <case name>.nc)", _S),
    },
}

SECTIONS = tuple(PARAMETERS)

MODE_KEYS = {"field": "", "n": 1, "amplitude": 0.0, "phase": 0.0}


def is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def coerce(section: str, key: str, value: Any) -> Any:
    """Check one value against the table; return it in its canonical type.

    Raises
    ------
    CaseError
        Naming ``section.key`` and the reason.
    """
    name = f"{section}.{key}"
    par = PARAMETERS[section][key]
    if value is None:
        return None
    kind = par.kind
    if kind == "float":
        if not is_number(value):
            raise CaseError(f"{name}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise CaseError(f"{name}: must be finite, got {value!r}")
    elif kind == "int":
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise CaseError(f"{name}: expected an integer, got {value!r}")
    elif kind == "bool":
        if not isinstance(value, bool):
            raise CaseError(f"{name}: expected true or false, got {value!r}")
    elif kind == "str":
        if not isinstance(value, str):
            raise CaseError(f"{name}: expected a string, got {value!r}")
    elif kind == "choice":
        if value not in par.choices:
            raise CaseError(f"{name}: must be one of {', '.join(par.choices)}; got {value!r}")
    elif kind == "modes":
        value = _coerce_modes(name, value)
    if par.check is not None:
        reason = par.check(value)
        if reason:
            raise CaseError(f"{name}: {reason}, got {value!r}")
    return value


def _coerce_modes(name: str, value: Any) -> list[dict]:
    if not isinstance(value, list):
        raise CaseError(f"{name}: expected a list of tables, got {value!r}")
    out = []
    for i, mode in enumerate(value):
        where = f"{name}[{i}]"
        if not isinstance(mode, dict):
            raise CaseError(f"{where}: expected a table {{field, n, amplitude, phase}}, got {mode!r}")
        unknown = set(mode) - set(MODE_KEYS)
        if unknown:
            raise CaseError(f"{where}.{sorted(unknown)[0]}: unknown key (allowed: {', '.join(MODE_KEYS)})")
        m = dict(MODE_KEYS) | mode
        if m["field"] not in ("p", "v", "c"):
            raise CaseError(f"{where}.field: must be one of p, v, c; got {m['field']!r}")
        if not isinstance(m["n"], int) or isinstance(m["n"], bool) or m["n"] < 0:
            raise CaseError(f"{where}.n: expected a non-negative integer mode number, got {m['n']!r}")
        for key in ("amplitude", "phase"):
            if not is_number(m[key]) or not math.isfinite(m[key]):
                raise CaseError(f"{where}.{key}: expected a finite number, got {m[key]!r}")
            m[key] = float(m[key])
        out.append(m)
    return out


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse ``section.key=value`` typed from the table.

    The value is read as TOML (so ``1e-3``, ``true``, ``"name"`` and
    ``[{field="p", n=3, amplitude=1e-6}]`` all work); for string keys a bare
    word is accepted too.
    """
    if "=" not in text:
        raise CaseError(f"--set {text}: expected section.key=value")
    dotted, raw = text.split("=", 1)
    section, key = split_key(dotted.strip())
    par = PARAMETERS[section][key]
    raw = raw.strip()
    try:
        value = tomllib.loads(f"x = {raw}")["x"]
    except tomllib.TOMLDecodeError:
        if par.kind in ("str", "choice"):
            value = raw
        else:
            raise CaseError(f"{section}.{key}: cannot read {raw!r} as a {par.kind}") from None
    if par.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    return section, key, value


def split_key(dotted: str) -> tuple[str, str]:
    """``"physics.gravity"`` -> ``("physics", "gravity")``, checked against the table."""
    if dotted.count(".") != 1:
        raise CaseError(f"{dotted}: expected section.key")
    section, key = dotted.split(".")
    if section not in PARAMETERS:
        raise CaseError(f"{dotted}: unknown section {section!r} (sections: {', '.join(SECTIONS)})")
    if key not in PARAMETERS[section]:
        raise CaseError(f"{dotted}: unknown key")
    return section, key


def table_text() -> str:
    """The parameter table as aligned text (for ``granpde info --keys`` and docs)."""
    lines = []
    for section, entries in PARAMETERS.items():
        lines.append(f"[{section}]")
        for key, p in entries.items():
            default = p.default if p.kind != "choice" else f"{p.default} ({'|'.join(p.choices)})"
            lines.append(f"  {key:22s} {default!s:28s} {p.unit:8s} {p.description}")
    return "\n".join(lines)
