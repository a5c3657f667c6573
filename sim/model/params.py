"""Vehicle parameter sets: every coefficient with its value, unit and source.

The ``model4`` preset collects Model-4's numbers from the thesis: Table 2.1 (principal
particulars), §3.3.2 (Eqs. 3.3-3.13, the 1-DOF braking model), Table 4.1 (added masses and
inertias) and Eq. 4.26 (drag constants).  Where the thesis prints two values the one that
reproduces its own results is kept and the other is named in the source (see docs/design.md's
errata).  Numbers the thesis does not give are marked ``assumed:`` or ``uncalibrated:`` so
nobody mistakes them for measurements.

A parameter file is TOML.  ``squidctl params export`` writes every coefficient as an inline
table ``name = { value = ..., unit = "...", source = "..." }`` grouped by section; a
hand-written file may give bare numbers and only the keys it changes::

    preset = "model4"          # optional, the set the file starts from
    [hydro]
    drag_x_kg_m = 50.0         # source becomes "file: <path>"

Unknown keys, wrong types, a unit that differs from ours and non-finite values are errors that
name the key and the file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim.core.commands import RAYS_PER_FIN
from sim.core.errors import InputError
from sim.core.resultfile import read_toml


@dataclass(frozen=True)
class ParamSpec:
    """What a coefficient is: its section in the file, type, unit and meaning."""

    section: str
    name: str
    kind: type  # float or int
    unit: str
    description: str
    positive: bool = True  # must be > 0 (False: any finite value, >= 0 checked below)
    nonnegative: bool = False


@dataclass(frozen=True)
class Coefficient:
    """One coefficient's value together with where that value comes from."""

    spec: ParamSpec
    value: float | int
    source: str

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def unit(self) -> str:
        return self.spec.unit


def _s(section, name, kind, unit, description, positive=True, nonnegative=False):
    return ParamSpec(section, name, kind, unit, description, positive, nonnegative)


SPECS: tuple[ParamSpec, ...] = (
    # body ---------------------------------------------------------------------------------
    _s("body", "mass_kg", float, "kg", "total mass M"),
    _s("body", "body_length_m", float, "m", "fuselage length bL"),
    _s("body", "overall_length_m", float, "m", "robot length used to non-dimensionalise distances"),
    _s("body", "body_breadth_m", float, "m", "body breadth bB"),
    _s("body", "body_thickness_m", float, "m", "body thickness"),
    _s("body", "tail_length_m", float, "m", "caudal (tail) fin length tL"),
    _s("body", "bg_m", float, "m", "vertical distance BG from centre of gravity to buoyancy",
       positive=False, nonnegative=True),
    _s("body", "bg_min_m", float, "m", "smallest BG set-point the movable weight reaches"),
    _s("body", "bg_max_m", float, "m", "largest BG set-point the movable weight reaches"),
    # fin ----------------------------------------------------------------------------------
    _s("fin", "fin_length_m", float, "m", "side-fin length fL"),
    _s("fin", "fin_breadth_m", float, "m", "side-fin breadth fB"),
    _s("fin", "rays_per_fin", int, "1", "servo-driven rays per side fin"),
    _s("fin", "wave_number_x_fin_length", float, "1", "waves on the fin, K·fL"),
    _s("fin", "amplitude_taper", float, "1", "taper of the ray amplitude towards the fin ends"),
    _s("fin", "servo_range_deg", float, "deg", "largest |ray angle| a servo reaches"),
    _s("fin", "servo_rate_deg_s", float, "deg/s", "largest ray angular speed a servo reaches"),
    _s("fin", "caudal_range_deg", float, "deg", "largest |caudal fin angle|"),
    _s("fin", "max_freq_hz", float, "Hz", "largest |N| a command may ask for"),
    # inertia ------------------------------------------------------------------------------
    _s("inertia", "added_mass_x_kg", float, "kg", "added mass Mx"),
    _s("inertia", "added_mass_y_kg", float, "kg", "added mass My"),
    _s("inertia", "added_mass_z_kg", float, "kg", "added mass Mz"),
    _s("inertia", "inertia_xx_kg_m2", float, "kg·m²", "moment of inertia Ixx"),
    _s("inertia", "inertia_yy_kg_m2", float, "kg·m²", "moment of inertia Iyy"),
    _s("inertia", "inertia_zz_kg_m2", float, "kg·m²", "moment of inertia Izz"),
    _s("inertia", "added_inertia_xx_kg_m2", float, "kg·m²", "added moment of inertia Jxx"),
    _s("inertia", "added_inertia_yy_kg_m2", float, "kg·m²", "added moment of inertia Jyy"),
    _s("inertia", "added_inertia_zz_kg_m2", float, "kg·m²", "added moment of inertia Jzz"),
    # hydrodynamics ------------------------------------------------------------------------
    _s("hydro", "density_kg_m3", float, "kg/m³", "water density ρ"),
    _s("hydro", "gravity_m_s2", float, "m/s²", "gravitational acceleration g"),
    _s("hydro", "drag_x_kg_m", float, "kg/m", "surge drag constant Cx (Cx·u|u|)"),
    _s("hydro", "drag_y_kg_m", float, "kg/m", "sway drag constant Cy (Cy·v|v|)"),
    _s("hydro", "drag_z_kg_m", float, "kg/m", "heave drag constant Cz (Cz·w|w|)"),
    _s("hydro", "roll_damping_kg_m2", float, "kg·m²", "roll damping Cφ (Cφ·p|p|)"),
    _s("hydro", "pitch_damping_kg_m2", float, "kg·m²", "pitch damping Cθ (Cθ·q|q|)"),
    _s("hydro", "yaw_damping_kg_m2", float, "kg·m²", "yaw damping Cψ (Cψ·r|r|)"),
    _s("hydro", "lift_yuv_kg_m", float, "kg/m", "sway force from drift, C_yuv·|u|v",
       positive=False, nonnegative=True),
    _s("hydro", "lift_zuw_kg_m", float, "kg/m", "heave force from trim, C_zuw·|u|w",
       positive=False, nonnegative=True),
    _s("hydro", "tail_lift_kg_m_deg", float, "kg/(m·deg)", "caudal-fin lift slope (0.161 in Eq. 4.19)"),
    _s("hydro", "yaw_lift_arm_body_lengths", float, "1", "lever of C_yuv·uv in yaw, in body lengths"),
)

SPEC_BY_NAME: dict[str, ParamSpec] = {spec.name: spec for spec in SPECS}
SECTIONS: tuple[str, ...] = tuple(dict.fromkeys(spec.section for spec in SPECS))

_MODEL4: dict[str, tuple[float | int, str]] = {
    "mass_kg": (62.8, "Table 2.1; §3.3.2 (M)"),
    "body_length_m": (1.3, "Table 2.1 (fuselage length)"),
    "overall_length_m": (1.4, "Table 3.1 footnote (robot length 140 cm)"),
    "body_breadth_m": (0.714, "Table 2.1; §3.3.2 (bB)"),
    "body_thickness_m": (0.1, "Table 2.1"),
    "tail_length_m": (0.22, "Table 2.1 (tail fin length tL)"),
    "bg_m": (0.003, "Fig. 4.17 default (Table 2.1: adjustable 0.0002-0.003 m)"),
    "bg_min_m": (0.0002, "Table 2.1 (BG adjustable 0.0002-0.003 m)"),
    "bg_max_m": (0.003, "Table 2.1 (BG adjustable 0.0002-0.003 m)"),
    "fin_length_m": (0.87, "§3.3.2 (fL); Table 2.1 gives 0.874 outside / 0.833 inside"),
    "fin_breadth_m": (0.12, "§3.3.2 (fB), as the braking model used it; Table 2.1 lists 0.075"),
    "rays_per_fin": (RAYS_PER_FIN, "§2.3.2 (17 servo units per side); Eq. 3.2 (i = 1..17)"),
    "wave_number_x_fin_length": (1.0, "Eq. 3.1 (K·fL = 1.0)"),
    "amplitude_taper": (0.905, "Eq. 3.2"),
    "servo_range_deg": (90.0, "assumed: not in the thesis; §4.3.2 drives θc ±30° at θmax 45°, "
                              "so at least 75° is needed"),
    "servo_rate_deg_s": (600.0, "assumed: a 0.10 s/60° servo; not in the thesis "
                                "(2 Hz at 45° needs 565°/s at mid-fin)"),
    "caudal_range_deg": (45.0, "assumed: not in the thesis; §4.4.3 uses 30°"),
    "max_freq_hz": (5.0, "assumed: the board protocol's limit (docs/protocol.md); the thesis "
                         "runs |N| <= 2 Hz, and above 2 Hz at 45 deg a 600 deg/s servo cannot "
                         "follow (a warning says so)"),
    "added_mass_x_kg": (5.975, "§3.3.2 (Mx); Table 4.1 prints 5.957"),
    "added_mass_y_kg": (14.552, "Table 4.1"),
    "added_mass_z_kg": (397.6, "Table 4.1"),
    "inertia_xx_kg_m2": (2.278, "Table 4.1"),
    "inertia_yy_kg_m2": (7.996, "Table 4.1"),
    "inertia_zz_kg_m2": (10.133, "Table 4.1; §3.3.2 (Izz)"),
    "added_inertia_xx_kg_m2": (8.78, "Table 4.1"),
    "added_inertia_yy_kg_m2": (27.988, "Table 4.1"),
    "added_inertia_zz_kg_m2": (1.438, "Table 4.1; §3.3.2 (Jzz)"),
    "density_kg_m3": (1000.0, "assumed: fresh water in the towing tank; not in the thesis"),
    "gravity_m_s2": (9.81, "standard gravity"),
    "drag_x_kg_m": (47.70, "Eq. 4.26; §3.3.2 (Cx)"),
    "drag_y_kg_m": (43.86, "Eq. 4.26 (Cy)"),
    "drag_z_kg_m": (211.0, "Eq. 4.26 (Cz = 2.11 × 100)"),
    "roll_damping_kg_m2": (14 * 2.11 * 0.714**2, "Eq. 4.26 (Cφ = 14 × 2.11 × bB², bB = 0.714 m)"),
    "pitch_damping_kg_m2": (40 * 2.11 * 1.3**2, "Eq. 4.26 (Cθ = 40 × 2.11 × bL², bL = 1.3 m)"),
    "yaw_damping_kg_m2": (6.00, "Eq. 4.26; §3.3.2 (Cψ; Eq. 4.18 prints C_Mx)"),
    "lift_yuv_kg_m": (0.0, "calibrated: to the 1.34 m steady circle of §4.4.1 (Fig. 4.5; 1 Hz "
                           "right / 0.5 Hz left, 45°, θc 0, chart ch4); least squares with "
                           "C_yuv >= 0 ends on the bound 0, giving 1.345 m (+0.37%) "
                           "(`squidctl sim calibrate --coefficient lift_yuv_kg_m --goal "
                           "circle_diameter_m`)"),
    "lift_zuw_kg_m": (94.74, "calibrated: the thesis text gives no vertical-motion number, so "
                             "to equal margins on its two statements: caudal fin +30° climbs "
                             "in straight running (§4.4.2) and θc +30° descends (Fig. 4.7), "
                             "both at 1 Hz, 45°; fitted so the climb equals the descent "
                             "(0.0180 m/s, mean over 60-120 s); both hold for 18.0 < C_zuw < "
                             "124.6 (`squidctl sim calibrate --coefficient lift_zuw_kg_m "
                             "--goal vertical_balance_m_s`)"),
    "tail_lift_kg_m_deg": (0.161, "Eq. 4.19"),
    "yaw_lift_arm_body_lengths": (0.2, "Eq. 4.18 (0.2·bL)"),
}

PRESETS: dict[str, dict[str, tuple[float | int, str]]] = {"model4": _MODEL4}


class VehicleParams:
    """An immutable, complete parameter set.  ``params.mass_kg`` reads a value."""

    __slots__ = ("_coefficients", "preset")

    def __init__(self, coefficients: dict[str, Coefficient], preset: str):
        missing = [spec.name for spec in SPECS if spec.name not in coefficients]
        if missing:
            raise InputError(f"parameter set is missing {', '.join(missing)}")
        object.__setattr__(self, "_coefficients", dict(coefficients))
        object.__setattr__(self, "preset", preset)

    def __getattr__(self, name: str) -> Any:
        try:
            return self._coefficients[name].value
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name, value):  # pragma: no cover - immutability guard
        raise AttributeError("VehicleParams is immutable; use replace()")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, VehicleParams) and self._coefficients == other._coefficients

    def __repr__(self) -> str:
        return f"VehicleParams(preset={self.preset!r})"

    def coefficient(self, name: str) -> Coefficient:
        return self._coefficients[name]

    def coefficients(self) -> list[Coefficient]:
        return [self._coefficients[spec.name] for spec in SPECS]

    def replace(self, source: str = "override", **values: float | int) -> VehicleParams:
        """A copy with some values changed; each changed value's source says ``source``."""
        updated = dict(self._coefficients)
        for name, value in values.items():
            spec = _spec_or_error(name, where="replace()")
            updated[name] = Coefficient(spec, _checked_value(spec, value, where="replace()"), source)
        return VehicleParams(updated, self.preset)

    # Derived quantities: computed, never stored, so they follow their inputs.
    @property
    def fin_lever_arm_m(self) -> float:
        """Lateral distance of a fin's thrust line from the centre line: bB/2 + fB.

        Eqs. 4.18/4.21 print bB/2 + fB, Eq. 3.8 prints bB/2 + fB/2; Table 3.2 is reproduced
        only with the former (docs/design.md, errata)."""
        return self.body_breadth_m / 2 + self.fin_breadth_m

    @property
    def surge_inertia_kg(self) -> float:
        return self.mass_kg + self.added_mass_x_kg

    @property
    def yaw_inertia_kg_m2(self) -> float:
        return self.inertia_zz_kg_m2 + self.added_inertia_zz_kg_m2

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"preset": ..., "parameters": {section: {name: {value, unit, source}}}}``."""
        sections: dict[str, dict[str, Any]] = {section: {} for section in SECTIONS}
        for c in self.coefficients():
            sections[c.spec.section][c.name] = {
                "value": c.value, "unit": c.unit, "source": c.source,
                "description": c.spec.description,
            }
        return {"preset": self.preset, "parameters": sections}


def preset_names() -> list[str]:
    return sorted(PRESETS)


def load_preset(name: str = "model4") -> VehicleParams:
    try:
        table = PRESETS[name]
    except KeyError:
        raise InputError(
            f"unknown parameter preset {name!r} (known: {', '.join(preset_names())})"
        ) from None
    return VehicleParams(
        {key: Coefficient(SPEC_BY_NAME[key], value, source) for key, (value, source) in table.items()},
        preset=name,
    )


def _spec_or_error(name: str, where: str) -> ParamSpec:
    try:
        return SPEC_BY_NAME[name]
    except KeyError:
        raise InputError(f"{where}: unknown parameter {name!r}") from None


def _checked_value(spec: ParamSpec, value: Any, where: str) -> float | int:
    label = f"{where}: {spec.section}.{spec.name}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{label} must be a number, got {type(value).__name__} {value!r}")
    if spec.kind is int:
        if isinstance(value, float):
            if not value.is_integer():
                raise InputError(f"{label} must be an integer, got {value!r}")
            value = int(value)
    else:
        value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{label} must be finite, got {value!r}")
    if spec.positive and value <= 0:
        raise InputError(f"{label} must be > 0 [{spec.unit}], got {value!r}")
    if spec.nonnegative and value < 0:
        raise InputError(f"{label} must be >= 0 [{spec.unit}], got {value!r}")
    return value


def params_from_mapping(data: dict[str, Any], where: str) -> VehicleParams:
    """Build a parameter set from parsed TOML (see the module docstring for the layout)."""
    data = dict(data)
    data.pop("control", None)  # the controller gains' table: read by load_control_gains
    preset = data.pop("preset", "model4")
    if not isinstance(preset, str):
        raise InputError(f"{where}: preset must be a string, got {preset!r}")
    base = load_preset(preset)
    coefficients = {c.name: c for c in base.coefficients()}
    for section, entries in data.items():
        if section not in SECTIONS:
            raise InputError(
                f"{where}: unknown key {section!r} (sections: {', '.join(SECTIONS)}, and preset)"
            )
        if not isinstance(entries, dict):
            raise InputError(f"{where}: [{section}] must be a table, got {entries!r}")
        for name, entry in entries.items():
            spec = SPEC_BY_NAME.get(name)
            if spec is None or spec.section != section:
                raise InputError(f"{where}: unknown parameter {section}.{name}")
            source = f"file: {where}"
            if isinstance(entry, dict):
                extra = set(entry) - {"value", "unit", "source", "description"}
                if extra or "value" not in entry:
                    raise InputError(
                        f"{where}: {section}.{name} must be a number or "
                        "{ value = ..., unit = ..., source = ... }"
                        + (f" (unknown key {sorted(extra)[0]!r})" if extra else "")
                    )
                if "unit" in entry and entry["unit"] != spec.unit:
                    raise InputError(
                        f"{where}: {section}.{name} is in {spec.unit}, the file says {entry['unit']!r}"
                    )
                if "source" in entry:
                    if not isinstance(entry["source"], str):
                        raise InputError(f"{where}: {section}.{name}.source must be a string")
                    source = entry["source"]
                value = entry["value"]
            else:
                value = entry
            value = _checked_value(spec, value, where)
            if value == base.coefficient(name).value and not isinstance(entry, dict):
                source = base.coefficient(name).source  # unchanged value keeps its source
            coefficients[name] = Coefficient(spec, value, source)
    return VehicleParams(coefficients, preset)


def load_params(path: str | Path) -> VehicleParams:
    """Load a parameter TOML file; errors name the file and the key."""
    return params_from_mapping(read_toml(path, "parameter file"), where=str(path))


def resolve_params(params_file: str | Path | None = None, preset: str = "model4") -> VehicleParams:
    """The set a command runs with: the file if one is given, else the named preset."""
    return load_params(params_file) if params_file else load_preset(preset)


def _toml_value(value: float | int | str) -> str:
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # JSON escapes are valid TOML basic strings
    return repr(value)


def dumps_toml(params: VehicleParams) -> str:
    """The whole set as TOML that :func:`load_params` reads back to an equal set."""
    lines = [
        f"# squidctl vehicle parameters (preset {params.preset}); SI units, angles in degrees.",
        "# Edit a value and its source; a bare number is accepted too.",
        f"preset = {_toml_value(params.preset)}",
    ]
    for section in SECTIONS:
        lines.append("")
        lines.append(f"[{section}]")
        for c in params.coefficients():
            if c.spec.section != section:
                continue
            lines.append(
                f"{c.name} = {{ value = {_toml_value(c.value)}, unit = {_toml_value(c.unit)}, "
                f"source = {_toml_value(c.source)} }}"
            )
    return "\n".join(lines) + "\n"


# --- controller gains (sim.control.autopilot) ----------------------------------------------------------
# The assisted-control loops (sim.control.autopilot) take their PID gains from the model, linearised
# about the operating point (sim.control.autopilot.linearise); what is tunable is the closed loop each
# is placed at: a bandwidth ω [rad/s], a damping ratio ζ and the integral pole as a fraction
# of ω, plus the reference generators' rate and acceleration limits and the guidance
# settings.  They live in a ``[control]`` table of the parameter file, with the same
# ``name = value`` or ``name = { value, unit, source }`` forms; :func:`load_control_gains`
# reads it (the vehicle's coefficients ignore it), and a missing key keeps the default below.
CONTROL_SPECS: tuple[ParamSpec, ...] = (
    _s("control", "control_period_s", float, "s", "controller update period"),
    _s("control", "heading_bandwidth_rad_s", float, "rad/s", "heading loop: closed-loop ω"),
    _s("control", "heading_damping", float, "1", "heading loop: damping ratio ζ"),
    _s("control", "heading_rate_max_deg_s", float, "deg/s", "heading reference: largest turn rate"),
    _s("control", "heading_accel_max_deg_s2", float, "deg/s²",
       "heading reference: largest yaw acceleration"),
    _s("control", "depth_bandwidth_rad_s", float, "rad/s", "depth loop: closed-loop ω"),
    _s("control", "depth_damping", float, "1", "depth loop: damping ratio ζ"),
    _s("control", "depth_rate_max_m_s", float, "m/s", "depth reference: largest vertical speed"),
    _s("control", "depth_accel_max_m_s2", float, "m/s²",
       "depth reference: largest vertical acceleration"),
    _s("control", "speed_bandwidth_rad_s", float, "rad/s", "surge-speed loop: closed-loop ω"),
    _s("control", "speed_accel_max_m_s2", float, "m/s²", "speed reference: largest acceleration"),
    _s("control", "position_bandwidth_rad_s", float, "rad/s", "station keeping: closed-loop ω"),
    _s("control", "position_damping", float, "1", "station keeping: damping ratio ζ"),
    _s("control", "attitude_bandwidth_rad_s", float, "rad/s", "roll/pitch loops: closed-loop ω"),
    _s("control", "attitude_damping", float, "1", "roll/pitch loops: damping ratio ζ"),
    _s("control", "integral_ratio", float, "1", "integral pole as a fraction of the bandwidth",
       positive=False, nonnegative=True),
    _s("control", "los_lookahead_m", float, "m", "line-of-sight guidance: lookahead distance Δ"),
    _s("control", "waypoint_acceptance_m", float, "m", "waypoint reached within this radius"),
    _s("control", "brake_freq_hz", float, "Hz", "auto-brake: frequency limit of the min-time strategy"),
    _s("control", "brake_amplitude_deg", float, "deg", "auto-brake: ray amplitude θmax"),
    _s("control", "fin_freq_slew_hz_s", float, "Hz/s",
       "autopilot output: largest rate of change of a fin's frequency N"),
    _s("control", "fin_amplitude_slew_deg_s", float, "deg/s",
       "autopilot output: largest rate of change of a fin's amplitude θmax"),
    _s("control", "fin_center_slew_deg_s", float, "deg/s",
       "autopilot output: largest rate of change of a fin's centre angle θc"),
)
CONTROL_SPEC_BY_NAME: dict[str, ParamSpec] = {spec.name: spec for spec in CONTROL_SPECS}

_MODEL4_CONTROL: dict[str, tuple[float, str]] = {
    "control_period_s": (0.1, "design: 10 Hz, 5x the fastest wave (2 Hz); docs/assist.md"),
    "heading_bandwidth_rad_s": (0.8, "design: docs/assist.md (90° in < 15 s at 0.2 m/s)"),
    "heading_damping": (1.0, "design: critically damped, no overshoot"),
    "heading_rate_max_deg_s": (15.0, "design: a 90° turn in ~7 s; Table 3.2 turns at 40°/s"),
    "heading_accel_max_deg_s2": (6.0, "design: well inside the fins' yaw moment at 0.2 m/s"),
    "depth_bandwidth_rad_s": (0.25, "design: docs/assist.md"),
    "depth_damping": (1.0, "design: critically damped, no overshoot"),
    "depth_rate_max_m_s": (0.04, "design: Fig. 4.7 descends at ~0.02 m/s with θc 30°"),
    "depth_accel_max_m_s2": (0.002, "design: ~1 N on M + Mz = 460 kg, half the fins' heave at "
                                    "0.2 m/s"),
    "speed_bandwidth_rad_s": (0.6, "design: docs/assist.md"),
    "speed_accel_max_m_s2": (0.02, "design: ~1.4 N on M + Mx = 68.8 kg"),
    "position_bandwidth_rad_s": (0.35, "design: docs/assist.md"),
    "position_damping": (1.0, "design: critically damped"),
    "attitude_bandwidth_rad_s": (0.6, "design: docs/assist.md"),
    "attitude_damping": (0.9, "design"),
    "integral_ratio": (0.25, "design: integral pole at ω/4"),
    "los_lookahead_m": (1.0, "design: Δ ≈ 0.7 body lengths (Fossen 2011 §10.3.2: 1.5-2.5 L is "
                             "usual for ships; a 4 m square needs less)"),
    "waypoint_acceptance_m": (0.15, "design"),
    "brake_freq_hz": (2.0, "Table 3.1's hardest brake; 2π·2 Hz·45° = 565°/s < servo rate"),
    "brake_amplitude_deg": (45.0, "Table 3.1 (θmax 45°)"),
    # A ray's angle is θc + θmax sin φ, so its speed is at most |θc'| + |θmax'| + 2π|N|θmax:
    # what the amplitude and centre slews add comes out of the servo rate (600°/s), and the
    # autopilot keeps the wave's own 2π|N|θmax that much lower.  N itself moves no ray faster
    # (the phase φ stays continuous) but each Hz/s asks the servo for 2π·θmax of acceleration.
    "fin_freq_slew_hz_s": (40.0, "design: −2 → +2 Hz in one 0.1 s control step, no tighter "
                                 "yet: heave at rest is bought with thrust and the allocator "
                                 "flips the wave direction, which 4-20 Hz/s slows enough for "
                                 "ALT_HOLD engaged on a dive to sink 6-12 cm (5 cm bound; "
                                 "benchmarks/althold_engage.py); 4 Hz/s keeps every issue-15 "
                                 "bound (benchmarks/command_slew.py)"),
    "fin_amplitude_slew_deg_s": (180.0, "design: 0 → 60° in 1/3 s; 30% of the 600°/s servo "
                                        "rate (60-120°/s: station keeping in a side current, "
                                        "weathervane, lost the point by 4-53 cm)"),
    "fin_center_slew_deg_s": (60.0, "design: the ±30° of §4.3.2 in 1 s; 10% of the 600°/s "
                                    "servo rate"),
}


class ControlGains:
    """The controller settings (``CONTROL_SPECS``) with their sources; ``gains.heading_damping``."""

    __slots__ = ("_coefficients",)

    def __init__(self, coefficients: dict[str, Coefficient] | None = None):
        base = {name: Coefficient(CONTROL_SPEC_BY_NAME[name], value, source)
                for name, (value, source) in _MODEL4_CONTROL.items()}
        base.update(coefficients or {})
        object.__setattr__(self, "_coefficients", base)

    def __getattr__(self, name: str) -> Any:
        try:
            return self._coefficients[name].value
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name, value):  # pragma: no cover - immutability guard
        raise AttributeError("ControlGains is immutable; use replace()")

    def coefficients(self) -> list[Coefficient]:
        return [self._coefficients[spec.name] for spec in CONTROL_SPECS]

    def replace(self, source: str = "override", **values: float) -> ControlGains:
        updated = dict(self._coefficients)
        for name, value in values.items():
            spec = CONTROL_SPEC_BY_NAME.get(name)
            if spec is None:
                raise InputError(f"replace(): unknown controller setting {name!r}")
            updated[name] = Coefficient(spec, _checked_value(spec, value, "replace()"), source)
        return ControlGains(updated)

    def to_dict(self) -> dict[str, Any]:
        return {c.name: {"value": c.value, "unit": c.unit, "source": c.source,
                         "description": c.spec.description} for c in self.coefficients()}


def dumps_control_toml(gains: ControlGains) -> str:
    """The ``[control]`` table that :func:`load_control_gains` reads back to equal gains."""
    lines = ["", "[control]  # the assisted-control loops (sim.control.autopilot; docs/assist.md)"]
    for c in gains.coefficients():
        lines.append(f"{c.name} = {{ value = {_toml_value(c.value)}, unit = "
                     f"{_toml_value(c.unit)}, source = {_toml_value(c.source)} }}")
    return "\n".join(lines) + "\n"


def control_gains_from_mapping(data: dict[str, Any], where: str) -> ControlGains:
    """The ``[control]`` table of a parsed parameter file (absent: the defaults)."""
    table = data.get("control", {})
    if not isinstance(table, dict):
        raise InputError(f"{where}: [control] must be a table")
    coefficients = {}
    for name, entry in table.items():
        spec = CONTROL_SPEC_BY_NAME.get(name)
        if spec is None:
            raise InputError(f"{where}: unknown parameter control.{name}")
        source = f"file: {where}"
        if isinstance(entry, dict):
            if "value" not in entry or set(entry) - {"value", "unit", "source", "description"}:
                raise InputError(f"{where}: control.{name} must be a number or "
                                 "{ value = ..., unit = ..., source = ... }")
            if "unit" in entry and entry["unit"] != spec.unit:
                raise InputError(f"{where}: control.{name} is in {spec.unit}, the file says "
                                 f"{entry['unit']!r}")
            source = entry.get("source", source)
            entry = entry["value"]
        coefficients[name] = Coefficient(spec, _checked_value(spec, entry, where), source)
    return ControlGains(coefficients)


def load_control_gains(path: str | Path | None = None) -> ControlGains:
    """The controller settings of a parameter file's ``[control]`` table (None: defaults)."""
    if path is None:
        return ControlGains()
    return control_gains_from_mapping(read_toml(path, "parameter file"), str(path))
