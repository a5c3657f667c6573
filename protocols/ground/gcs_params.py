"""The MAVLink parameter table of the ground-station face: vehicle coefficients + bridge settings.

MAVLink param ids are at most 16 characters, the vehicle's coefficient names (sim.model.params)
are longer, so every coefficient gets a fixed short name here.  The mapping is part of the
interface (docs/mavlink.md lists it): a ground station's saved parameter file must keep
meaning the same thing, so names are never derived from positions or generated, and a
new coefficient in :data:`sim.model.params.SPECS` without a name here fails the tests
(tests/mavlink/test_core.py) instead of silently going missing.

Groups: BODY_ (body), FIN_ (fins), INR_ (inertia), HYD_ (hydrodynamics) are the vehicle's
coefficients in SI units (the unit is in docs/mavlink.md and ``squidctl params show``);
PILOT_ (stick mapping) and FS_ (failsafes) are the bridge's own settings, named as ArduSub
names its failsafe parameters so an ArduSub operator finds them.

Values travel as float32 (PARAM_VALUE.param_value); integers as MAV_PARAM_TYPE_INT32 with the
value cast to float, the way ArduPilot does (MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT).
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass

from protocols.ground.gcs_core import Failsafes, PilotSettings
from sim.core.errors import InputError
from sim.model.envelope import envelope_for
from sim.operator.failsafe import HealthSettings

# coefficient name (sim.model.params) -> MAVLink param id.  Stable: append, never rename.
VEHICLE_PARAM_IDS: dict[str, str] = {
    "mass_kg": "BODY_MASS",
    "body_length_m": "BODY_LENGTH",
    "overall_length_m": "BODY_LEN_ALL",
    "body_breadth_m": "BODY_BREADTH",
    "body_thickness_m": "BODY_THICK",
    "tail_length_m": "BODY_TAIL_LEN",
    "bg_m": "BODY_BG",
    "fin_length_m": "FIN_LENGTH",
    "fin_breadth_m": "FIN_BREADTH",
    "rays_per_fin": "FIN_RAYS",
    "wave_number_x_fin_length": "FIN_WAVE_NUM",
    "amplitude_taper": "FIN_AMP_TAPER",
    "servo_range_deg": "FIN_SERVO_RANGE",
    "servo_rate_deg_s": "FIN_SERVO_RATE",
    "caudal_range_deg": "FIN_CAUDAL_RNG",
    "added_mass_x_kg": "INR_ADD_MX",
    "added_mass_y_kg": "INR_ADD_MY",
    "added_mass_z_kg": "INR_ADD_MZ",
    "inertia_xx_kg_m2": "INR_IXX",
    "inertia_yy_kg_m2": "INR_IYY",
    "inertia_zz_kg_m2": "INR_IZZ",
    "added_inertia_xx_kg_m2": "INR_ADD_JXX",
    "added_inertia_yy_kg_m2": "INR_ADD_JYY",
    "added_inertia_zz_kg_m2": "INR_ADD_JZZ",
    "density_kg_m3": "HYD_RHO",
    "gravity_m_s2": "HYD_GRAVITY",
    "drag_x_kg_m": "HYD_DRAG_X",
    "drag_y_kg_m": "HYD_DRAG_Y",
    "drag_z_kg_m": "HYD_DRAG_Z",
    "roll_damping_kg_m2": "HYD_DAMP_ROLL",
    "pitch_damping_kg_m2": "HYD_DAMP_PITCH",
    "yaw_damping_kg_m2": "HYD_DAMP_YAW",
    "lift_yuv_kg_m": "HYD_LIFT_YUV",
    "lift_zuw_kg_m": "HYD_LIFT_ZUW",
    "tail_lift_kg_m_deg": "HYD_TAIL_LIFT",
    "yaw_lift_arm_body_lengths": "HYD_YAW_LIFT_ARM",
    "bg_min_m": "BODY_BG_MIN",
    "bg_max_m": "BODY_BG_MAX",
    "max_freq_hz": "FIN_MAX_HZ",
}

# Coefficients a running simulator cannot take: the fin charts hold for K·fL = 1 (Eq. 3.1)
# and the ray count is the hardware's.
FIXED_COEFFICIENTS = frozenset({"rays_per_fin", "wave_number_x_fin_length"})

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True)
class BridgeParam:
    """A setting of the bridge itself: id, default, limits, integer?, meaning."""

    param_id: str
    attr: str           # where the bridge keeps it: 'pilot.<field>' or 'failsafe.<field>'
    default: float
    lo: float
    hi: float
    integer: bool
    description: str


BRIDGE_PARAMS: tuple[BridgeParam, ...] = (
    BridgeParam("PILOT_MAX_HZ", "pilot.max_freq_hz", 2.0, 0.0, 5.0, False,
                "fin frequency at full forward stick x = ±1000 [Hz]"),
    BridgeParam("PILOT_YAW_HZ", "pilot.yaw_freq_hz", 1.0, 0.0, 5.0, False,
                "frequency difference (each fin) at full yaw r = ±1000 [Hz]"),
    BridgeParam("PILOT_AMP_DEG", "pilot.amplitude_deg", 45.0, 0.0, 85.0, False,
                "ray amplitude θmax of the pilot's waves [deg]"),
    BridgeParam("PILOT_CTR_DEG", "pilot.max_center_deg", 30.0, 0.0, 60.0, False,
                "centre of oscillation at z = 0 (deeper) / 1000 (shallower) [deg]"),
    BridgeParam("FS_PILOT_INPUT", "failsafe.pilot_action", 1, 0, 2, True,
                "no pilot input: 0 off, 1 fins neutral, 2 neutral and disarm"),
    BridgeParam("FS_PILOT_TIMEOUT", "failsafe.pilot_timeout_s", 3.0, 0.1, 60.0, False,
                "pilot input timeout [s] (ArduSub default 3)"),
    BridgeParam("FS_GCS_ENABLE", "failsafe.gcs_action", 1, 0, 1, True,
                "no GCS heartbeat: 0 off, 1 all stop"),
    BridgeParam("FS_GCS_TIMEOUT", "failsafe.gcs_timeout_s", 5.0, 0.5, 120.0, False,
                "GCS heartbeat timeout [s] (ArduSub default 5)"),
    # the vehicle failsafes (sim.operator.failsafe: ArduSub's names, values and defaults; appended)
    BridgeParam("FS_LEAK_ENABLE", "health.leak_action", 1, 0, 2, True,
                "leak: 0 off, 1 warn only, 2 surface (ArduSub default 1)"),
    BridgeParam("BATT_LOW_VOLT", "health.batt_low_volt", 7.0, 0.0, 30.0, False,
                "low battery voltage [V], 0 off (2S at 3.5 V a cell)"),
    BridgeParam("BATT_LOW_TIMER", "health.batt_low_timer_s", 10.0, 0.0, 120.0, False,
                "seconds below a battery threshold before it acts [s] (default 10)"),
    BridgeParam("BATT_FS_LOW_ACT", "health.batt_low_action", 0, 0, 3, True,
                "low battery: 0 none, 1 warn, 2 disarm, 3 surface (default 0)"),
    BridgeParam("BATT_CRT_VOLT", "health.batt_crt_volt", 0.0, 0.0, 30.0, False,
                "critical battery voltage [V], 0 off (default 0)"),
    BridgeParam("BATT_FS_CRT_ACT", "health.batt_crt_action", 0, 0, 3, True,
                "critical battery: 0 none, 1 warn, 2 disarm, 3 surface (default 0)"),
    BridgeParam("FS_PRESS_ENABLE", "health.press_action", 0, 0, 1, True,
                "enclosure pressure: 0 off, 1 warn (ArduSub default 0)"),
    BridgeParam("FS_PRESS_MAX", "health.press_max_pa", 105000.0, 50000.0, 300000.0, False,
                "enclosure pressure limit [Pa] (ArduSub default 105000)"),
    BridgeParam("FS_TEMP_ENABLE", "health.temp_action", 0, 0, 1, True,
                "enclosure temperature: 0 off, 1 warn (ArduSub default 0)"),
    BridgeParam("FS_TEMP_MAX", "health.temp_max_c", 62.0, 0.0, 150.0, False,
                "enclosure temperature limit [degC] (ArduSub default 62)"),
    BridgeParam("FS_CRASH_CHECK", "health.crash_action", 0, 0, 2, True,
                "crash check: 0 off, 1 warn, 2 disarm (ArduSub default 0)"),
    BridgeParam("ARMING_CHECK", "arming.check", 1, 0, 0x7FFFFFFF, True,
                "pre-arm checks: 1 all, 0 none, else bits (ArduPilot's)"),
)


def as_float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(value)))[0]


@dataclass(frozen=True)
class ParamEntry:
    param_id: str
    index: int
    value: float        # as the wire carries it (float32)
    param_type: int


class ParamTable:
    """The ordered parameter list; reads and checked writes.

    ``params``: a :class:`sim.model.params.VehicleParams`; ``writable_vehicle``: whether vehicle
    coefficients may be changed (the in-process simulator: yes; a board: no, its constants
    are its firmware's).  ``on_vehicle_change(params)`` is called with the new set after a
    successful write; ``bridge`` is an object whose ``pilot``/``failsafe`` attributes hold the
    bridge settings."""

    def __init__(self, params, bridge, writable_vehicle: bool = True, on_vehicle_change=None):
        self.params = params
        self.bridge = bridge
        self.writable_vehicle = writable_vehicle
        self.on_vehicle_change = on_vehicle_change
        self._by_coefficient = {c.name: c for c in params.coefficients()}
        missing = [n for n in self._by_coefficient if n not in VEHICLE_PARAM_IDS]
        if missing:  # a coefficient with no MAVLink name would be invisible to the operator
            raise InputError(f"no MAVLink parameter id for {', '.join(missing)}")
        self._ids: list[str] = [VEHICLE_PARAM_IDS[n] for n in self._by_coefficient]
        self._ids += [b.param_id for b in BRIDGE_PARAMS]
        self._coefficient_of = {VEHICLE_PARAM_IDS[n]: n for n in self._by_coefficient}
        self._bridge_of = {b.param_id: b for b in BRIDGE_PARAMS}

    def __len__(self) -> int:
        return len(self._ids)

    @property
    def ids(self) -> list[str]:
        return list(self._ids)

    def _get_attr(self, spec: BridgeParam):
        group, name = spec.attr.split(".")
        return getattr(getattr(self.bridge, group), name)

    def entry(self, key: str | int) -> ParamEntry | None:
        """By id (str) or index (int); None if there is no such parameter."""
        if isinstance(key, int):
            if not 0 <= key < len(self._ids):
                return None
            pid = self._ids[key]
        else:
            pid = key
            if pid not in self._coefficient_of and pid not in self._bridge_of:
                return None
        index = self._ids.index(pid)
        if pid in self._coefficient_of:
            c = self.params.coefficient(self._coefficient_of[pid])
            integer = c.spec.kind is int
            value = c.value
        else:
            spec = self._bridge_of[pid]
            integer = spec.integer
            value = self._get_attr(spec)
        return ParamEntry(pid, index, as_float32(value),
                          MAV_PARAM_TYPE_INT32 if integer else MAV_PARAM_TYPE_REAL32)

    def entries(self) -> list[ParamEntry]:
        return [self.entry(i) for i in range(len(self._ids))]

    def _envelope_problem(self, param_id: str, value: float) -> str | None:
        """The pilot's settings against the vehicle's command envelope (sim.model.envelope): the
        same limits as a CLI flag or a scenario file."""

        envelope = envelope_for(self.params)
        if param_id in ("PILOT_MAX_HZ", "PILOT_YAW_HZ") and value > envelope.max_freq_hz:
            return f"{param_id} above the |N| limit {envelope.max_freq_hz:g} Hz"
        if param_id in ("PILOT_AMP_DEG", "PILOT_CTR_DEG"):
            pilot = self.bridge.pilot
            amplitude = value if param_id == "PILOT_AMP_DEG" else pilot.amplitude_deg
            center = value if param_id == "PILOT_CTR_DEG" else pilot.max_center_deg
            if envelope.wave_problem("pilot", 0.0, amplitude, center):  # short: a STATUSTEXT
                return (f"{param_id}: {amplitude:g}+{center:g} deg beyond servo range "
                        f"{envelope.servo_range_deg:g}")
        return None

    def set(self, param_id: str, value: float) -> tuple[ParamEntry | None, str | None]:
        """Write ``value``; returns (the entry now, None) or (the unchanged entry, why not)."""
        current = self.entry(param_id)
        if current is None:
            return None, f"unknown parameter {param_id}"
        if not math.isfinite(value):
            return current, f"{param_id}: value must be finite"
        if param_id in self._bridge_of:
            spec = self._bridge_of[param_id]
            if spec.integer:
                if value != round(value):
                    return current, f"{param_id} takes an integer"
                value = int(round(value))
            if not spec.lo <= value <= spec.hi:
                return current, f"{param_id} must be in {spec.lo:g}..{spec.hi:g}"
            problem = self._envelope_problem(param_id, value)
            if problem:
                return current, problem[:50]
            group, name = spec.attr.split(".")
            setattr(getattr(self.bridge, group), name, value)
            return self.entry(param_id), None
        name = self._coefficient_of[param_id]
        if not self.writable_vehicle:
            return current, f"{param_id} is read-only on a board"
        if name in FIXED_COEFFICIENTS:
            return current, f"{param_id} is fixed (the fin charts hold for it)"
        if self.params.coefficient(name).spec.kind is int:
            value = int(round(value))
        try:
            updated = self.params.replace(source="set over MAVLink (PARAM_SET)", **{name: value})
        except InputError as exc:
            return current, str(exc)[:50]
        self.params = updated
        if self.on_vehicle_change is not None:
            self.on_vehicle_change(updated)
        return self.entry(param_id), None


# --- parameter files: QGroundControl's .params, Mission Planner's .param ---------------------
class DefaultSettings:
    """The bridge's settings at their defaults (what a freshly started ``mavlink serve``
    serves): the ``bridge`` of a :class:`ParamTable` for ``squidctl params export``."""

    def __init__(self, params):
        from types import SimpleNamespace

        self.pilot = PilotSettings()
        self.pilot.servo_range_deg = params.servo_range_deg
        self.failsafe = Failsafes()
        self.health = HealthSettings()
        self.arming = SimpleNamespace(check=1)


def _value_text(entry: ParamEntry) -> str:
    """The value as the wire carries it, in the fewest digits that give the same float32."""
    if entry.param_type == MAV_PARAM_TYPE_INT32:
        return str(int(entry.value))
    for digits in range(6, 10):
        text = f"{entry.value:.{digits}g}"
        if as_float32(float(text)) == entry.value:
            return text
    return repr(entry.value)


def dumps_qgc(table: ParamTable, system_id: int = 1, component_id: int = 1,
              version: str = "") -> str:
    """QGroundControl's parameter file (ParameterManager's "Save to file"): a ``#`` header,
    then ``vehicle-id<TAB>component-id<TAB>NAME<TAB>value<TAB>MAV_PARAM_TYPE`` lines."""
    lines = [f"# Onboard parameters for Vehicle {system_id}", "#", "# Stack: ArduPilot",
             "# Vehicle: Sub", f"# Version: squidctl {version}".rstrip(), "# Git Revision: ",
             "#", "# Vehicle-Id Component-Id Name Value Type"]
    for e in sorted(table.entries(), key=lambda e: e.param_id):
        lines.append(f"{system_id}\t{component_id}\t{e.param_id}\t{_value_text(e)}\t"
                     f"{e.param_type}")
    return "\n".join(lines) + "\n"


def dumps_mp(table: ParamTable) -> str:
    """Mission Planner's parameter file: ``NAME,value`` lines, sorted by name."""
    return "".join(f"{e.param_id},{_value_text(e)}\n"
                   for e in sorted(table.entries(), key=lambda e: e.param_id))


PARAM_FILE_SUFFIXES = (".params", ".param")


def read_param_file(path) -> list[tuple[int, str, float]]:
    """(line number, NAME, value) of a QGC ``.params`` or Mission Planner ``.param`` file
    (by its extension); InputError naming ``file:line`` for a line that is neither."""
    from pathlib import Path

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in PARAM_FILE_SUFFIXES:
        raise InputError(f"{path}: a parameter file ends in .params (QGC) or .param "
                         "(Mission Planner)")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None
    out = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{path}:{number}"
        if suffix == ".params":
            fields = line.split("\t") if "\t" in line else line.split()
            if len(fields) != 5:
                raise InputError(f"{where}: expected 'vehicle-id component-id NAME value "
                                 f"type' (5 fields), got {len(fields)}")
            name, value_text, type_text = fields[2], fields[3], fields[4]
            if type_text.strip() not in ("1", "2", "3", "4", "5", "6", "7", "8", "9", "10"):
                raise InputError(f"{where}: {type_text!r} is not a MAV_PARAM_TYPE")
        else:
            fields = [f for f in re.split(r"[,\s]+", line) if f]
            if len(fields) != 2:
                raise InputError(f"{where}: expected 'NAME,value', got {raw.strip()!r}")
            name, value_text = fields
        try:
            value = float(value_text)
        except ValueError:
            raise InputError(f"{where}: {name}: {value_text!r} is not a number") from None
        out.append((number, name.strip(), value))
    return out


def apply_param_file(table: ParamTable, path) -> int:
    """Set every entry of the file as a PARAM_SET would (same checks); a value already in
    force is no change (a board's read-only coefficients in an exported file).  The first bad
    entry raises InputError naming ``file:line``.  Returns how many entries were read."""
    entries = read_param_file(path)
    for number, name, value in entries:
        current = table.entry(name)
        if current is not None and math.isfinite(value) and as_float32(value) == current.value:
            continue
        _, problem = table.set(name, value)
        if problem:
            raise InputError(f"{path}:{number}: {problem}")
    return len(entries)


def teleop_failsafe_settings(path, params):
    """(``sim.operator.failsafe.HealthSettings``, ARMING_CHECK) from a QGC ``.params`` or Mission
    Planner ``.param`` file, for ``teleop --failsafe-params`` (teleop runs the same vehicle
    failsafes and pre-arm checks as ``mavlink serve``, by the same names).  The vehicle
    failsafes' entries and ARMING_CHECK are set with a PARAM_SET's checks; any other entry
    (an exported file's coefficients and pilot settings) must hold the value in force, since
    teleop has no such setting to change -- else InputError naming ``file:line``."""
    settings = DefaultSettings(params)
    table = ParamTable(params, settings, writable_vehicle=False)
    takes = [b.param_id for b in BRIDGE_PARAMS if b.attr.startswith(("health.", "arming."))]
    for number, name, value in read_param_file(path):
        current = table.entry(name)
        if current is None:
            raise InputError(f"{path}:{number}: unknown parameter {name}")
        if name not in takes:
            if math.isfinite(value) and as_float32(value) == current.value:
                continue
            raise InputError(f"{path}:{number}: {name} is not a teleop setting (teleop "
                             f"takes {', '.join(takes)})")
        _, problem = table.set(name, value)
        if problem:
            raise InputError(f"{path}:{number}: {problem}")
    return settings.health, int(settings.arming.check)
