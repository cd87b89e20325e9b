"""Case files: loading, validation, overrides and derived quantities.

A case is one scene in TOML, SI units, with the sections and keys of
:data:`granpde.parameters.PARAMETERS`.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

from .parameters import MODEL_FIELDS, PARAMETERS, CaseError, NoBasicState, coerce, parse_override, split_key

__all__ = ["SHIPPED_CASES", "Case", "CaseError", "NoBasicState", "load_case", "resolve_case_path", "shipped_cases", "text_with_overrides"]


class _Section:
    """Attribute view of one section (``case.physics.grain_diameter``)."""

    def __init__(self, name: str, values: Mapping[str, Any]):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_values", MappingProxyType(dict(values)))

    def __getattr__(self, key):
        try:
            return self._values[key]
        except KeyError:
            raise AttributeError(f"{self._name}.{key}") from None

    def __setattr__(self, key, value):
        raise AttributeError("cases are immutable: use Case.with_overrides")

    def as_dict(self) -> dict:
        return dict(self._values)


class Case:
    """A validated scene with its derived quantities.

    Parameters
    ----------
    values : dict
        ``{section: {key: value}}``; missing keys take the table's defaults.
    text : str
        The case file's text (stored in the output's attributes).
    name : str
        Short name (the file stem), used for default output names.

    Notes
    -----
    Derived quantities (the paper's notation):

    - v_0 = 4W / (c rho_s pi D^2)                       basic grain speed, m/s
    - B_1 = gamma P_0 (1-c)^2 d^2 / (180 mu_a c^2)      Darcy pressure diffusivity, m^2/s
    - c_s = (gamma P_0 / ((1-c) rho_s c))^(1/2)          air-grain acoustic speed, m/s
    - t_d = 18 mu_a / (g d rho_s)                        Stokes fall time of one grain, s
    """

    def __init__(self, values: Mapping[str, Mapping[str, Any]], text: str = "", name: str = "case"):
        full: dict[str, dict[str, Any]] = {}
        for section, entries in PARAMETERS.items():
            given = dict(values.get(section, {}))
            full[section] = {}
            for key, par in entries.items():
                raw = given.pop(key, par.default)
                full[section][key] = coerce(section, key, raw)
            if given:
                key = sorted(given)[0]
                raise CaseError(f"{section}.{key}: unknown key")
        unknown = set(values) - set(PARAMETERS)
        if unknown:
            raise CaseError(f"{sorted(unknown)[0]}: unknown section (sections: {', '.join(PARAMETERS)})")
        self._values = full
        self.text = text
        self.name = name
        self.overrides: dict[str, Any] = {}
        for section, entries in full.items():
            object.__setattr__(self, section, _Section(section, entries))
        self._check_consistency()

    # ------------------------------------------------------------------ access
    def get(self, dotted: str) -> Any:
        section, key = split_key(dotted)
        return self._values[section][key]

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return {s: dict(v) for s, v in self._values.items()}

    def with_overrides(self, overrides: Mapping[str, Any] | None) -> Case:
        """A new case with ``{"section.key": value}`` replaced.

        Its ``text`` is the case text with the new values written in place
        (the old ones kept in comments) and the overrides listed at the end;
        ``overrides`` holds every override applied so far (typed values).
        """
        if not overrides:
            return self
        values = self.as_dict()
        for dotted, value in overrides.items():
            section, key = split_key(dotted)
            values[section][key] = value
        typed = Case(values, text=self.text, name=self.name)  # validated and typed from the table
        applied = {dotted: typed.get(dotted) for dotted in overrides}
        case = Case(values, text=text_with_overrides(self.text, applied), name=self.name)
        case.overrides = {**self.overrides, **applied}
        return case

    def _check_consistency(self):
        if self.domain.length is not None and "length_over_D" in self._explicit_keys():
            raise CaseError("domain.length: give either length or length_over_D, not both (to change the length "
                            "of a case that sets length_over_D, set domain.length_over_D)")
        cmax = self.physics.max_compactness
        if not self.physics.compactness < cmax:
            # in every closure family: no packing of the grains is denser than c_max
            raise CaseError(
                f"physics.compactness: must be below physics.max_compactness = {cmax}, got {self.physics.compactness}"
            )
        if self.physics.capillary_b is not None and self.physics.capillary_law != "gamma_over_D":
            raise CaseError(
                f"physics.capillary_b: sets b directly; physics.capillary_law = {self.physics.capillary_law!r} computes it "
                "from Gamma (give one of them)"
            )
        law, number = self.physics.viscosity_law, self.physics.grain_viscosity_number
        if law == "inertial" and number is None:
            raise CaseError("physics.grain_viscosity_number: needed for physics.viscosity_law = \"inertial\"")
        if law == "constant" and number is not None:
            raise CaseError("physics.grain_viscosity_number: applies to physics.viscosity_law = \"inertial\" only "
                            "(constant uses physics.grain_viscosity)")
        if law == "inertial" and self.physics.grain_viscosity != PARAMETERS["physics"]["grain_viscosity"].default:
            raise CaseError("physics.grain_viscosity: not used with physics.viscosity_law = \"inertial\" (eta = "
                            "grain_viscosity_number rho_s d (g d)^(1/2)); give one of them")
        if self.numerics.contact_pressure != "chain" and self.closure.model != "plug_train":
            raise CaseError("numerics.contact_pressure: applies to closure.model = \"plug_train\" only (the paper model has no "
                            "contact pressure)")
        beta = self.physics.dense_viscosity_exponent
        if beta > 0 and self.closure.model != "plug_train":
            raise CaseError("physics.dense_viscosity_exponent: applies to closure.model = \"plug_train\" only")
        if beta > 0 and not self.eta > 0:
            raise CaseError(f"physics.dense_viscosity_exponent: scales the grain viscosity, which is {self.eta:g} Pa s here "
                            "(no viscous term to make dense)")
        ph = self.physics
        if ph.grain_diffusivity_number is not None and ph.grain_diffusivity != PARAMETERS["physics"]["grain_diffusivity"].default:
            raise CaseError("physics.grain_diffusivity: physics.grain_diffusivity_number sets D_c = number d v_0; give one of them")
        if self.grain_diffusivity > 0 and self.closure.model != "plug_train":
            key = "grain_diffusivity_number" if ph.grain_diffusivity_number is not None else "grain_diffusivity"
            raise CaseError(f"physics.{key}: applies to closure.model = \"plug_train\" only (the paper model has no compactness field)")
        # the air's share of the weight: given (air_weight_share) or from the conditions (air_lag)
        if ph.air_lag is not None and ph.air_weight_share != PARAMETERS["physics"]["air_weight_share"].default:
            raise CaseError("physics.air_weight_share: physics.air_lag sets phi = xi (1 - c_0) Lambda v_0/g; give one of them")
        if ph.air_lag is not None or ph.air_weight_share > 0:
            key = "air_lag" if ph.air_lag is not None else "air_weight_share"
            if self.closure.model != "plug_train":
                # the paper model's kernels have no mean gradient: the share would be ignored (yet stored in the files)
                raise CaseError(f"physics.{key}: applies to closure.model = \"plug_train\" only")
            if self.domain.boundary == "open":
                # the kernels add the mean gradient G z to P_0 (1 + p); with p held at the ends the tube would sit
                # between P(0) and P(0) + phi rho_s c_0 g L, which neither the outlet condition nor the stored
                # pressure shows
                raise CaseError(f"physics.{key}: sets the periodic domain's mean air-pressure gradient; in the open tube "
                                "the ends' pressures set it (outlet.condition = \"pressure_drop\")")
        if ph.air_lag is not None and not self.air_weight_share < 1.0:
            raise NoBasicState(
                f"physics.air_lag: xi = {ph.air_lag:g} would carry phi = {self.air_weight_share:.4g} of the weight by the "
                f"air here (the air alone lifts the grains at xi >= {ph.air_lag / self.air_weight_share:.4g}; "
                f"(1 - c_0) Lambda v_0/g = {self.air_weight_share / ph.air_lag:.4g})"
            )
        d, D = self.physics.grain_diameter, self.physics.tube_diameter
        if not d <= MAX_GRAIN_TO_TUBE * D:
            raise CaseError(
                f"physics.grain_diameter: must be well below physics.tube_diameter = {D:g} m (d/D <= {MAX_GRAIN_TO_TUBE:g}: "
                f"the model averages over many grains across the tube), got {d:g} m (d/D = {d / D:.3g})"
            )
        fields = MODEL_FIELDS[self.closure.model]
        for i, mode in enumerate(self.initial.modes):
            if mode["field"] not in fields:
                raise CaseError(
                    f"initial.modes[{i}].field: {mode['field']!r} is not a field of "
                    f"closure.model = {self.closure.model!r} (fields: {', '.join(fields)})"
                )
            if mode["n"] > self.domain.points // 2:
                raise CaseError(
                    f"initial.modes[{i}].n: must be at most domain.points/2 = {self.domain.points // 2} "
                    f"(the grid's shortest wave), got {mode['n']}"
                )
        self._check_boundary()
        self._check_scales()
        if self.output.interval > self.output.t_end:
            raise CaseError(
                f"output.interval: must not exceed output.t_end = {self.output.t_end}, got {self.output.interval}"
            )

    def _check_scales(self):
        """The derived scales (:data:`SCALES`) within :data:`SCALE_RANGE`: each key may be valid on its own and
        their combination still overflow or underflow the kernels' float64 arithmetic (d = 1e-170 m gives
        B_1 = 0, a ZeroDivisionError; rho_s = 1e-300 an infinite v_0)."""
        low, high = SCALE_RANGE
        for attr, (formula, keys) in SCALES.items():
            try:
                value = float(getattr(self, attr))
            except (ZeroDivisionError, OverflowError):
                value = math.nan
            if not low <= abs(value) <= high:  # (nan fails too)
                raise CaseError(f"{', '.join(keys)}: {formula} = {value:.3g} is outside {low:g} to {high:g} (SI units), "
                                "beyond what the model's float64 arithmetic holds; check these values")

    def _check_boundary(self):
        """The open tube's keys: only with domain.boundary = open, and only where they apply."""
        from .parameters import PARAMETERS as table

        if self.domain.boundary == "periodic":
            for section in ("inlet", "outlet"):
                for key, par in table[section].items():
                    if self._values[section][key] != par.default:
                        raise CaseError(f"{section}.{key}: applies to domain.boundary = \"open\" only (boundary is periodic)")
            return
        if self.closure.model != "plug_train":
            raise CaseError("domain.boundary: \"open\" needs closure.model = \"plug_train\" (the frozen-c paper model has no "
                            "grain mass balance to feed at the inlet)")
        if self.forcing.mode == "flow_rate":
            raise CaseError("forcing.mode: \"flow_rate\" holds a periodic mean; in the open tube the inlet sets W (use gravity)")
        if self.numerics.scheme == "spectral":
            raise CaseError("numerics.scheme: \"spectral\" is periodic; the open tube needs upwind1, upwind2 or centred")
        if self.closure.plug_length == "spectral" and self.physics.plug_length_a > 0:
            raise CaseError("closure.plug_length: \"spectral\" (a Fourier multiplier) is periodic; use fixed in the open tube")
        if self.initial.modes:
            raise CaseError("initial.modes: Fourier modes are periodic; perturb the open tube through [inlet] or initial.noise_amplitude")
        if self.domain.points < 16:
            raise CaseError(f"domain.points: the open tube needs at least 16 cells, got {self.domain.points}")
        if self.solver.error_norm == "perturbation":
            # its scale is the rms of the state minus the uniform one over the whole state vector, which on
            # the open tube also holds the boundary-flux integrals and the inlet clock (growing with t)
            raise CaseError("solver.error_norm: \"perturbation\" is defined on the periodic domain; "
                            "the open tube uses \"state\"")
        inl = self.inlet
        if inl.perturbation != "none":
            if inl.frequency is None:
                raise CaseError(f"inlet.frequency: needed for inlet.perturbation = {inl.perturbation!r}")
            if inl.amplitude <= 0:
                raise CaseError(f"inlet.amplitude: must be > 0 for inlet.perturbation = {inl.perturbation!r}")
        elif inl.amplitude > 0:
            raise CaseError("inlet.amplitude: set inlet.perturbation = tone or noise, or leave the amplitude at 0")
        elif inl.ramp > 0:
            raise CaseError("inlet.ramp: switches on an inlet signal; inlet.perturbation is none")
        c_in = inl.compactness if inl.compactness is not None else self.physics.compactness
        if c_in * (1 + inl.amplitude * (1.0 if inl.perturbation == "tone" else 4.0)) >= self.physics.max_compactness:
            raise CaseError(f"inlet.amplitude: the inlet compactness would reach physics.max_compactness = {self.physics.max_compactness}")
        out = self.outlet
        if out.condition != "pressure_drop" and out.pressure_drop != 0:
            raise CaseError("outlet.pressure_drop: applies to outlet.condition = pressure_drop only")
        if out.condition != "porous_plug" and out.resistance != 0:
            raise CaseError("outlet.resistance: applies to outlet.condition = porous_plug only")
        if out.condition == "porous_plug" and out.resistance <= 0:
            raise CaseError("outlet.resistance: must be > 0 for outlet.condition = porous_plug")
        if out.grains != "relaxed" and out.relaxation_length != table["outlet"]["relaxation_length"].default:
            raise CaseError("outlet.relaxation_length: applies to outlet.grains = relaxed only")
        if out.grains in ("relaxed", "basic_stress") and not self.eta > 0:
            key = "grain_viscosity_number" if self.physics.viscosity_law == "inertial" else "grain_viscosity"
            raise CaseError(f"physics.{key}: outlet.grains = {out.grains} sets the exit's viscous stress and needs a grain "
                            f"viscosity > 0 (eta = {self.eta:g} Pa s); use outlet.grains = free_exit or extrapolated")
        if out.grains in ("relaxed", "basic_stress") and self.physics.dense_viscosity_exponent > 0:
            raise CaseError(f"physics.dense_viscosity_exponent: outlet.grains = {out.grains} sets the exit's viscous stress with "
                            "the constant eta; use outlet.grains = free_exit or extrapolated with a dense-limit viscosity")
        if out.pressure_drop <= -self.physics.p_atm:
            raise CaseError(f"outlet.pressure_drop: P(z = L) would be <= 0, got {out.pressure_drop}")

    def _explicit_keys(self) -> set[str]:
        try:
            data = tomllib.loads(self.text) if self.text else {}
        except tomllib.TOMLDecodeError:
            return set()
        return set(data.get("domain", {}))

    # ------------------------------------------------------- derived quantities
    @property
    def D(self) -> float:
        """Tube diameter, m."""
        return self.physics.tube_diameter

    @property
    def R(self) -> float:
        """Tube radius, m."""
        return 0.5 * self.physics.tube_diameter

    @property
    def mu_s(self) -> float:
        """Friction coefficient tan(friction angle)."""
        return math.tan(math.radians(self.physics.friction_angle_deg))

    @property
    def b(self) -> float:
        """Capillary factor b of the closures (``physics.capillary_b`` if given, else by ``physics.capillary_law``).

        ``gamma_over_D``: b = Gamma/D, the paper's (its SI value, a stress in Pa, used as the number);
        ``weber``: b = Gamma/(rho_s v_0^2 D), the inverse Weber number of the basic flow (a pure number);
        ``weber_bond``: b = Gamma/(rho_s D (v_0^2 + g d)) = 1/(We + Bo).
        """
        ph = self.physics
        if ph.capillary_b is not None:
            return ph.capillary_b
        if ph.capillary_law == "weber":
            return ph.surface_tension / (ph.grain_density * self.v0**2 * self.D)
        if ph.capillary_law == "weber_bond":
            return ph.surface_tension / (ph.grain_density * self.D * (self.v0**2 + ph.gravity * ph.grain_diameter))
        return ph.surface_tension / self.D

    @property
    def eta(self) -> float:
        """Grain viscosity of the plug-train closure, Pa s (by ``physics.viscosity_law``).

        ``constant``: ``physics.grain_viscosity``; ``inertial``: eta* rho_s d (g d)^(1/2), eta* =
        ``physics.grain_viscosity_number``.
        """
        ph = self.physics
        if ph.viscosity_law == "inertial":
            d = ph.grain_diameter
            return ph.grain_viscosity_number * ph.grain_density * d * math.sqrt(ph.gravity * d)
        return ph.grain_viscosity

    @property
    def grain_diffusivity(self) -> float:
        """Compactness diffusivity D_c of the plug-train closure, m^2/s.

        ``physics.grain_diffusivity``, or D_c = alpha d v_0 with alpha = ``physics.grain_diffusivity_number``.
        """
        ph = self.physics
        if ph.grain_diffusivity_number is not None:
            return ph.grain_diffusivity_number * ph.grain_diameter * self.v0
        return ph.grain_diffusivity

    def permeability(self, c=None):
        """Permeability of the grains to the air, K(c) = (1 - c)^3 d^2/(180 c^2), m^2 (Carman-Kozeny).

        ``c``: compactness, a number or an array (default: the basic c_0).  The plug-train kernels
        (``closures.flux_air_darcy``) evaluate the same law as K(c)/mu_a = K_0 (1 - c)^3/c^2 with the
        constant K_0 = d^2/(180 mu_a) (``closures.constants``), and B_1 (:attr:`B1`) is
        gamma P_0 K(c_0)/((1 - c_0) mu_a); ``tests/test_case.py`` checks that the three agree.
        """
        c = self.physics.compactness if c is None else c
        return (1.0 - c) ** 3 * self.physics.grain_diameter**2 / (180.0 * c**2)

    @property
    def darcy_drag(self) -> float:
        """Darcy drag rate of the air on the grains at the basic state, 1/s.

        Lambda = mu_a/(rho_s c_0 K(c_0)), K the Carman-Kozeny permeability (:meth:`permeability`): a grain
        speed v~ relative to the air costs the grains a force Lambda v~ per unit mass.
        """
        ph = self.physics
        return ph.air_viscosity / (ph.grain_density * ph.compactness * self.permeability())

    @property
    def air_weight_share(self) -> float:
        """Share phi of the grains' weight carried by the mean air-pressure gradient in the basic state.

        ``physics.air_weight_share``, or, with ``physics.air_lag`` = xi (the mean air at (1 - xi) v_0),
        the Darcy counterflow's: (1 - c_0)(u_a - v_0) = -(K(c_0)/mu_a) P_z with u_a - v_0 = -xi v_0 gives
        P_z = xi (1 - c_0) mu_a v_0/K(c_0), and phi = P_z/(rho_s c_0 g) = xi (1 - c_0) Lambda v_0/g.
        """
        ph = self.physics
        if ph.air_lag is not None:
            return ph.air_lag * (1.0 - ph.compactness) * self.darcy_drag * self.v0 / ph.gravity
        return ph.air_weight_share

    @property
    def v0(self) -> float:
        """Basic-state grain speed v_0 = 4W/(c rho_s pi D^2), m/s."""
        p = self.physics
        return 4.0 * p.mass_flow_rate / (p.compactness * p.grain_density * math.pi * self.D**2)

    @property
    def P0(self) -> float:
        """Basic-state pressure, Pa."""
        return self.physics.p_atm

    @property
    def B1(self) -> float:
        """Darcy pressure diffusivity at P_0, m^2/s."""
        p = self.physics
        c = p.compactness
        return p.gamma * p.p_atm * (1 - c) ** 2 * p.grain_diameter**2 / (180.0 * p.air_viscosity * c**2)

    @property
    def c_s(self) -> float:
        """Acoustic speed of the air-grain mixture (gamma P_0/((1-c) rho_s c))^(1/2), m/s."""
        p = self.physics
        c = p.compactness
        return math.sqrt(p.gamma * p.p_atm / ((1 - c) * p.grain_density * c))

    @property
    def t_d(self) -> float:
        """Stokes fall time 18 mu_a/(g d rho_s), s (the paper's time scale)."""
        p = self.physics
        if p.gravity == 0:
            return math.inf
        return 18.0 * p.air_viscosity / (p.gravity * p.grain_diameter * p.grain_density)

    @property
    def length(self) -> float:
        """Domain length, m."""
        if self.domain.length is not None:
            return self.domain.length
        return self.domain.length_over_D * self.D

    @property
    def dz(self) -> float:
        """Grid spacing, m."""
        return self.length / self.domain.points

    @property
    def plug_wavelength(self) -> float:
        """Plug wavelength of the ``fixed`` plug-length factor, m."""
        lam = self.closure.plug_wavelength
        return self.length if lam is None else lam

    @property
    def output_file(self) -> str:
        return self.output.file or f"{self.name}.nc"

    def __repr__(self):
        return f"Case({self.name!r})"


def _toml_value(value) -> str:
    """A TOML literal for a case value (scalars, strings, lists of inline tables)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def _bracket_depth(line: str) -> int:
    """Net count of open brackets/braces on a line, outside strings and comments."""
    depth, quote = 0, None
    for ch in line:
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            break
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
    return depth


def text_with_overrides(text: str, overrides: dict) -> str:
    """The case text with each ``section.key`` set to its new value in place.

    The old line is replaced (its value kept in a comment); a key the text
    does not set is added at the end of its section (the section is added if
    missing).  A list of the overrides applied closes the text.
    """
    lines = text.rstrip("\n").split("\n") if text.strip() else []
    for dotted, value in overrides.items():
        section, key = dotted.split(".")
        # TOML has no null: a key set to None (its optional default) is taken out
        new = f"# {key}: unset by an override (its default)" if value is None else f"{key} = {_toml_value(value)}"
        header = re.compile(rf"^\s*\[\s*{re.escape(section)}\s*\]\s*(#.*)?$")
        start = next((i for i, ln in enumerate(lines) if header.match(ln)), None)
        if start is None:
            if value is not None:
                lines += ["", f"[{section}]", f"{new}  # added by an override"]
            continue
        end = next((i for i in range(start + 1, len(lines)) if re.match(r"^\s*\[", lines[i])), len(lines))
        keyline = re.compile(rf"^\s*{re.escape(key)}\s*=")
        hit = next((i for i in range(start + 1, end) if keyline.match(lines[i])), None)
        if hit is None:
            if value is None:
                continue
            last = end
            while last - 1 > start and not lines[last - 1].strip():
                last -= 1
            lines.insert(last, f"{new}  # added by an override")
            continue
        stop, depth = hit, _bracket_depth(lines[hit].split("=", 1)[1])
        while depth > 0 and stop + 1 < end:
            stop += 1
            depth += _bracket_depth(lines[stop])
        old = " ".join(ln.strip() for ln in lines[hit:stop + 1])
        lines[hit:stop + 1] = [f"{new}  # overridden (was: {old})"]
    if overrides:
        lines += ["", "# overrides applied by granpde:"]
        lines += [f"#   {k} = {'(default)' if v is None else _toml_value(v)}" for k, v in overrides.items()]
    return "\n".join(lines) + "\n"

#: derived scales checked by :meth:`Case._check_scales`: attribute -> (formula, the keys it is made of)
SCALES = {
    "v0": ("v_0 = 4W/(c rho_s pi D^2)", ("physics.mass_flow_rate", "physics.compactness", "physics.grain_density",
                                         "physics.tube_diameter")),
    "B1": ("B_1 = gamma P_0 (1-c)^2 d^2/(180 mu_a c^2)", ("physics.grain_diameter", "physics.compactness", "physics.p_atm",
                                                        "physics.gamma", "physics.air_viscosity")),
    "c_s": ("c_s = (gamma P_0/((1-c) rho_s c))^(1/2)", ("physics.p_atm", "physics.gamma", "physics.grain_density",
                                                       "physics.compactness")),
    "darcy_drag": ("Lambda = mu_a/(rho_s c K(c))", ("physics.air_viscosity", "physics.grain_density", "physics.compactness",
                                                    "physics.grain_diameter")),
    "dz": ("dz = L/N", ("domain.length", "domain.length_over_D", "domain.points")),
}
#: the range (absolute values, SI units) of :data:`SCALES`: a few of them multiplied stay inside float64
#: (1e-308 to 1e308); every physical scene is many decades inside it
SCALE_RANGE = (1e-100, 1e100)

#: largest grain-to-tube diameter ratio accepted (the shipped cases/table1 reach d/D = 0.085)
MAX_GRAIN_TO_TUBE = 0.1


#: the cases shipped with granpde (package data: also in a wheel install)
SHIPPED_CASES = Path(__file__).resolve().parent / "cases"


def shipped_cases() -> dict[str, Path]:
    """Shipped case name (``default``, ``table1/run01``, ...) -> file, sorted by name."""
    out = {}
    for f in sorted(SHIPPED_CASES.rglob("*.toml")):
        try:
            sections = set(tomllib.loads(f.read_text()))
        except (OSError, tomllib.TOMLDecodeError):
            continue
        if sections and sections <= set(PARAMETERS):  # not the calibration or sweep files kept beside them
            out[f.relative_to(SHIPPED_CASES).with_suffix("").as_posix()] = f
    return out


def resolve_case_path(path: str | Path) -> Path:
    """``path`` if it exists, else the shipped case of that name (``default``, ``table1/run01``)."""
    p = Path(path)
    if p.exists():
        return p
    name = p.as_posix().removesuffix(".toml")
    shipped = SHIPPED_CASES / f"{name}.toml"
    if not p.is_absolute() and ".." not in p.parts and shipped.is_file():
        return shipped
    return p


def load_case(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Case:
    """Read and validate a case file.

    Parameters
    ----------
    path : str or Path
        TOML case file, or the name of a shipped case (``granpde cases`` lists them).
    overrides : dict, optional
        ``{"section.key": value}``, e.g. ``{"physics.mass_flow_rate": 2e-3}``.
        String values of the form accepted by ``--set`` are typed from the
        parameter table.

    Raises
    ------
    CaseError
        One line naming the key and the reason.
    """
    path = resolve_case_path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise CaseError(f"{path}: cannot read case file ({err.strerror}; shipped case names: granpde cases)") from None
    except UnicodeDecodeError as err:
        raise CaseError(f"{path}: not a UTF-8 text file (byte {err.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CaseError(f"{path}: not valid TOML ({err})") from None
    if not data:  # empty, blank or comments only: a slip, not a request for every default
        raise CaseError(f"{path}: empty case file (give at least one [section]; granpde info --keys lists the keys)")
    for section, entries in data.items():
        if section in PARAMETERS and not isinstance(entries, dict):
            raise CaseError(f"{section}: expected a table [{section}], got {entries!r}")
    case = Case(data, text=text, name=path.stem)
    return case.with_overrides(overrides)


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["physics.gravity=9.8", ...]`` -> ``{"physics.gravity": 9.8}``."""
    out = {}
    for item in items or []:
        section, key, value = parse_override(item)
        out[f"{section}.{key}"] = value
    return out
