"""The fin-command protocol's messages: plain dataclasses with units, no bytes, no I/O.

One dataclass per thing the controller and Model-4's servo board say to each other
(docs/protocol.md lists them with their wire ids).  Field names carry their units
(``_hz``, ``_deg``, ``_cdeg``, ``_mm``, ``_ml``, ``_v``, ``_ms``).  Floats travel as IEEE
float32, so a value survives the wire exactly only if it is a float32 number; the
conversions from :class:`sim.core.commands.FinCommand` round through :func:`f32` so that
``from_fin_command(cmd)`` equals what the other end decodes.

The wire binding (:func:`wire`): each dataclass names the dialect message it is
(``protocols/wire/squid.xml`` or the common.xml it includes) and how its attributes map
onto that message's fields -- ``fields=`` (one wire field per attribute, in attribute order)
or its own ``to_fields``/``from_fields`` (units and sentinels converted there).  The id,
field order, wire types and CRC_EXTRA are the XML's alone: :mod:`protocols.wire.codec` reads them
from pymavlink's generated module and builds its encoder and decoder tables from
:data:`BOUND`; ``to_board=True`` marks what the controller sends (the board accepts those
ids and dispatches on those types), ``command=True`` the fin commands that feed the board's
watchdog (:data:`COMMAND_TYPES`).

:meth:`problem` on a command message returns why the board must refuse it (or None); the
codec calls it on every decoded frame, so a frame with a valid CRC but an impossible value
(NaN, 200 Hz, amplitude beyond asin's domain) is rejected, never applied.

Conversions: :func:`fin_wave_from_command` / :meth:`FinWaveSet.to_fin_command` and
:func:`messages_from_command` (what a client sends for one FinCommand).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from dataclasses import fields as dataclass_fields
from enum import IntEnum, IntFlag

from sim.core.commands import RAYS_PER_FIN, FinCommand, FinWave
from sim.model.envelope import DEFAULT as ENVELOPE

# --- limits the board enforces (docs/protocol.md, "Limits") -------------------------------
# A frame outside these field limits is malformed for every board; the board core then holds
# a well-formed command against its own vehicle's envelope (sim.model.envelope, from its parameters).
MAX_FREQ_HZ = ENVELOPE.max_freq_hz
MAX_AMPLITUDE_DEG = ENVELOPE.max_amplitude_deg
MAX_CENTER_DEG = 90.0
MAX_WAVE_NUMBER = ENVELOPE.max_wave_number
MAX_RAY_CDEG = 9000        # ±90° in centi-degrees
MAX_CAUDAL_DEG = 90.0
N_RAYS_PER_FIN = RAYS_PER_FIN  # the servo layout of the wire (sim.core.commands: one place)
N_RAYS = 2 * N_RAYS_PER_FIN   # 34 side-fin rays
N_SERVOS = N_RAYS + 2          # + 2 caudal servos
ALL_SERVOS_MASK = (1 << N_SERVOS) - 1

_F32 = struct.Struct("<f")


def f32(x: float) -> float:
    """``x`` rounded to the nearest float32, as it will arrive over the wire."""
    return _F32.unpack(_F32.pack(x))[0]


class Failsafe(IntEnum):
    """SQUID_FAILSAFE: why the board holds the fins flat."""

    NONE = 0
    DISARMED = 1
    COMMAND_TIMEOUT = 2
    HEARTBEAT_TIMEOUT = 3
    ALL_STOP = 4


class Fault(IntFlag):
    """SQUID_FAULT bits in BoardStatus.faults."""

    RATE_LIMITED = 1
    RANGE_CLIPPED = 2
    UNDERVOLTAGE = 4
    COMMAND_REJECTED = 8
    LEAK = 16            # the leak detector reads water now
    SERVO_DRIVER = 32    # the servo driver is not known to be healthy (squid.xml says when)


class TrimValid(IntFlag):
    WEIGHT_X = 1
    WEIGHT_Z = 2
    PISTON_FORE = 4
    PISTON_AFT = 8
    BG = 16


# --- the wire binding ----------------------------------------------------------------------
# dataclass -> the dialect message it is bound to (its name in the XML); filled by @wire in
# this module's order, read by protocols.wire.codec (tables), protocols.board.core (dispatch)
BOUND: dict[type, str] = {}

# common.xml's MAV_CMD_COMPONENT_ARM_DISARM: the COMMAND_LONG that is ArmDisarm (the codec's
# tests check it against the generated module)
MAV_CMD_COMPONENT_ARM_DISARM = 400


def wire(name: str, *, fields: tuple[str, ...] | None = None, targets: bool = False,
         to_board: bool = False, command: bool = False):
    """Bind a message dataclass to the dialect message ``name``.

    ``fields``: the wire field of each dataclass attribute, in attribute order (a plain
    one-to-one mapping; with ``targets`` the encoder fills ``target_system`` and
    ``target_component``; any other wire field is zero); without it the class defines ``to_fields(self, ts, tc) -> dict``
    (wire field -> value, arrays as sequences, missing fields zero) and
    ``from_fields(cls, d) -> instance`` (None: this frame is not one the dataclass carries,
    it stays a :class:`RawMessage`)."""
    def bind(cls):
        if name in BOUND.values():
            raise TypeError(f"{name} is bound twice ({cls.__name__})")
        cls.WIRE_NAME = name
        cls.WIRE_FIELDS = fields
        cls.WIRE_TARGETS = targets
        cls.TO_BOARD = to_board
        cls.COMMAND = command
        if fields is not None:
            attrs = tuple(f.name for f in dataclass_fields(cls))
            if len(attrs) != len(fields):
                raise TypeError(f"{cls.__name__}: {len(attrs)} attributes, {len(fields)} wire fields")

            def to_fields(self, ts: int, tc: int) -> dict:
                out = {w: getattr(self, a) for w, a in zip(fields, attrs, strict=True)}
                if targets:
                    out.update(target_system=ts, target_component=tc)
                return out

            def from_fields(klass, d: dict):
                return klass(*[d[w] for w in fields])

            cls.to_fields = to_fields
            cls.from_fields = classmethod(from_fields)
        elif not (hasattr(cls, "to_fields") and hasattr(cls, "from_fields")):
            raise TypeError(f"{cls.__name__}: bound to {name} without fields= or to_fields/from_fields")
        BOUND[cls] = name
        return cls
    return bind


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _wave_problem(side: str, freq: float, amp: float, center: float, k: float) -> str | None:
    if not _finite(freq, amp, center, k):
        return f"{side} fin wave has a non-finite value"
    if abs(freq) > MAX_FREQ_HZ:
        return f"{side} fin |N| {abs(freq):g} Hz exceeds {MAX_FREQ_HZ:g} Hz"
    if not 0.0 <= amp <= MAX_AMPLITUDE_DEG:
        return f"{side} fin amplitude {amp:g}° outside 0..{MAX_AMPLITUDE_DEG:g}°"
    if abs(center) > MAX_CENTER_DEG:
        return f"{side} fin centre {center:g}° outside ±{MAX_CENTER_DEG:g}°"
    if not 0.0 < k <= MAX_WAVE_NUMBER:
        return f"{side} fin wave number {k:g} outside (0, {MAX_WAVE_NUMBER:g}]"
    return None


_FIN_WAVE_FIELDS = ("right_freq", "right_amplitude", "right_center", "right_wave_number",
                    "left_freq", "left_amplitude", "left_center", "left_wave_number")


# --- controller -> board ------------------------------------------------------------------
@wire("SQUID_FIN_WAVE", fields=_FIN_WAVE_FIELDS, targets=True, to_board=True, command=True)
@dataclass(frozen=True, slots=True)
class FinWaveSet:
    """SQUID_FIN_WAVE: the travelling wave of both side fins (Eqs. 3.1, 3.2, 4.20)."""

    right_freq_hz: float = 0.0
    right_amplitude_deg: float = 0.0
    right_center_deg: float = 0.0
    right_wave_number: float = 1.0
    left_freq_hz: float = 0.0
    left_amplitude_deg: float = 0.0
    left_center_deg: float = 0.0
    left_wave_number: float = 1.0

    def problem(self) -> str | None:
        # fast path first (NaN fails every comparison, so finiteness is implied); the
        # message is only built for a bad frame
        if (-MAX_FREQ_HZ <= self.right_freq_hz <= MAX_FREQ_HZ
                and -MAX_FREQ_HZ <= self.left_freq_hz <= MAX_FREQ_HZ
                and 0.0 <= self.right_amplitude_deg <= MAX_AMPLITUDE_DEG
                and 0.0 <= self.left_amplitude_deg <= MAX_AMPLITUDE_DEG
                and -MAX_CENTER_DEG <= self.right_center_deg <= MAX_CENTER_DEG
                and -MAX_CENTER_DEG <= self.left_center_deg <= MAX_CENTER_DEG
                and 0.0 < self.right_wave_number <= MAX_WAVE_NUMBER
                and 0.0 < self.left_wave_number <= MAX_WAVE_NUMBER):
            return None
        return (_wave_problem("right", self.right_freq_hz, self.right_amplitude_deg,
                              self.right_center_deg, self.right_wave_number)
                or _wave_problem("left", self.left_freq_hz, self.left_amplitude_deg,
                                 self.left_center_deg, self.left_wave_number))

    @property
    def right(self) -> FinWave:
        return FinWave(self.right_freq_hz, self.right_amplitude_deg, self.right_center_deg,
                       self.right_wave_number)

    @property
    def left(self) -> FinWave:
        return FinWave(self.left_freq_hz, self.left_amplitude_deg, self.left_center_deg,
                       self.left_wave_number)

    def to_fin_command(self, caudal_deg: float = 0.0, bg_m: float | None = None) -> FinCommand:
        return FinCommand(right=self.right, left=self.left, caudal_deg=caudal_deg, bg_m=bg_m)

    @property
    def flat(self) -> bool:
        return self.right_freq_hz == 0.0 and self.left_freq_hz == 0.0


def fin_wave_from_command(command: FinCommand) -> FinWaveSet:
    r, lf = command.right, command.left
    return FinWaveSet(f32(r.freq_hz), f32(r.amplitude_deg), f32(r.center_deg), f32(r.wave_number),
                      f32(lf.freq_hz), f32(lf.amplitude_deg), f32(lf.center_deg),
                      f32(lf.wave_number))


@wire("SQUID_RAY_SETPOINTS", to_board=True, command=True)
@dataclass(frozen=True, slots=True)
class RaySetpoints:
    """SQUID_RAY_SETPOINTS: all 34 rays + 2 caudal servos in one frame, centi-degrees.

    ``angles_cdeg[0:17]`` right fin root to tip, ``[17:34]`` left fin, ``[34:36]`` caudal.
    Bit i of ``valid_mask`` says angle i is a set-point; a clear bit holds that servo."""

    angles_cdeg: tuple[int, ...] = (0,) * N_SERVOS
    valid_mask: int = ALL_SERVOS_MASK

    def problem(self) -> str | None:
        if len(self.angles_cdeg) != N_SERVOS:
            return f"ray set-points need {N_SERVOS} angles, got {len(self.angles_cdeg)}"
        if self.valid_mask & ~ALL_SERVOS_MASK or self.valid_mask < 0:
            return "ray set-point mask has bits beyond servo 35"
        for a in self.angles_cdeg:
            if not -MAX_RAY_CDEG <= a <= MAX_RAY_CDEG:
                return f"ray set-point {a} cdeg outside ±{MAX_RAY_CDEG}"
        return None

    def to_fields(self, ts: int, tc: int) -> dict:
        return {"target_system": ts, "target_component": tc, "valid_mask": self.valid_mask,
                "angle": self.angles_cdeg}

    @classmethod
    def from_fields(cls, d: dict) -> RaySetpoints:
        return cls(tuple(d["angle"]), d["valid_mask"])


@wire("SQUID_CAUDAL", to_board=True, command=True)
@dataclass(frozen=True, slots=True)
class CaudalAngles:
    """SQUID_CAUDAL: both caudal servo angles (deg); their mean is Eq. 4.19's ``ang``."""

    upper_deg: float = 0.0
    lower_deg: float = 0.0

    def problem(self) -> str | None:
        if not _finite(self.upper_deg, self.lower_deg):
            return "caudal angle is not finite"
        if max(abs(self.upper_deg), abs(self.lower_deg)) > MAX_CAUDAL_DEG:
            return f"caudal angle beyond ±{MAX_CAUDAL_DEG:g}°"
        return None

    @property
    def mean_deg(self) -> float:
        return 0.5 * (self.upper_deg + self.lower_deg)

    def to_fields(self, ts: int, tc: int) -> dict:
        return {"target_system": ts, "target_component": tc,
                "angle": (self.upper_deg, self.lower_deg)}

    @classmethod
    def from_fields(cls, d: dict) -> CaudalAngles:
        return cls(*d["angle"])


@wire("SQUID_TRIM", to_board=True, command=True)
@dataclass(frozen=True, slots=True)
class Trim:
    """SQUID_TRIM: trim and ballast set-points; a None field is not a set-point."""

    weight_x_mm: float | None = None   # fore-aft moving weight, + forward of its rail centre
    weight_z_mm: float | None = None   # vertical moving weight, + up
    piston_fore_ml: float | None = None
    piston_aft_ml: float | None = None
    bg_mm: float | None = None          # BG (Table 2.1): CG below the centre of buoyancy

    def problem(self) -> str | None:
        values = [v for v in (self.weight_x_mm, self.weight_z_mm, self.piston_fore_ml,
                              self.piston_aft_ml, self.bg_mm) if v is not None]
        if not _finite(*values):
            return "trim value is not finite"
        if any(abs(v) > 1e4 for v in values):
            return "trim value beyond ±10000 (mm or mL)"
        if self.bg_mm is not None and self.bg_mm < 0:
            return f"BG must be >= 0 mm, got {self.bg_mm:g}"
        return None

    # SQUID_TRIM_VALID bit of each attribute, in attribute order (cg_weight[0:2],
    # piston_volume[0:2], bg on the wire)
    _VALID = (TrimValid.WEIGHT_X, TrimValid.WEIGHT_Z, TrimValid.PISTON_FORE,
              TrimValid.PISTON_AFT, TrimValid.BG)

    def to_fields(self, ts: int, tc: int) -> dict:
        valid = 0
        vals = []
        for bit, v in zip(self._VALID, (self.weight_x_mm, self.weight_z_mm, self.piston_fore_ml,
                                        self.piston_aft_ml, self.bg_mm), strict=True):
            if v is not None:
                valid |= bit
            vals.append(0.0 if v is None else v)
        return {"target_system": ts, "target_component": tc, "valid": valid,
                "cg_weight": vals[0:2], "piston_volume": vals[2:4], "bg": vals[4]}

    @classmethod
    def from_fields(cls, d: dict) -> Trim:
        valid = d["valid"]
        if valid & ~0x1F:
            raise ValueError("trim valid mask has unknown bits")
        vals = list(d["cg_weight"]) + list(d["piston_volume"]) + [d["bg"]]
        return cls(*[v if valid & b else None for v, b in zip(vals, cls._VALID, strict=True)])


@wire("COMMAND_LONG", to_board=True)
@dataclass(frozen=True, slots=True)
class ArmDisarm:
    """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM (param1 = 1 arm, 0 disarm); every other
    COMMAND_LONG decodes as a :class:`RawMessage`."""

    arm: bool = True

    def problem(self) -> str | None:
        return None

    def to_fields(self, ts: int, tc: int) -> dict:
        return {"target_system": ts, "target_component": tc,
                "command": MAV_CMD_COMPONENT_ARM_DISARM, "param1": 1.0 if self.arm else 0.0}

    @classmethod
    def from_fields(cls, d: dict) -> ArmDisarm | None:
        if d["command"] != MAV_CMD_COMPONENT_ARM_DISARM:
            return None  # another command: a RawMessage for the board's command handler
        p1 = d["param1"]
        if p1 not in (0.0, 1.0):
            raise ValueError("arm/disarm param1 must be 0 or 1")
        return cls(p1 == 1.0)


@wire("SQUID_ALL_STOP", fields=("reason",), targets=True, to_board=True)
@dataclass(frozen=True, slots=True)
class AllStop:
    """SQUID_ALL_STOP: fins flat now; the board stays stopped until it is re-armed."""

    reason: int = 0  # 0 operator, 1 controller software, 2 watchdog

    def problem(self) -> str | None:
        return None if 0 <= self.reason <= 255 else "all-stop reason is one byte"


@wire("SQUID_SIM_STEP", fields=("steps", "request_id"), targets=True, to_board=True)
@dataclass(frozen=True, slots=True)
class SimStep:
    """SQUID_SIM_STEP (emulator only): hold the model clock and advance ``steps`` steps
    (0: hold only); ``RELEASE`` gives the clock back to real time.  The reply echoes
    ``request_id`` with the steps since reboot."""

    RELEASE = 0xFFFFFFFF

    steps: int = 0
    request_id: int = 0

    def problem(self) -> str | None:
        if not 0 <= self.steps <= 0xFFFFFFFF or not 0 <= self.request_id <= 0xFFFF:
            return "sim step out of range"
        return None


# --- both directions / standard messages ----------------------------------------------------
@wire("HEARTBEAT", to_board=True)
@dataclass(frozen=True, slots=True)
class Heartbeat:
    """HEARTBEAT.  The controller sends it at >= 10 Hz; the board at 1 Hz as MAV_TYPE_SUBMARINE."""

    type: int = 6          # MAV_TYPE_GCS for a controller; 12 MAV_TYPE_SUBMARINE for the board
    autopilot: int = 8     # MAV_AUTOPILOT_INVALID (not a flight controller)
    base_mode: int = 0     # bit 128 MAV_MODE_FLAG_SAFETY_ARMED
    custom_mode: int = 0
    system_status: int = 4  # MAV_STATE_ACTIVE

    def problem(self) -> str | None:
        return None

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & 128)

    def to_fields(self, ts: int, tc: int) -> dict:
        return {"type": self.type, "autopilot": self.autopilot, "base_mode": self.base_mode,
                "custom_mode": self.custom_mode, "system_status": self.system_status,
                "mavlink_version": 3}

    @classmethod
    def from_fields(cls, d: dict) -> Heartbeat:
        return cls(d["type"], d["autopilot"], d["base_mode"], d["custom_mode"], d["system_status"])


@wire("COMMAND_ACK", fields=("command", "result"))
@dataclass(frozen=True, slots=True)
class CommandAck:
    """COMMAND_ACK: the board's answer to a COMMAND_LONG (result: MAV_RESULT)."""

    command: int
    result: int

    def problem(self) -> str | None:
        return None


@wire("TIMESYNC", fields=("tc1", "ts1"), to_board=True)
@dataclass(frozen=True, slots=True)
class Timesync:
    """TIMESYNC: a request has tc1 = 0; the answer echoes ts1 (the round-trip probe)."""

    tc1: int
    ts1: int

    def problem(self) -> str | None:
        return None


UINT16_MAX = 0xFFFF
UINT32_MAX = 0xFFFFFFFF


def _millivolts(volts: float | None) -> int:
    """A voltage as a uint16 mV field: UINT16_MAX unknown, a larger one saturates below it."""
    return UINT16_MAX if volts is None else min(int(round(volts * 1000)), UINT16_MAX - 1)


@wire("SYS_STATUS")
@dataclass(frozen=True, slots=True)
class SysStatus:
    """SYS_STATUS subset the board fills: supply voltage (V; None unknown), load."""

    voltage_v: float | None = None
    load_permille: int = 0
    errors_comm: int = 0

    def problem(self) -> str | None:
        return None

    def to_fields(self, ts: int, tc: int) -> dict:
        return {"voltage_battery": _millivolts(self.voltage_v), "current_battery": -1,
                "battery_remaining": -1, "load": min(self.load_permille, UINT16_MAX),
                "errors_comm": min(self.errors_comm, UINT16_MAX)}

    @classmethod
    def from_fields(cls, d: dict) -> SysStatus:
        v = d["voltage_battery"]
        return cls(None if v == UINT16_MAX else v / 1000.0, d["load"], d["errors_comm"])


@wire("ATTITUDE", fields=("time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed",
                         "yawspeed"))
@dataclass(frozen=True, slots=True)
class Attitude:
    """ATTITUDE in MAVLink's aeronautical frame (FRD body, NED world): rad, rad/s."""

    time_boot_ms: int
    roll: float
    pitch: float
    yaw: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float

    def problem(self) -> str | None:
        # a receiver's plausibility check: it turns most CRC-16 collisions into rejections
        if not (-3.1416 <= self.roll <= 3.1416 and -3.1416 <= self.pitch <= 3.1416
                and -3.1416 <= self.yaw <= 3.1416 and -100.0 <= self.rollspeed <= 100.0
                and -100.0 <= self.pitchspeed <= 100.0 and -100.0 <= self.yawspeed <= 100.0):
            return "attitude angle beyond ±π or rate beyond ±100 rad/s"
        return None


@wire("LOCAL_POSITION_NED", fields=("time_boot_ms", "x", "y", "z", "vx", "vy", "vz"))
@dataclass(frozen=True, slots=True)
class LocalPositionNed:
    """LOCAL_POSITION_NED: position (m) and velocity (m/s) in the local NED frame."""

    time_boot_ms: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float

    def problem(self) -> str | None:
        if not (abs(self.x) <= 1e6 and abs(self.y) <= 1e6 and abs(self.z) <= 1e6
                and abs(self.vx) <= 100.0 and abs(self.vy) <= 100.0 and abs(self.vz) <= 100.0):
            return "position beyond 1000 km or speed beyond 100 m/s"
        return None


# --- board -> controller --------------------------------------------------------------------
@wire("SQUID_BOARD_STATUS")
@dataclass(frozen=True, slots=True)
class BoardStatus:
    """SQUID_BOARD_STATUS at 10 Hz: armed, failsafe, the wave actually applied, supply, faults."""

    time_boot_ms: int = 0
    armed: bool = False
    failsafe: Failsafe = Failsafe.DISARMED
    applied: FinWaveSet = field(default_factory=FinWaveSet)
    caudal_deg: float = 0.0
    supply_voltage_v: float | None = None   # None: unknown (UINT16_MAX on the wire)
    faults: Fault = Fault(0)
    last_command_age_ms: int | None = None   # None: no command yet (UINT32_MAX)
    commands_received: int = 0
    commands_rejected: int = 0
    max_ray_angle_deg: float = 0.0

    def problem(self) -> str | None:
        if self.applied.problem() is not None:
            return "applied wave: " + self.applied.problem()
        if not (abs(self.caudal_deg) <= MAX_CAUDAL_DEG and 0.0 <= self.max_ray_angle_deg <= 180.0):
            return "board status angle out of range"
        return None

    @property
    def fins_flat(self) -> bool:
        return self.applied.flat and self.max_ray_angle_deg < 0.5

    def to_fields(self, ts: int, tc: int) -> dict:
        a = self.applied
        age = (UINT32_MAX if self.last_command_age_ms is None
               else min(self.last_command_age_ms, UINT32_MAX - 1))
        return {"time_boot_ms": self.time_boot_ms, "armed": int(self.armed),
                "failsafe": int(self.failsafe),
                **{w: getattr(a, f) for w, f in zip(_FIN_WAVE_FIELDS, _FIN_WAVE_ATTRS, strict=True)},
                "caudal": self.caudal_deg, "supply_voltage": _millivolts(self.supply_voltage_v),
                "faults": int(self.faults), "last_command_age": age,
                # counters saturate rather than overflow their wire type after years of uptime
                "commands_received": min(self.commands_received, UINT32_MAX),
                "commands_rejected": min(self.commands_rejected, UINT32_MAX),
                "max_ray_angle": self.max_ray_angle_deg}

    @classmethod
    def from_fields(cls, d: dict) -> BoardStatus:
        if d["failsafe"] not in Failsafe._value2member_map_ or d["armed"] > 1:
            raise ValueError("board status with an unknown failsafe state")
        age = d["last_command_age"]
        return cls(
            time_boot_ms=d["time_boot_ms"], armed=bool(d["armed"]),
            failsafe=Failsafe(d["failsafe"]), applied=FinWaveSet.from_fields(d),
            caudal_deg=d["caudal"],
            supply_voltage_v=None if d["supply_voltage"] == UINT16_MAX else d["supply_voltage"] / 1000.0,
            faults=Fault(d["faults"] & _KNOWN_FAULTS),  # a newer board's bits: dropped
            last_command_age_ms=None if age == UINT32_MAX else age,
            commands_received=d["commands_received"], commands_rejected=d["commands_rejected"],
            max_ray_angle_deg=d["max_ray_angle"])


_FIN_WAVE_ATTRS = tuple(f.name for f in dataclass_fields(FinWaveSet))
_KNOWN_FAULTS = sum(int(f) for f in Fault)  # every SQUID_FAULT bit Fault names


# SQUID_BOARD_INFO.flags bit: a servo calibration is loaded
INFO_FLAG_CALIBRATED = 64
# SQUID_BOARD_INFO.flags: the BoardInfo attribute of each bit squid.xml defines
INFO_FLAGS = {"emulator": 1, "physics": 2, "has_depth": 4, "has_imu": 8, "has_dvl": 16,
              "has_position": 32, "calibrated": INFO_FLAG_CALIBRATED}


def info_flags(flags: int) -> dict:
    """BoardInfo's flag attributes of a SQUID_BOARD_INFO.flags value; unknown bits dropped,
    absent ones False."""
    return {name: bool(flags & bit) for name, bit in INFO_FLAGS.items()}


def sensor_flags(flags: int) -> dict:
    """BoardInfo's sensor attributes (``has_depth``, ``has_imu``, ``has_dvl``,
    ``has_position``) of a sensor set's ``flags`` (the same bits)."""
    return {k: v for k, v in info_flags(flags).items() if k.startswith("has_")}


@wire("SQUID_BOARD_INFO")
@dataclass(frozen=True, slots=True)
class BoardInfo:
    """SQUID_BOARD_INFO: the board's step, limits and (emulator) model fingerprint."""

    dt_s: float = 0.01
    model_crc: int | None = None       # None: unknown (a real board, or no physics)
    servo_range_deg: float = 90.0
    servo_rate_deg_s: float = 600.0
    caudal_range_deg: float = 45.0
    rays_per_fin: int = N_RAYS_PER_FIN
    emulator: bool = False
    physics: bool = False
    has_depth: bool = False   # flags bit 4: a depth sensor (SCALED_PRESSURE)
    has_imu: bool = False     # flags bit 8: an IMU (ATTITUDE)
    calibrated: bool = False  # flags bit 64: a servo calibration is loaded (squid.xml says when)
    has_dvl: bool = False     # flags bit 16: a DVL (ODOMETRY)
    has_position: bool = False  # flags bit 32: a position fix (VISION_POSITION_ESTIMATE)

    def problem(self) -> str | None:
        if not (_finite(self.servo_range_deg, self.servo_rate_deg_s, self.caudal_range_deg)
                and self.dt_s > 0):
            return "board info with impossible values"
        return None

    def to_fields(self, ts: int, tc: int) -> dict:
        return {"dt": int(round(self.dt_s * 1e6)), "model_crc": self.model_crc or 0,
                "servo_range": self.servo_range_deg, "servo_rate": self.servo_rate_deg_s,
                "caudal_range": self.caudal_range_deg, "rays_per_fin": self.rays_per_fin,
                "flags": sum(bit for name, bit in INFO_FLAGS.items() if getattr(self, name))}

    @classmethod
    def from_fields(cls, d: dict) -> BoardInfo:
        return cls(d["dt"] / 1e6, d["model_crc"] or None, d["servo_range"], d["servo_rate"],
                   d["caudal_range"], d["rays_per_fin"], **info_flags(d["flags"]))


@wire("SQUID_RAY_ANGLES")
@dataclass(frozen=True, slots=True)
class RayAngles:
    """SQUID_RAY_ANGLES: the 36 servo angles the board is driving now, centi-degrees."""

    time_boot_ms: int = 0
    angles_cdeg: tuple[int, ...] = (0,) * N_SERVOS

    def problem(self) -> str | None:
        return None

    def to_fields(self, ts: int, tc: int) -> dict:
        return {"time_boot_ms": self.time_boot_ms, "angle": self.angles_cdeg}

    @classmethod
    def from_fields(cls, d: dict) -> RayAngles:
        return cls(d["time_boot_ms"], tuple(d["angle"]))


@dataclass(frozen=True, slots=True)
class RawMessage:
    """Any message of the dialect no dataclass is bound to (common.xml's sensor messages,
    a COMMAND_LONG other than arm/disarm): fields by their XML names, arrays as sequences.
    The codec decodes such a frame into one and encodes one with the generated layout
    (missing fields zero)."""

    msg_id: int
    name: str
    fields: dict

    def problem(self) -> str | None:
        return None


BUSY_ANOTHER_CONTROLLER = 1
BUSY_TEXT = "board busy: another controller is connected"


@wire("SQUID_BOARD_BUSY", fields=("served_ms", "reason"))
@dataclass(frozen=True, slots=True)
class BoardBusy:
    """SQUID_BOARD_BUSY (board -> a second controller): the board serves another controller
    and closes this connection; nothing this controller sent is applied.  ``reason``:
    :data:`BUSY_ANOTHER_CONTROLLER`."""

    served_ms: int = 0
    reason: int = BUSY_ANOTHER_CONTROLLER

    def problem(self) -> str | None:
        return None


# the fin commands (command=True): what the board counts, checks against its envelope and
# lets feed its command watchdog
COMMAND_TYPES = tuple(cls for cls in BOUND if cls.COMMAND)


def messages_from_command(command: FinCommand) -> list:
    """What a client sends for one :class:`FinCommand`: the fin wave, the caudal angle, and a
    trim frame when the command sets BG."""
    out: list = [fin_wave_from_command(command),
                 CaudalAngles(f32(command.caudal_deg), f32(command.caudal_deg))]
    if command.bg_m is not None:
        out.append(Trim(bg_mm=f32(command.bg_m * 1000.0)))
    return out
