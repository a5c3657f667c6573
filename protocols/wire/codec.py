"""The wire codec: :mod:`protocols.wire.messages` dataclasses <-> MAVLink 2 frames.  No I/O.

Framing is MAVLink 2 (docs/protocol.md, "Frame"): ``0xFD, len, incompat, compat, seq, sysid,
compid, msgid[3], payload[len], crc[2], (signature[13])``, CRC-16/MCRF4XX over everything after
the start marker plus the message's CRC_EXTRA byte, trailing zero bytes of the payload cut.
Message layouts (field order, lengths, CRC_EXTRA) come from the Python pymavlink's mavgen
generates from ``protocols/wire/squid.xml`` (:mod:`protocols.wire.dialect`); which
dataclass is which message comes from :data:`protocols.wire.messages.BOUND` (``@wire``).  The
encoder and decoder tables, the ``MSG_*`` ids and :data:`CONTROLLER_IDS` are built from those
two at first use -- no message is named in this module -- and a message of squid.xml that no
dataclass is bound to is an error then.  Messages without a dataclass (common.xml's sensor
frames, a COMMAND_LONG other than arm/disarm) are :class:`protocols.wire.messages.RawMessage`
both ways (:func:`raw`).  This module does its own framing so that it can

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
import operator
import os
import struct
import time
from dataclasses import dataclass, field, replace
from dataclasses import fields as dataclass_fields
from pathlib import Path

from protocols.wire import dialect
from protocols.wire import messages as m
from sim.core.errors import InputError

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


# --- the message tables, derived ------------------------------------------------------------
# Nothing below names a message: the ids, layouts and CRC_EXTRA are the dialect XML's (the
# generated module), and which dataclass is which message is messages.BOUND's (@wire).
UINT16_MAX = m.UINT16_MAX
UINT32_MAX = m.UINT32_MAX
MAV_CMD_COMPONENT_ARM_DISARM = m.MAV_CMD_COMPONENT_ARM_DISARM


@dataclass(frozen=True)
class MsgSpec:
    """One message's wire layout, taken from the mavgen-generated class, and its decoder."""

    msg_id: int
    name: str
    length: int               # full (untruncated) payload length
    crc_extra: bytes          # one byte
    packer: struct.Struct
    names: tuple[str, ...]    # wire order
    array_lengths: tuple[int, ...]
    cls: type                 # the generated pymavlink class
    target_index: int = -1    # index of target_system in the unpacked values, -1 none
    bound: type | None = None  # the messages dataclass bound to it (@wire), None: RawMessage
    decode: object = None     # unpacked values -> message (the bound dataclass or RawMessage)


_SPECS: dict[int, MsgSpec] | None = None
_BY_NAME: dict[str, MsgSpec] = {}
# dataclass -> (msg id, pack(msg, target_system, target_component) -> payload, message name)
_ENCODERS: dict[type, tuple] = {}


def specs() -> dict[int, MsgSpec]:
    """Every message of the dialect (ours and common.xml's), by id."""
    global _SPECS
    if _SPECS is None:

        mod = dialect.load()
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
        out = _bind(out)
        _BY_NAME.update({s.name: s for s in out.values()})
        _SPECS = out
    return _SPECS


def _bind(all_specs: dict[int, MsgSpec]) -> dict[int, MsgSpec]:
    """The encoder table and each spec's decoder, from messages.BOUND.  A message of our own
    XML with no dataclass bound is an error here (the first use of the codec), never a frame
    that silently decodes raw."""

    by_name = {s.name: s for s in all_specs.values()}
    unknown = sorted(set(m.BOUND.values()) - set(by_name))
    if unknown:
        raise RuntimeError(f"messages.py binds {', '.join(unknown)}, which the dialect XML lacks")
    unbound = sorted(set(dialect.own_message_names()) - set(m.BOUND.values()))
    if unbound:
        raise RuntimeError(f"squid.xml declares {', '.join(unbound)} with no dataclass bound "
                           "to it in protocols/wire/messages.py (@wire)")
    out = {}
    for msg_id, spec in all_specs.items():
        out[msg_id] = replace(spec, decode=_raw_decoder(spec))
    for cls, name in m.BOUND.items():
        spec = by_name[name]
        spec = out[spec.msg_id] = replace(spec, bound=cls, decode=_decoder(spec, cls))
        _ENCODERS[cls] = (spec.msg_id, _packer(spec, cls), spec.name)
    return out


def _scalar_layout(spec: MsgSpec, cls) -> bool:
    """Whether ``cls`` maps attribute by attribute onto scalar wire fields (``fields=``):
    then it packs and unpacks without the field dict."""
    if cls.WIRE_FIELDS is None:
        return False
    lengths = dict(zip(spec.names, spec.array_lengths, strict=True))
    return all(w in lengths and lengths[w] == 0 for w in cls.WIRE_FIELDS)


def _packer(spec: MsgSpec, cls):
    """pack(msg, target_system, target_component) -> payload for a bound dataclass."""
    pack = spec.packer.pack
    if not _scalar_layout(spec, cls):
        def pack_fields(msg, ts, tc):
            return pack(*_flatten(spec, msg.to_fields(ts, tc)))
        return pack_fields
    # one attribute per wire field: pack straight from the attributes (the fin wave is the
    # frame sent 20 times a second), the same values _flatten would give
    attrs = [f.name for f in dataclass_fields(cls)]
    attr_of = dict(zip(cls.WIRE_FIELDS, attrs, strict=True))
    wire_attrs = [attr_of[n] for n in spec.names if n in attr_of]  # attributes in wire order
    get = (operator.attrgetter(*wire_attrs) if len(wire_attrs) > 1
           else (lambda msg, a=wire_attrs[0]: (getattr(msg, a),)))
    targets = ["target_system", "target_component"] if cls.WIRE_TARGETS else []
    rest = list(spec.names[len(wire_attrs):])
    if [n for n in spec.names if n in attr_of] == list(spec.names[:len(wire_attrs)]):
        if not rest:
            def pack_attrs(msg, ts, tc):
                return pack(*get(msg))
            return pack_attrs
        if rest == targets:  # the fin wave's and the sim step's layout: targets last
            def pack_then_targets(msg, ts, tc):
                return pack(*get(msg), ts, tc)
            return pack_then_targets
    k = len(wire_attrs)
    slots, i = [], 0
    for n in spec.names:  # each wire value's index in (*attribute values, ts, tc, 0)
        if n in attr_of:
            slots.append(i)
            i += 1
        elif n in targets:
            slots.append(k + targets.index(n))
        else:
            slots.append(k + 2)  # a wire field the dataclass does not carry: zero
    pick = operator.itemgetter(*slots)

    def pack_picked(msg, ts, tc):
        return pack(*pick((*get(msg), ts, tc, 0)))
    return pack_picked


def _decoder(spec: MsgSpec, cls):
    if _scalar_layout(spec, cls):
        # one unpacked value per field, unless an array field elsewhere in the layout
        # spreads over several (then the field dict below)
        index = {n: i for i, n in enumerate(spec.names)}
        if not any(spec.array_lengths):
            where = [index[w] for w in cls.WIRE_FIELDS]
            if len(where) > 1:
                pick = operator.itemgetter(*where)

                def decode_scalars(values):
                    return cls(*pick(values))
            else:
                def decode_scalars(values, i=where[0]):
                    return cls(values[i])
            return decode_scalars
    raw = _raw_decoder(spec)
    from_fields = cls.from_fields

    def decode_fields(values):
        fields = _unflatten(spec, values)
        msg = from_fields(fields)
        return raw(values) if msg is None else msg
    return decode_fields


def _raw_decoder(spec: MsgSpec):
    def decode_raw(values):
        return m.RawMessage(spec.msg_id, spec.name, _unflatten(spec, values))
    return decode_raw


def message_id(name: str) -> int:
    """The id of the dialect message ``name`` (``"SQUID_FIN_WAVE"``, ``"HEARTBEAT"``)."""
    specs()
    try:
        return _BY_NAME[name].msg_id
    except KeyError:
        raise KeyError(f"no message {name} in the dialect") from None


def id_of(cls: type) -> int:
    """The wire id of a bound dataclass (``id_of(messages.FinWaveSet)`` = 42100)."""
    return message_id(m.BOUND[cls])


def raw(msg_id: int, fields: dict) -> m.RawMessage:
    """A :class:`messages.RawMessage` of the dialect message ``msg_id`` (a common.xml message
    no dataclass is bound to: the sensors' SCALED_PRESSURE, BATTERY_STATUS, ...), which
    :meth:`Encoder.encode` packs with the generated layout."""
    return m.RawMessage(msg_id, specs()[msg_id].name, fields)


def __getattr__(name: str):
    """The dialect's ids and constants, looked up in the XML on first use (so importing the
    codec never runs mavgen): ``MSG_X`` is message SQUID_X of squid.xml or X of common.xml,
    ``MAV_*`` common.xml's enum values, ``CONTROLLER_IDS`` the ids of every message bound
    with ``to_board=True`` (what a board accepts)."""
    if name == "CONTROLLER_IDS":
        value = frozenset(id_of(cls) for cls in m.BOUND if cls.TO_BOARD)
    elif name.startswith("MSG_"):
        specs()
        spec = _BY_NAME.get("SQUID_" + name[4:]) or _BY_NAME.get(name[4:])
        if spec is None:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}: the dialect "
                                 f"has no SQUID_{name[4:]} or {name[4:]}")
        value = spec.msg_id
    elif name.startswith("MAV_"):

        try:
            value = getattr(dialect.load(), name)
        except AttributeError:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # looked up once
    return value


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
        try:
            msg_id, pack, name = _ENCODERS[type(msg)]
        except KeyError:
            if type(msg) is m.RawMessage:
                return self._encode_raw(msg)
            raise InputError(f"no wire format for {type(msg).__name__}") from None
        problem = msg.problem()
        if problem is not None:
            raise InputError(f"{type(msg).__name__}: {problem}")
        try:
            payload = pack(msg, self.target_system, self.target_component)
        except struct.error as exc:
            raise InputError(f"{name}: value out of range for its wire type ({exc})") from None
        return self.frame(msg_id, payload)

    def _encode_raw(self, msg: m.RawMessage) -> bytes:
        """A message no dataclass is bound to, by its XML field names (missing ones zero)."""
        spec = self._specs.get(msg.msg_id)
        if spec is None:
            raise InputError(f"no message {msg.msg_id} in the dialect")
        try:
            payload = spec.packer.pack(*_flatten(spec, msg.fields))
        except struct.error as exc:
            raise InputError(f"{spec.name}: value out of range for its wire type ({exc})") from None
        return self.frame(msg.msg_id, payload)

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
            msg = spec.decode(values)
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


class FrameSplitter:
    """A MAVLink 2 byte stream in the chunks a link reads -> its whole frames, for a log of a
    link whose frames are decoded elsewhere (``protocols.client.vehicle.BoardVehicle``'s reader).
    A frame is kept only when its CRC checks against the dialect, so
    line noise never reaches the log as a frame; bytes between frames are dropped."""

    def __init__(self):
        self._specs = specs()
        self._buf = bytearray()

    def feed(self, data) -> list[bytes]:
        buf = self._buf
        buf += data
        out: list[bytes] = []
        pos = 0
        while True:
            i = buf.find(STX, pos)
            if i < 0:
                pos = len(buf)
                break
            if len(buf) - i < HEADER_LEN + 2:
                pos = i
                break
            plen, incompat = buf[i + 1], buf[i + 2]
            spec = self._specs.get(buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16))
            total = HEADER_LEN + plen + 2 + (SIGNATURE_LEN if incompat & INCOMPAT_SIGNED else 0)
            if spec is None or plen == 0 or plen > spec.length or incompat & ~INCOMPAT_SIGNED:
                pos = i + 1
                continue
            if len(buf) - i < total:
                pos = i
                break
            end = i + HEADER_LEN + plen
            crc = _mcrf4xx(spec.crc_extra, _mcrf4xx(bytes(buf[i + 1:end]), 0xFFFF))
            if crc != buf[end] | (buf[end + 1] << 8):
                pos = i + 1
                continue
            out.append(bytes(buf[i:i + total]))
            pos = i + total
        del buf[:pos]
        if len(buf) > 1 << 16:
            del buf[:-512]
        return out
