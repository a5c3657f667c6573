"""The wire codec: :mod:`protocols.messages` dataclasses <-> MAVLink 2 frames.  No I/O.

Framing is MAVLink 2 (docs/protocol.md, "Frame"): ``0xFD, len, incompat, compat, seq, sysid,
compid, msgid[3], payload[len], crc[2], (signature[13])``, CRC-16/MCRF4XX over everything after
the start marker plus the message's CRC_EXTRA byte, trailing zero bytes of the payload cut.
Message layouts (field order, lengths, CRC_EXTRA) come from the Python pymavlink's mavgen
generates from ``protocols/dialect/squid.xml`` (:mod:`protocols.dialect_module`); this module
does its own framing so that it can

* resynchronise the way the protocol specifies: after a bad frame (bad CRC, unknown id,
  impossible length, bad signature) rescan from the byte after that frame's 0xFD, so one
  corrupted length byte never swallows the good frames behind it (pymavlink's stock parser
  skips the whole claimed length);
* reject a frame whose CRC is right but whose values the board must not apply
  (``message.problem()``: NaN, |N| > 5 Hz, ...);
* be fast: one ``struct`` pack/unpack and a C CRC (fastcrc, which pymavlink already uses)
  per frame.

Signing (MAVLink 2, optional): :class:`Signing` with a 32-byte key (:func:`load_key` reads a
key file), SHA-256 over key + frame, first 6 bytes, 48-bit timestamp in 10 µs since
2015-01-01, strictly increasing per (sysid, compid, link id) so a replayed frame is refused.
"""

from __future__ import annotations

import hashlib
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from sim.errors import InputError

from . import messages as m

STX = 0xFD
HEADER_LEN = 10          # STX .. msgid
SIGNATURE_LEN = 13
INCOMPAT_SIGNED = 0x01

try:  # pymavlink depends on fastcrc; the fallback is the same CRC in pure Python
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover
    def _mcrf4xx(data, crc=0xFFFF):
        for b in data:
            tmp = b ^ (crc & 0xFF)
            tmp = (tmp ^ (tmp << 4)) & 0xFF
            crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
        return crc


def crc_mcrf4xx(data, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (poly 0x1021 reflected, init 0xFFFF): MAVLink's X.25 checksum."""
    return _mcrf4xx(data, crc)


# ids (docs/protocol.md)
MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_COMMAND_LONG = 76
MSG_COMMAND_ACK = 77
MSG_TIMESYNC = 111
MSG_FIN_WAVE = 42100
MSG_RAY_SETPOINTS = 42101
MSG_CAUDAL = 42102
MSG_TRIM = 42103
MSG_ALL_STOP = 42104
MSG_BOARD_STATUS = 42105
MSG_RAY_ANGLES = 42106
MSG_SIM_STEP = 42107
MSG_BOARD_INFO = 42108
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_COMPONENT_ARM_DISARM = 400

UINT16_MAX = 0xFFFF
UINT32_MAX = 0xFFFFFFFF


@dataclass(frozen=True)
class MsgSpec:
    """One message's wire layout, taken from the mavgen-generated class."""

    msg_id: int
    name: str
    length: int               # full (untruncated) payload length
    crc_extra: bytes          # one byte
    packer: struct.Struct
    names: tuple[str, ...]    # wire order
    array_lengths: tuple[int, ...]
    cls: type                 # the generated pymavlink class
    target_index: int = -1    # index of target_system in the unpacked values, -1 none


_SPECS: dict[int, MsgSpec] | None = None


def specs() -> dict[int, MsgSpec]:
    """Every message of the dialect (ours and common.xml's), by id."""
    global _SPECS
    if _SPECS is None:
        from .dialect_module import load

        mod = load()
        out = {}
        for msg_id, cls in mod.mavlink_map.items():
            names = tuple(cls.ordered_fieldnames)
            # a char[N] field packs as one "Ns" value (bytes), not N values
            types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
            lengths = tuple(0 if types.get(name) == "char" else n
                            for name, n in zip(names, cls.array_lengths, strict=True))
            target_index, flat = -1, 0
            for name, count in zip(names, lengths, strict=True):
                if name == "target_system":
                    target_index = flat
                flat += count or 1
            out[msg_id] = MsgSpec(msg_id, cls.msgname, cls.unpacker.size, bytes([cls.crc_extra]),
                                  cls.unpacker, names, lengths, cls, target_index)
        _SPECS = out
        _build_fast_paths(out)
    return _SPECS


_FIN_WAVE_WIRE = ("right_freq", "right_amplitude", "right_center", "right_wave_number",
                  "left_freq", "left_amplitude", "left_center", "left_wave_number")
_FIN_WAVE_ATTRS = ("right_freq_hz", "right_amplitude_deg", "right_center_deg", "right_wave_number",
                   "left_freq_hz", "left_amplitude_deg", "left_center_deg", "left_wave_number")
# the fin wave is the frame sent 20 times a second: encode and decode it without the
# dict round trip (same layout, checked against the generated field order)
_FAST_DECODE: dict = {}
_FAST_ENCODE: dict = {}


def _build_fast_paths(all_specs: dict[int, MsgSpec]) -> None:
    import operator

    spec = all_specs[MSG_FIN_WAVE]
    names = list(spec.names)
    pick = operator.itemgetter(*[names.index(n) for n in _FIN_WAVE_WIRE])
    fin_wave = m.FinWaveSet

    def decode_fin_wave(values):
        return fin_wave(*pick(values))

    _FAST_DECODE[MSG_FIN_WAVE] = decode_fin_wave
    attr_of = dict(zip(_FIN_WAVE_WIRE, _FIN_WAVE_ATTRS, strict=True))
    order = [attr_of.get(n, n) for n in names]  # target_* stay as names, filled by the encoder
    get = operator.attrgetter(*[a for a in order if a in _FIN_WAVE_ATTRS])
    slots = [i for i, a in enumerate(order) if a in _FIN_WAVE_ATTRS]
    ts_i, tc_i = names.index("target_system"), names.index("target_component")
    if slots != list(range(8)) or {ts_i, tc_i} != {8, 9}:  # pragma: no cover - mavgen changed
        return
    pack = spec.packer.pack

    def encode_fin_wave(msg, ts, tc):
        return pack(*get(msg), ts, tc) if ts_i == 8 else pack(*get(msg), tc, ts)

    _FAST_ENCODE[m.FinWaveSet] = encode_fin_wave


# --- per-message field mapping -------------------------------------------------------------
# Each binding turns a dataclass into a dict of wire field -> value (arrays as sequences) and
# back.  Missing wire fields are zero.
def _fin_wave_fields(msg: m.FinWaveSet, ts: int, tc: int) -> dict:
    return {"target_system": ts, "target_component": tc,
            "right_freq": msg.right_freq_hz, "right_amplitude": msg.right_amplitude_deg,
            "right_center": msg.right_center_deg, "right_wave_number": msg.right_wave_number,
            "left_freq": msg.left_freq_hz, "left_amplitude": msg.left_amplitude_deg,
            "left_center": msg.left_center_deg, "left_wave_number": msg.left_wave_number}


def _fin_wave_from(d: dict) -> m.FinWaveSet:
    return m.FinWaveSet(d["right_freq"], d["right_amplitude"], d["right_center"],
                        d["right_wave_number"], d["left_freq"], d["left_amplitude"],
                        d["left_center"], d["left_wave_number"])


def _status_fields(msg: m.BoardStatus, ts: int, tc: int) -> dict:
    a = msg.applied
    volt = UINT16_MAX if msg.supply_voltage_v is None else min(int(round(msg.supply_voltage_v * 1000)), UINT16_MAX - 1)
    age = UINT32_MAX if msg.last_command_age_ms is None else min(msg.last_command_age_ms, UINT32_MAX - 1)
    return {"time_boot_ms": msg.time_boot_ms, "armed": int(msg.armed), "failsafe": int(msg.failsafe),
            "right_freq": a.right_freq_hz, "right_amplitude": a.right_amplitude_deg,
            "right_center": a.right_center_deg, "right_wave_number": a.right_wave_number,
            "left_freq": a.left_freq_hz, "left_amplitude": a.left_amplitude_deg,
            "left_center": a.left_center_deg, "left_wave_number": a.left_wave_number,
            "caudal": msg.caudal_deg, "supply_voltage": volt, "faults": int(msg.faults),
            "last_command_age": age,
            # counters saturate rather than overflow their wire type after years of uptime
            "commands_received": min(msg.commands_received, UINT32_MAX),
            "commands_rejected": min(msg.commands_rejected, UINT32_MAX),
            "max_ray_angle": msg.max_ray_angle_deg}


_KNOWN_FAULTS = sum(int(f) for f in m.Fault)  # every SQUID_FAULT bit messages.Fault names


def _status_from(d: dict) -> m.BoardStatus:
    if d["failsafe"] not in m.Failsafe._value2member_map_ or d["armed"] > 1:
        raise ValueError("board status with an unknown failsafe state")
    return m.BoardStatus(
        time_boot_ms=d["time_boot_ms"], armed=bool(d["armed"]), failsafe=m.Failsafe(d["failsafe"]),
        applied=_fin_wave_from(d), caudal_deg=d["caudal"],
        supply_voltage_v=None if d["supply_voltage"] == UINT16_MAX else d["supply_voltage"] / 1000.0,
        faults=m.Fault(d["faults"] & _KNOWN_FAULTS),  # a newer board's bits: dropped
        last_command_age_ms=None if d["last_command_age"] == UINT32_MAX else d["last_command_age"],
        commands_received=d["commands_received"], commands_rejected=d["commands_rejected"],
        max_ray_angle_deg=d["max_ray_angle"])


def _trim_fields(msg: m.Trim, ts: int, tc: int) -> dict:
    valid = 0
    vals = []
    for bit, v in ((m.TrimValid.WEIGHT_X, msg.weight_x_mm), (m.TrimValid.WEIGHT_Z, msg.weight_z_mm),
                   (m.TrimValid.PISTON_FORE, msg.piston_fore_ml), (m.TrimValid.PISTON_AFT, msg.piston_aft_ml),
                   (m.TrimValid.BG, msg.bg_mm)):
        if v is not None:
            valid |= bit
        vals.append(0.0 if v is None else v)
    return {"target_system": ts, "target_component": tc, "valid": valid,
            "cg_weight": vals[0:2], "piston_volume": vals[2:4], "bg": vals[4]}


def _trim_from(d: dict) -> m.Trim:
    valid = d["valid"]
    if valid & ~0x1F:
        raise ValueError("trim valid mask has unknown bits")
    vals = list(d["cg_weight"]) + list(d["piston_volume"]) + [d["bg"]]
    bits = (1, 2, 4, 8, 16)
    return m.Trim(*[v if valid & b else None for v, b in zip(vals, bits, strict=True)])


def _heartbeat_fields(msg: m.Heartbeat, ts: int, tc: int) -> dict:
    return {"type": msg.type, "autopilot": msg.autopilot, "base_mode": msg.base_mode,
            "custom_mode": msg.custom_mode, "system_status": msg.system_status,
            "mavlink_version": 3}


def _sys_status_fields(msg: m.SysStatus, ts: int, tc: int) -> dict:
    volt = UINT16_MAX if msg.voltage_v is None else min(int(round(msg.voltage_v * 1000)), UINT16_MAX - 1)
    return {"voltage_battery": volt, "current_battery": -1, "battery_remaining": -1,
            "load": min(msg.load_permille, UINT16_MAX), "errors_comm": min(msg.errors_comm, UINT16_MAX)}


def _sys_status_from(d: dict) -> m.SysStatus:
    v = d["voltage_battery"]
    return m.SysStatus(None if v == UINT16_MAX else v / 1000.0, d["load"], d["errors_comm"])


_ATT = ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")
_LPN = ("x", "y", "z", "vx", "vy", "vz")

# type -> (msg id, to-fields); id -> from-fields
_ENCODERS = {
    m.FinWaveSet: (MSG_FIN_WAVE, _fin_wave_fields),
    m.RaySetpoints: (MSG_RAY_SETPOINTS, lambda msg, ts, tc: {
        "target_system": ts, "target_component": tc, "valid_mask": msg.valid_mask,
        "angle": msg.angles_cdeg}),
    m.CaudalAngles: (MSG_CAUDAL, lambda msg, ts, tc: {
        "target_system": ts, "target_component": tc, "angle": (msg.upper_deg, msg.lower_deg)}),
    m.Trim: (MSG_TRIM, _trim_fields),
    m.AllStop: (MSG_ALL_STOP, lambda msg, ts, tc: {
        "target_system": ts, "target_component": tc, "reason": msg.reason}),
    m.BoardStatus: (MSG_BOARD_STATUS, _status_fields),
    m.RayAngles: (MSG_RAY_ANGLES, lambda msg, ts, tc: {
        "time_boot_ms": msg.time_boot_ms, "angle": msg.angles_cdeg}),
    m.SimStep: (MSG_SIM_STEP, lambda msg, ts, tc: {
        "target_system": ts, "target_component": tc, "steps": msg.steps,
        "request_id": msg.request_id}),
    m.BoardInfo: (MSG_BOARD_INFO, lambda msg, ts, tc: {
        "dt": int(round(msg.dt_s * 1e6)), "model_crc": msg.model_crc or 0,
        "servo_range": msg.servo_range_deg, "servo_rate": msg.servo_rate_deg_s,
        "caudal_range": msg.caudal_range_deg, "rays_per_fin": msg.rays_per_fin,
        "flags": ((1 if msg.emulator else 0) | (2 if msg.physics else 0)
                  | (4 if msg.has_depth else 0) | (8 if msg.has_imu else 0)
                  | (m.INFO_FLAG_CALIBRATED if msg.calibrated else 0))}),
    m.Heartbeat: (MSG_HEARTBEAT, _heartbeat_fields),
    m.ArmDisarm: (MSG_COMMAND_LONG, lambda msg, ts, tc: {
        "target_system": ts, "target_component": tc, "command": MAV_CMD_COMPONENT_ARM_DISARM,
        "param1": 1.0 if msg.arm else 0.0}),
    m.CommandAck: (MSG_COMMAND_ACK, lambda msg, ts, tc: {
        "command": msg.command, "result": msg.result}),
    m.Timesync: (MSG_TIMESYNC, lambda msg, ts, tc: {"tc1": msg.tc1, "ts1": msg.ts1}),
    m.SysStatus: (MSG_SYS_STATUS, _sys_status_fields),
    m.Attitude: (MSG_ATTITUDE, lambda msg, ts, tc: {
        "time_boot_ms": msg.time_boot_ms, **{k: getattr(msg, k) for k in _ATT}}),
    m.LocalPositionNed: (MSG_LOCAL_POSITION_NED, lambda msg, ts, tc: {
        "time_boot_ms": msg.time_boot_ms, **{k: getattr(msg, k) for k in _LPN}}),
}


def _command_long_from(d: dict):
    if d["command"] == MAV_CMD_COMPONENT_ARM_DISARM:
        p1 = d["param1"]
        if p1 not in (0.0, 1.0):
            raise ValueError("arm/disarm param1 must be 0 or 1")
        return m.ArmDisarm(p1 == 1.0)
    return m.RawMessage(MSG_COMMAND_LONG, "COMMAND_LONG", d)


_DECODERS = {
    MSG_FIN_WAVE: _fin_wave_from,
    MSG_RAY_SETPOINTS: lambda d: m.RaySetpoints(tuple(d["angle"]), d["valid_mask"]),
    MSG_CAUDAL: lambda d: m.CaudalAngles(*d["angle"]),
    MSG_TRIM: _trim_from,
    MSG_ALL_STOP: lambda d: m.AllStop(d["reason"]),
    MSG_BOARD_STATUS: _status_from,
    MSG_RAY_ANGLES: lambda d: m.RayAngles(d["time_boot_ms"], tuple(d["angle"])),
    MSG_SIM_STEP: lambda d: m.SimStep(d["steps"], d["request_id"]),
    MSG_BOARD_INFO: lambda d: m.BoardInfo(
        d["dt"] / 1e6, d["model_crc"] or None, d["servo_range"], d["servo_rate"],
        d["caudal_range"], d["rays_per_fin"], bool(d["flags"] & 1), bool(d["flags"] & 2),
        bool(d["flags"] & 4), bool(d["flags"] & 8), bool(d["flags"] & m.INFO_FLAG_CALIBRATED)),
    MSG_HEARTBEAT: lambda d: m.Heartbeat(d["type"], d["autopilot"], d["base_mode"],
                                         d["custom_mode"], d["system_status"]),
    MSG_COMMAND_LONG: _command_long_from,
    MSG_COMMAND_ACK: lambda d: m.CommandAck(d["command"], d["result"]),
    MSG_TIMESYNC: lambda d: m.Timesync(d["tc1"], d["ts1"]),
    MSG_SYS_STATUS: _sys_status_from,
    MSG_ATTITUDE: lambda d: m.Attitude(d["time_boot_ms"], *[d[k] for k in _ATT]),
    MSG_LOCAL_POSITION_NED: lambda d: m.LocalPositionNed(d["time_boot_ms"], *[d[k] for k in _LPN]),
}


def _flatten(spec: MsgSpec, fields: dict) -> list:
    args = []
    for name, n in zip(spec.names, spec.array_lengths, strict=True):
        value = fields.get(name)
        if n:
            if value is None:
                value = (0,) * n
            elif len(value) != n:
                raise InputError(f"{spec.name}.{name} needs {n} values, got {len(value)}")
            args.extend(value)
        else:
            args.append(0 if value is None else value)
    return args


def _unflatten(spec: MsgSpec, values: tuple) -> dict:
    out = {}
    i = 0
    for name, n in zip(spec.names, spec.array_lengths, strict=True):
        if n:
            out[name] = values[i:i + n]
            i += n
        else:
            out[name] = values[i]
            i += 1
    return out


# --- signing --------------------------------------------------------------------------------
SIGNING_EPOCH_S = 1420070400  # 2015-01-01 00:00:00 UTC


def load_key(path: str | Path) -> bytes:
    """A 32-byte signing key from a file: 32 raw bytes or 64 hex digits (whitespace ignored)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read signing key {p}: {exc.strerror or exc}") from None
    if len(data) == 32:
        return data
    text = data.decode("ascii", "replace").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise InputError(f"signing key {p} must hold 32 bytes or 64 hex digits")


class Signing:
    """MAVLink 2 message signing state: the key, our link id and the replay guard.

    ``state``: a :class:`ReplayFloor` (a file) that keeps the replay guard over a restart: no
    frame whose timestamp is not newer than the newest one this key ever had accepted is
    accepted after a restart (the MAVLink signing guide's "keep the last timestamp in
    persistent storage").  Without it the guard lives in memory, and after a restart a
    recording less than a minute old would be accepted."""

    def __init__(self, key: bytes, link_id: int = 0, sign_outgoing: bool = True,
                 accept_unsigned: bool = False, state: ReplayFloor | None = None):
        if len(key) != 32:
            raise InputError("a MAVLink 2 signing key has 32 bytes")
        self.key = bytes(key)
        self.link_id = link_id & 0xFF
        self.sign_outgoing = sign_outgoing
        self.accept_unsigned = accept_unsigned
        self._timestamp = 0
        self._last_seen: dict[tuple[int, int, int], int] = {}
        self.state = state
        # the floor of this run: every frame at or below it is a replay of an earlier run's
        self.boot_floor = 0 if state is None else state.floor
        self._timestamp = self.boot_floor
        self.unpersisted_refused = 0  # newer than the reservation, and no write allowed yet

    def next_timestamp(self) -> int:
        now = int((time.time() - SIGNING_EPOCH_S) * 100_000)
        self._timestamp = max(self._timestamp + 1, now)
        return self._timestamp

    def signature(self, frame_through_timestamp) -> bytes:
        return hashlib.sha256(self.key + bytes(frame_through_timestamp)).digest()[:6]

    def check(self, frame, sysid: int, compid: int, commit: bool = True) -> bool:
        """``frame``: the whole signed frame.  True if the signature is good and new.
        ``commit=False``: the same answer without moving the guard (the board's link asks
        whether a connection has earned the controller slot before the board parses it)."""
        sig_start = len(frame) - SIGNATURE_LEN
        if self.signature(frame[:sig_start + 7]) != bytes(frame[sig_start + 7:]):
            return False
        link_id = frame[sig_start]
        ts = int.from_bytes(frame[sig_start + 1:sig_start + 7], "little")
        if ts <= self.boot_floor:
            return False  # older than what an earlier run of this board accepted: a replay
        key = (sysid, compid, link_id)
        last = self._last_seen.get(key)
        if last is None:
            # a new stream: at most one minute behind our clock (a replayed old recording
            # is refused), as the MAVLink signing spec asks
            now = max(self._timestamp, int((time.time() - SIGNING_EPOCH_S) * 100_000))
            if ts + 6_000_000 < now:
                return False
        elif ts <= last:
            return False  # replayed or reordered
        if not commit:
            return True
        if self.state is not None and not self.state.cover(ts):
            self.unpersisted_refused += 1
            return False  # not on disk yet, and no write allowed now: refused, never unguarded
        # only a verified frame moves the guard (pymavlink moves it before verifying)
        self._last_seen[key] = ts
        self._timestamp = max(self._timestamp, ts)
        return True


class PeekSigning:
    """A :class:`Signing` that answers without moving its replay guard (for a parser that
    only looks: the board's link deciding whether a connection earned the slot)."""

    def __init__(self, signing: Signing):
        self._signing = signing
        self.accept_unsigned = signing.accept_unsigned

    def check(self, frame, sysid: int, compid: int) -> bool:
        return self._signing.check(frame, sysid, compid, commit=False)


# How far ahead of the newest accepted timestamp the replay floor is reserved on disk, and
# how often at most it is written: a controller's timestamps follow its clock (1 s a second),
# so the file is written about once a second, and after a crash the floor is at most this
# far ahead of the controller's clock (its frames are refused for at most that long).
REPLAY_LEAD_S = 1.0
REPLAY_MIN_WRITE_INTERVAL_S = 0.25


class ReplayFloor:
    """The signing replay guard on disk: one JSON file holding a timestamp (10 µs units since
    2015) that every frame accepted so far is at or below -- a reservation
    ``REPLAY_LEAD_S`` ahead of the newest accepted, written *before* a frame beyond the
    previous reservation is accepted, so a crash at any moment leaves a floor no accepted
    frame is above.  Writes are atomic (a temporary file, fsync, rename, fsync of the
    directory) and rate-limited (at most one per ``REPLAY_MIN_WRITE_INTERVAL_S``; a frame
    that would need a write sooner is refused, which a controller streaming on its own clock
    never meets).  One file per key (``replay-<8 hex of SHA-256(key)>.json``): another key
    is another guard."""

    def __init__(self, path, lead_s: float = REPLAY_LEAD_S,
                 min_interval_s: float = REPLAY_MIN_WRITE_INTERVAL_S, clock=time.monotonic):
        import json

        self.path = Path(path)
        self.lead = int(lead_s * 100_000)
        self.min_interval_s = min_interval_s
        self.clock = clock
        self.writes = 0
        self._last_write: float | None = None
        self.floor = 0
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            text = None
        except OSError as exc:
            raise InputError(f"cannot read the signing replay state {self.path}: "
                             f"{exc.strerror or exc}") from None
        if text is not None:
            try:
                data = json.loads(text)
                floor = int(data["floor"])
                if floor < 0:
                    raise ValueError
            except (ValueError, KeyError, TypeError):
                raise InputError(
                    f"the signing replay state {self.path} is damaged: without it a replayed "
                    "session could move the fins; check it (delete it only if you know no "
                    "recording of this key's frames exists)") from None
            self.floor = floor
        self.reserved = self.floor
        self._write(self.floor)  # the directory is writable now, not at the first frame
        self._last_write = None

    @staticmethod
    def for_key(directory, key: bytes) -> ReplayFloor:
        name = "replay-" + hashlib.sha256(bytes(key)).hexdigest()[:8] + ".json"
        d = Path(directory)
        try:
            d.mkdir(parents=True, exist_ok=True, mode=0o700)
        except OSError as exc:
            raise InputError(f"cannot create the state directory {d}: {exc.strerror or exc}") from None
        return ReplayFloor(d / name)

    def cover(self, ts: int) -> bool:
        """True if ``ts`` is at or below the reservation on disk (written now if needed and
        allowed); False: not covered, the frame must be refused."""
        if ts <= self.reserved:
            return True
        now = self.clock()
        if self._last_write is not None and now - self._last_write < self.min_interval_s:
            return False
        try:
            self._write(ts + self.lead)
        except InputError:
            return False  # a disk that cannot take it: refuse rather than accept unguarded
        return True

    def _write(self, value: int) -> None:
        import json

        tmp = self.path.with_name(self.path.name + ".tmp")
        data = json.dumps({"floor": int(value), "unit": "10 us since 2015-01-01 UTC",
                           "what": "squidctl board: no signed frame at or below this "
                                   "timestamp is accepted (replay guard)"}) + "\n"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.write(fd, data.encode())
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, self.path)
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError as exc:
            raise InputError(f"cannot write the signing replay state {self.path}: "
                             f"{exc.strerror or exc}") from None
        self.reserved = max(self.reserved, int(value))
        self._last_write = self.clock()
        self.writes += 1


def default_state_dir() -> Path:
    """Where ``board serve`` keeps its state without ``--state-dir``: systemd's
    ``$STATE_DIRECTORY`` (``StateDirectory=squidctl`` -> /var/lib/squidctl), else
    ``$XDG_STATE_HOME/squidctl``, else ``~/.local/state/squidctl``."""
    env = os.environ.get("STATE_DIRECTORY")
    if env:
        return Path(env.split(":")[0])
    xdg = os.environ.get("XDG_STATE_HOME")
    return Path(xdg) / "squidctl" if xdg else Path.home() / ".local" / "state" / "squidctl"


# --- encoder --------------------------------------------------------------------------------
class Encoder:
    """Dataclass -> MAVLink 2 frame bytes, with our sequence number and ids."""

    def __init__(self, system_id: int = 255, component_id: int = 190, target_system: int = 1,
                 target_component: int = 1, signing: Signing | None = None):
        self.system_id = system_id
        self.component_id = component_id
        self.target_system = target_system
        self.target_component = target_component
        self.signing = signing
        self.seq = 0
        self._specs = specs()
        self._header = struct.Struct("<BBBBBBBHB")

    def encode(self, msg) -> bytes:
        fast = _FAST_ENCODE.get(type(msg))
        if fast is not None:
            if msg.problem() is not None:
                raise InputError(msg.problem())
            try:
                return self.frame(MSG_FIN_WAVE, fast(msg, self.target_system, self.target_component))
            except struct.error as exc:
                raise InputError(f"SQUID_FIN_WAVE: {exc}") from None
        try:
            msg_id, to_fields = _ENCODERS[type(msg)]
        except KeyError:
            raise InputError(f"no wire format for {type(msg).__name__}") from None
        problem = msg.problem()
        if problem is not None:
            raise InputError(f"{type(msg).__name__}: {problem}")
        spec = self._specs[msg_id]
        fields = to_fields(msg, self.target_system, self.target_component)
        try:
            payload = spec.packer.pack(*_flatten(spec, fields))
        except struct.error as exc:
            raise InputError(f"{spec.name}: value out of range for its wire type ({exc})") from None
        return self.frame(msg_id, payload)

    def frame(self, msg_id: int, payload: bytes) -> bytes:
        """Frame an already packed payload (trailing zeros are cut as MAVLink 2 requires)."""
        spec = self._specs[msg_id]
        payload = payload.rstrip(b"\0") or b"\0"  # MAVLink 2 keeps at least one byte
        signing = self.signing if (self.signing and self.signing.sign_outgoing) else None
        incompat = INCOMPAT_SIGNED if signing else 0
        header = self._header.pack(STX, len(payload), incompat, 0, self.seq, self.system_id,
                                   self.component_id, msg_id & 0xFFFF, msg_id >> 16)
        self.seq = (self.seq + 1) & 0xFF
        crc = _mcrf4xx(spec.crc_extra, _mcrf4xx(payload, _mcrf4xx(memoryview(header)[1:], 0xFFFF)))
        frame = header + payload + crc.to_bytes(2, "little")
        if signing:
            ts = signing.next_timestamp()
            frame += bytes([signing.link_id]) + ts.to_bytes(6, "little")
            frame += signing.signature(frame)
        return frame


# --- parser ---------------------------------------------------------------------------------
@dataclass(slots=True)
class Received:
    """A decoded frame: the message and who sent it."""

    msg: object
    msg_id: int
    sysid: int
    compid: int
    seq: int
    signed: bool
    target_system: int = 0      # 0: broadcast, or a message with no target


@dataclass
class ParserStats:
    frames: int = 0            # accepted
    bad_crc: int = 0
    unknown_id: int = 0
    bad_header: int = 0        # unknown incompat flags, impossible length
    bad_signature: int = 0
    unsigned_rejected: int = 0
    invalid: int = 0           # CRC good, values impossible (message.problem())
    not_for_us: int = 0        # addressed to another system
    bytes_skipped: int = 0     # bytes before a start marker or of a rejected frame start

    @property
    def rejected(self) -> int:
        return (self.bad_crc + self.unknown_id + self.bad_header + self.bad_signature
                + self.unsigned_rejected + self.invalid)


class Parser:
    """Bytes in, :class:`Received` out; keeps a partial frame between calls.

    Resynchronisation rule: a candidate frame that fails any check is dropped by moving one
    byte past its 0xFD and scanning for the next 0xFD, so the bytes after a corrupted start
    are examined again.  ``ids`` limits which messages are accepted (others are counted as
    unknown), the board accepts only the controller's set."""

    MAX_BUFFER = 1 << 16

    def __init__(self, signing: Signing | None = None, ids: set[int] | None = None,
                 system_id: int | None = None):
        all_specs = specs()
        # with system_id set, a frame whose target_system is neither 0 nor ours is skipped
        self.system_id = system_id
        self._specs = all_specs if ids is None else {i: all_specs[i] for i in ids}
        self.signing = signing
        self.stats = ParserStats()
        self._buf = bytearray()

    def reset(self) -> None:
        self._buf.clear()

    def feed(self, data) -> list[Received]:
        buf = self._buf
        buf += data
        out: list[Received] = []
        n = len(buf)
        pos = 0
        stats = self.stats
        specs_ = self._specs
        signing = self.signing
        crc16 = _mcrf4xx
        find = buf.find
        view = memoryview(buf)  # CRC and unpack without copying; released before resizing
        try:
            while True:
                i = find(STX, pos)
                if i < 0:
                    stats.bytes_skipped += n - pos
                    pos = n
                    break
                if i != pos:
                    stats.bytes_skipped += i - pos
                    pos = i
                if n - i < HEADER_LEN + 2:
                    break  # wait for the rest of the header
                plen = buf[i + 1]
                incompat = buf[i + 2]
                if incompat & ~INCOMPAT_SIGNED or plen == 0:
                    stats.bad_header += 1
                    stats.bytes_skipped += 1
                    pos = i + 1
                    continue
                msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
                spec = specs_.get(msg_id)
                if spec is None:
                    stats.unknown_id += 1
                    stats.bytes_skipped += 1
                    pos = i + 1
                    continue
                if plen > spec.length:
                    stats.bad_header += 1
                    stats.bytes_skipped += 1
                    pos = i + 1
                    continue
                total = HEADER_LEN + plen + 2 + (SIGNATURE_LEN if incompat else 0)
                if n - i < total:
                    # Wait for the rest -- unless a complete, valid frame starts inside the
                    # claimed span: then this start (or its length byte) is corrupt, and
                    # waiting would hold good frames back for up to 280 bytes.
                    if self._valid_frame_within(buf, view, i + 1, n):
                        stats.bad_header += 1
                        stats.bytes_skipped += 1
                        pos = i + 1
                        continue
                    break
                end = i + HEADER_LEN + plen
                if crc16(spec.crc_extra, crc16(view[i + 1:end], 0xFFFF)) != buf[end] | (buf[end + 1] << 8):
                    stats.bad_crc += 1
                    stats.bytes_skipped += 1
                    pos = i + 1
                    continue
                sysid = buf[i + 5]
                compid = buf[i + 6]
                if incompat:
                    if signing is not None and not signing.check(view[i:i + total], sysid, compid):
                        stats.bad_signature += 1
                        stats.bytes_skipped += 1
                        pos = i + 1
                        continue
                    # no key: accept a signed frame, as MAVLink lets an unsigning receiver
                elif signing is not None and not signing.accept_unsigned:
                    stats.unsigned_rejected += 1
                    pos = i + total
                    continue
                if plen == spec.length:
                    values = spec.packer.unpack_from(view, i + HEADER_LEN)
                else:  # MAVLink 2 cut the trailing zeros: put them back
                    values = spec.packer.unpack(bytes(view[i + HEADER_LEN:end]) + bytes(spec.length - plen))
                pos = i + total
                tsys = values[spec.target_index] if spec.target_index >= 0 else 0
                if self.system_id is not None and tsys and tsys != self.system_id:
                    stats.not_for_us += 1
                    continue
                msg = self._decode(spec, values)
                if msg is None:
                    stats.invalid += 1
                    continue
                stats.frames += 1
                out.append(Received(msg, msg_id, sysid, compid, buf[i + 4], bool(incompat), tsys))
        finally:
            view.release()
        if pos:
            del buf[:pos]
        if len(buf) > self.MAX_BUFFER:  # cannot happen with frames <= 280 bytes; a guard
            del buf[:-512]
        return out

    def _valid_frame_within(self, buf, view, start: int, n: int) -> bool:
        j = buf.find(STX, start)
        while 0 <= j and n - j >= HEADER_LEN + 3:
            plen = buf[j + 1]
            spec = self._specs.get(buf[j + 7] | (buf[j + 8] << 8) | (buf[j + 9] << 16))
            end = j + HEADER_LEN + plen
            if (spec is not None and 0 < plen <= spec.length and not buf[j + 2] & ~INCOMPAT_SIGNED
                    and end + 2 <= n
                    and _mcrf4xx(spec.crc_extra, _mcrf4xx(view[j + 1:end], 0xFFFF))
                    == buf[end] | (buf[end + 1] << 8)):
                return True
            j = buf.find(STX, j + 1)
        return False

    @staticmethod
    def _decode(spec: MsgSpec, values: tuple):
        try:
            fast = _FAST_DECODE.get(spec.msg_id)
            if fast is not None:
                msg = fast(values)
            else:
                fields = _unflatten(spec, values)
                decode = _DECODERS.get(spec.msg_id)
                msg = decode(fields) if decode else m.RawMessage(spec.msg_id, spec.name, fields)
        except (ValueError, KeyError, TypeError, IndexError, struct.error):
            return None  # counted as invalid by the caller; never an exception on the link
        return None if msg.problem() is not None else msg


# --- link quality from sequence numbers -----------------------------------------------------
@dataclass
class SequenceTracker:
    """Frames lost, counted from gaps in one sender's 8-bit sequence numbers."""

    received: int = 0
    lost: int = 0
    _last: dict = field(default_factory=dict)

    def update(self, sysid: int, compid: int, seq: int) -> None:
        key = (sysid, compid)
        last = self._last.get(key)
        if last is not None:
            gap = (seq - last - 1) & 0xFF
            if gap < 128:  # a larger "gap" is a duplicate or a reordering, not a loss
                self.lost += gap
        self._last[key] = seq
        self.received += 1

    @property
    def loss_fraction(self) -> float:
        total = self.received + self.lost
        return self.lost / total if total else 0.0


# --- convenience ----------------------------------------------------------------------------
def encode(msg, **kw) -> bytes:
    """One frame for ``msg`` from a fresh :class:`Encoder` (tests, tools)."""
    return Encoder(**kw).encode(msg)


def decode(data) -> list:
    """Every message in ``data`` (a fresh :class:`Parser`)."""
    return [r.msg for r in Parser().feed(data)]


# The controller's messages: what a board accepts.
CONTROLLER_IDS = frozenset({MSG_HEARTBEAT, MSG_COMMAND_LONG, MSG_TIMESYNC, MSG_FIN_WAVE,
                            MSG_RAY_SETPOINTS, MSG_CAUDAL, MSG_TRIM, MSG_ALL_STOP, MSG_SIM_STEP})
