"""A MAVLink telemetry log (``.tlog``) as pymavlink's mavutil and MAVProxy write it: every
frame prefixed by its time, 8 bytes big-endian, microseconds since 1970 (``mavutil``'s
``mavlogfile`` reads exactly this; MAVExplorer, ``mavlogdump.py`` and UAV Log Viewer open it).

Written as the project writes every result file: to ``PATH.partial``, flushed every second,
renamed to ``PATH`` when the run ends (an interrupted run leaves the ``.partial``); a path that
is not a regular file (``/dev/null``, a FIFO) is written through.  A tlog has no end line of its
own, so only the rename says it is complete.

:func:`read_tlog` reads a tlog of ``mavlink serve`` back as a ``sim.ident.flightlog.FlightLog`` for
``squidctl sim identify`` (docs/identify.md, "Telemetry logs").
"""

from __future__ import annotations

import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path

from protocols.ground.gcs_core import Failsafes
from protocols.wire import codec
from protocols.wire.dialect import load
from protocols.wire.frames import ned_to_sim
from protocols.wire.messages import FinWaveSet
from sim.core.errors import InputError
from sim.ident.flightlog import FlightLog
from sim.model import sixdof
from sim.model.envelope import envelope_for

MAV_MODE_FLAG_SAFETY_ARMED = 128
ARDUSUB_MANUAL = 19  # the custom mode a direct fin command is flown in
MAV_CMD_COMPONENT_ARM_DISARM = 400


class TlogWriter:
    def __init__(self, path: str | Path, flush_s: float = 1.0, clock=time.time):
        self.path = Path(path)
        self.through = self.path.exists() and not self.path.is_file()
        self.partial = self.path if self.through else self.path.with_name(self.path.name + ".partial")
        try:
            self._file = open(self.partial, "wb")
        except OSError as exc:
            raise InputError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._clock = clock
        self._flush_s = flush_s
        self._last_flush = time.monotonic()
        self.frames = 0

    def write(self, frame: bytes) -> None:
        """One frame as sent or received, stamped now."""
        if self._file is None:
            return
        self._file.write(struct.pack(">Q", int(self._clock() * 1e6)) + bytes(frame))
        self.frames += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_s:
            self._file.flush()
            self._last_flush = now

    def close(self) -> None:
        """End the log: flushed, closed and renamed to its name."""
        if self._file is None:
            return
        self._file.close()
        self._file = None
        if not self.through:
            os.replace(self.partial, self.path)


def tlog_records(path: str | Path):
    """The (time s since 1970, frame bytes) records of a tlog; a record cut off at the end (a
    ``.partial`` of a run still going) is left out.  InputError: not a tlog."""

    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    pos, out = 0, []
    while pos + 8 + 8 <= len(data):  # a stamp and the shortest frame's header
        start = data[pos + 8]
        if start == codec.STX:  # MAVLink 2: header, payload, CRC, signature if flagged
            size = (codec.HEADER_LEN + data[pos + 9] + 2
                    + (codec.SIGNATURE_LEN if data[pos + 10] & codec.INCOMPAT_SIGNED else 0))
        elif start == 0xFE:  # MAVLink 1 (a ground station may still send it)
            size = 6 + data[pos + 9] + 2
        else:
            raise InputError(f"{path}: not a MAVLink telemetry log (no frame at byte {pos + 8}; "
                             "a tlog is an 8-byte time before each frame, as `mavlink serve "
                             "--tlog` writes)")
        if pos + 8 + size > len(data):
            break
        stamp = struct.unpack(">Q", data[pos:pos + 8])[0] / 1e6
        out.append((stamp, data[pos + 8:pos + 8 + size]))
        pos += 8 + size
    return out


def read_tlog(path: str | Path, params, sample_s: float | None = None):
    """A tlog of ``mavlink serve`` as a flight log for ``sim identify``, its time from 0 at the
    first row (:func:`read_tlog_on_vehicle_clock` says what it takes)."""
    return read_tlog_on_vehicle_clock(path, params, sample_s)[1]


def read_tlog_on_vehicle_clock(path: str | Path, params, sample_s: float | None = None):
    """(the first row's time on the vehicle's clock [s], the log): a tlog of ``mavlink serve`` (``--tlog FILE``) -> a ``sim.ident.flightlog.FlightLog`` on a
    uniform grid of the vehicle's clock, for ``sim identify``.

    * **The vehicle** is the system that sends ATTITUDE.  Its clock is ATTITUDE's and
      LOCAL_POSITION_NED's ``time_boot_ms`` (the board's clock, the one ``board emulate
      --truth`` writes); a frame the GCS sent has only the log's own stamp (the bridge's wall
      clock), mapped onto the vehicle's by a straight-line fit of the two over the vehicle's
      ATTITUDE frames (each stamped as it was sent).
    * **Pose**: X, Y, Z from LOCAL_POSITION_NED, φ, θ, ψ from ATTITUDE, both turned into the
      model's z-up frames by ``protocols.wire.frames.ned_to_sim`` (the bridge's own conversion),
      angles unwrapped, and interpolated linearly onto the grid -- one row per
      LOCAL_POSITION_NED interval (``sample_s`` to choose another).  Both are the bridge's
      *estimate* (``sim.model.estimation``, measurement-driven but with the model as its process
      model), the pose a ground station is shown.  Their velocities (LOCAL_POSITION_NED's
      vx..vz, ATTITUDE's rates) are **not** taken: they are the estimator's model-aided
      states, and ``sim identify`` treats logged velocities as exact; the fit smooths the
      pose instead, as for a positions-only CSV.
    * **Fin commands**: our SQUID_FIN_WAVE, sent by the GCS to the vehicle (the bridge flies it
      as a direct fin command, ``GcsBridge._gcs_fin_wave``).  A row's command is the one in
      force at the middle of its interval (the interval ending at the row, as every flight
      log), replaying the bridge's rules: in force from its arrival while the vehicle is
      armed and in MANUAL, for FS_PILOT_TIMEOUT (the PARAM_VALUE in the log, else the
      default) unless a newer wave comes, ended by pilot sticks (MANUAL_CONTROL,
      RC_CHANNELS_OVERRIDE); a wave outside the vehicle's envelope (``params``) was
      ignored; otherwise flat fins.  Arming comes from the vehicle's HEARTBEAT (1 Hz) and,
      to the frame, from the accepted COMMAND_ACK of an arm or disarm.  The command sent
      wins over anything derived from the applied wave, because the log holds no applied
      wave a fit could use: SERVO_OUTPUT_RAW is the 34 rays' angles at 2 Hz, which gives a
      fin's frequency only modulo 2 Hz (faster than the plans' waves change sign), so it is
      not read.  The caudal fin is 0 (the bridge takes no caudal command from a GCS), BG the
      set's.
    * **Rows** from 1 s before the first command in force to the first disarm after it (or the
      log's end): disarmed, the bridge's estimator takes the vehicle to rest at the surface.

    InputError (one line) for a file that is not a tlog, one without ATTITUDE or
    LOCAL_POSITION_NED (the bridge sends the position only with a position source), one
    without fin commands, or with a gap in the pose."""

    frames = _VehicleFrames.read(path)
    board_time = _clock_map(frames.att)
    timeline, disarms = _command_timeline(frames, board_time, params, path)
    time_s, pose = _pose_on_grid(frames, timeline, disarms, sample_s, path)
    commands = _commands_on(time_s, timeline, params)
    return float(time_s[0]), FlightLog(str(path), time_s - time_s[0], pose, commands, None)


@dataclass
class _VehicleFrames:
    """What the tlog says of the vehicle (the system that sends ATTITUDE): its ATTITUDE
    (log stamp, vehicle time, roll, pitch, yaw) and LOCAL_POSITION_NED (vehicle time, x, y, z)
    frames, the GCS's SQUID_FIN_WAVE (log stamp, wave), and the events that decide which wave
    is in force (log stamp, 'state' | 'arm' | 'wave' | 'sticks', value), with the pilot
    timeout the log last set."""

    vehicle: int
    att: list
    pos: list
    waves: list
    events: list
    ttl: float

    @classmethod
    def read(cls, path) -> _VehicleFrames:
        mav = load().MAVLink(None)
        decoded = []
        for stamp, frame in tlog_records(path):
            try:
                decoded.append((stamp, mav.decode(bytearray(frame))))
            except Exception:  # a message of another dialect (ardupilotmega's EKF_STATUS_REPORT)
                continue
        if not decoded:
            raise InputError(f"{path}: no MAVLink frame in the log")
        senders: dict[int, int] = {}
        for _, msg in decoded:
            if msg.get_type() == "ATTITUDE":
                senders[msg.get_srcSystem()] = senders.get(msg.get_srcSystem(), 0) + 1
        if not senders:
            raise InputError(f"{path}: no ATTITUDE in the log: not a vehicle's telemetry (record "
                             "it with `mavlink serve --tlog FILE`)")
        vehicle = max(senders, key=senders.get)

        out = cls(vehicle, [], [], [], [], Failsafes().pilot_timeout_s)
        arm_request = None
        for stamp, msg in decoded:
            kind = msg.get_type()
            ours = msg.get_srcSystem() == vehicle
            if ours and kind == "ATTITUDE":
                out.att.append((stamp, msg.time_boot_ms / 1000.0, msg.roll, msg.pitch, msg.yaw))
            elif ours and kind == "LOCAL_POSITION_NED":
                out.pos.append((msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z))
            elif ours and kind == "HEARTBEAT" and msg.type != 6:  # 6: a GCS's
                out.events.append((stamp, "state", (
                    bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
                    msg.custom_mode == ARDUSUB_MANUAL)))
            elif ours and kind == "COMMAND_ACK" and msg.command == MAV_CMD_COMPONENT_ARM_DISARM:
                if msg.result == 0 and arm_request is not None:
                    out.events.append((stamp, "arm", arm_request))
            elif ours and kind == "PARAM_VALUE" and _param_id(msg.param_id) == "FS_PILOT_TIMEOUT":
                out.ttl = float(msg.param_value)
            elif not ours and getattr(msg, "target_system", None) == vehicle:
                if kind == "SQUID_FIN_WAVE":
                    out.waves.append((stamp, FinWaveSet(
                        msg.right_freq, msg.right_amplitude, msg.right_center,
                        msg.right_wave_number, msg.left_freq, msg.left_amplitude,
                        msg.left_center, msg.left_wave_number)))
                    out.events.append((stamp, "wave", len(out.waves) - 1))
                elif kind == "COMMAND_LONG" and msg.command == MAV_CMD_COMPONENT_ARM_DISARM:
                    arm_request = msg.param1 == 1.0
                elif kind == "RC_CHANNELS_OVERRIDE":
                    out.events.append((stamp, "sticks", None))
            elif not ours and kind == "MANUAL_CONTROL" and msg.target == vehicle:
                out.events.append((stamp, "sticks", None))
        if not out.pos:
            raise InputError(f"{path}: no LOCAL_POSITION_NED from vehicle {vehicle}: the bridge "
                             "sends it only with a position source -- record against a board "
                             "with one (the simulated board: enable [position] in its sensor "
                             "file, `board emulate --sensors sim:FILE`)")
        if not out.waves:
            raise InputError(f"{path}: no fin commands: no SQUID_FIN_WAVE was sent to vehicle "
                             f"{vehicle} (a stick-flown log, MANUAL_CONTROL, is not read: its "
                             "fins follow the bridge's stick mapping); fly the plan's commands "
                             "as SQUID_FIN_WAVE (docs/identify.md)")
        return out


def _clock_map(att):
    """The log's wall-clock stamps -> the vehicle's clock: a line (two clocks, a slow drift)
    fitted over the vehicle's ATTITUDE frames, refitted without the frames more than 3 σ off."""
    import numpy as np

    a = np.array([(row[0], row[1]) for row in att])
    wall0 = a[0, 0]
    slope, offset = np.polyfit(a[:, 0] - wall0, a[:, 1], 1)
    resid = a[:, 1] - (offset + slope * (a[:, 0] - wall0))
    keep = np.abs(resid) <= max(3.0 * float(np.std(resid)), 1e-3)
    slope, offset = np.polyfit(a[keep, 0] - wall0, a[keep, 1], 1)

    def board_time(stamp: float) -> float:
        return float(offset + slope * (stamp - wall0))

    return board_time


def _command_timeline(frames: _VehicleFrames, board_time, params, path):
    """The fin command in force from each event on, by the bridge's rules: [(vehicle time,
    the wave or None, held until)], and the vehicle times of the disarms."""
    import math

    envelope = envelope_for(params)
    armed = manual = False
    held = None
    timeline: list = []
    disarms: list[float] = []
    for stamp, kind, value in sorted(frames.events, key=lambda e: e[0]):
        t = board_time(stamp)
        if armed and ((kind == "state" and not value[0]) or (kind == "arm" and not value)):
            disarms.append(t)
        if kind == "state":
            was = armed
            armed, manual = value
            if armed != was:
                held = None
        elif kind == "arm":
            armed = bool(value)
            held = None
        elif kind == "sticks":
            held = None
        elif kind == "wave":
            wave = frames.waves[value][1]
            ok = armed and manual and wave.problem() is None and all(
                envelope.wave_problem(side, w.freq_hz, w.amplitude_deg, w.center_deg,
                                      w.wave_number) is None
                for side, w in (("right", wave.right), ("left", wave.left)))
            if ok:
                held = (t, wave)
        if not armed or not manual:
            held = None
        timeline.append((t, None if held is None else held[1],
                         math.inf if held is None else held[0] + frames.ttl))
    if not any(w is not None for _, w, _ in timeline):
        raise InputError(f"{path}: no fin command was in force: every SQUID_FIN_WAVE came while "
                         f"vehicle {frames.vehicle} was disarmed or not in MANUAL")
    return timeline, disarms


def _pose_on_grid(frames: _VehicleFrames, timeline, disarms, sample_s, path):
    """(the grid's times, the pose on it): the vehicle's positions and angles in the model's
    frames, interpolated onto one row per LOCAL_POSITION_NED interval (or ``sample_s``), from
    1 s before the first command in force to the first disarm after it."""
    import numpy as np

    p = np.array(frames.pos)
    order = np.argsort(p[:, 0], kind="stable")
    p = p[order]
    step = float(np.median(np.diff(p[:, 0]))) if sample_s is None else float(sample_s)
    if not step > 0:
        raise InputError(f"{path}: LOCAL_POSITION_NED has no time steps")
    if sample_s is None:
        step = round(step, 3)  # the bridge's interval (a whole number of loop ticks)
    att_t = np.array([row[1] for row in frames.att])
    gaps = np.diff(p[:, 0])
    first_wave = min(t for t, w, _ in timeline if w is not None)
    t0 = max(p[0, 0], att_t[0], first_wave - 1.0)  # from just before the first command
    t1 = min(p[-1, 0], att_t[-1])
    # to the first disarm after it: the bridge's estimator takes a disarmed vehicle to rest at
    # the surface (its pressure then calibrates the surface), so from then on its pose is not
    # the vehicle's (a board that coasts at depth after the disarm, the emulator, shows it)
    t1 = min([t1] + [t for t in disarms if t > first_wave])
    inside = (p[1:, 0] > t0) & (p[:-1, 0] < t1)
    if np.any(gaps[inside] > 3.0 * step):
        k = int(np.argmax(np.where(inside, gaps, 0.0)))
        raise InputError(f"{path}: the position stops for {gaps[k]:.2f} s at vehicle time "
                         f"{p[k, 0]:.1f} s (the position source was lost): cut the log there")
    time_s = np.arange(t0, t1 + 1e-9, step)
    if len(time_s) < 20:
        raise InputError(f"{path}: {len(time_s)} rows of pose is too short a log to identify "
                         "anything from")
    earth = np.array([ned_to_sim((0.0,) * 6, (x, y, z, 0.0, 0.0, 0.0))[:3]
                      for _, x, y, z in frames.pos])[order]
    angles = np.array([ned_to_sim((r, pt, y, 0.0, 0.0, 0.0), (0.0,) * 6)[3:6]
                       for _, _, r, pt, y in frames.att])
    att_order = np.argsort(att_t, kind="stable")
    angles = np.unwrap(angles[att_order], axis=0)
    pose = np.column_stack([np.interp(time_s, p[:, 0], earth[:, i]) for i in range(3)]
                           + [np.interp(time_s, att_t[att_order], angles[:, i]) for i in range(3)])
    return time_s, pose


def _commands_on(time_s, timeline, params):
    """Each row's command: the wave in force at the middle of the interval ending at the row
    (flat where none), in the kernels' layout (angles in rad, caudal 0, BG the set's)."""
    import math

    import numpy as np

    commands = np.zeros((len(time_s), sixdof.N_COMMAND))
    commands[:, sixdof.C_BG] = params.bg_m
    starts = np.array([t for t, _, _ in timeline])
    mids = np.concatenate([[time_s[0]], 0.5 * (time_s[1:] + time_s[:-1])])
    for k, mid in enumerate(mids):
        i = int(np.searchsorted(starts, mid, side="right")) - 1
        if i < 0:
            continue
        _, wave, until = timeline[i]
        if wave is None or mid > until:
            continue
        commands[k, sixdof.C_NR] = wave.right_freq_hz
        commands[k, sixdof.C_AMP_R] = math.radians(wave.right_amplitude_deg)
        commands[k, sixdof.C_CEN_R] = math.radians(wave.right_center_deg)
        commands[k, sixdof.C_NL] = wave.left_freq_hz
        commands[k, sixdof.C_AMP_L] = math.radians(wave.left_amplitude_deg)
        commands[k, sixdof.C_CEN_L] = math.radians(wave.left_center_deg)
    return commands


def _param_id(raw) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\0")
