"""The board core: what Model-4's servo board does with the controller's frames, with no
opinion about what moves (simulated servos and the 6-DOF model in ``board emulate``, a real
servo controller in ``board serve``) or what clock drives it.

Every control step (``dt``), as docs/protocol.md sec. 6 specifies for the board firmware:

1. decode the controller's frames (:class:`protocols.wire.codec.Parser`, controller ids only,
   signatures checked when keyed); a frame whose values break the command envelope is
   rejected whole (counted, never applied);
2. the watchdog (wall clock): armed and no valid fin command for ``command_timeout_s``
   -> SQUID_FAILSAFE_COMMAND_TIMEOUT; no controller HEARTBEAT for ``heartbeat_timeout_s`` ->
   SQUID_FAILSAFE_HEARTBEAT_TIMEOUT.  Both are derived from the bound -- every output neutral
   at most ``FLAT_BOUND_S`` (0.5 s) after the controller's last frame, from full deflection
   (:func:`failsafe_timeout_s`: 0.30 s at the emulator's 10 ms, 0.28 s at 50 Hz through a
   Maestro).  A failsafe latches and disarms: fins flat (N -> 0, every ray and caudal servo
   to 0°) until the controller re-arms and sends the next valid command; the ballast pistons
   hold their set-point.  Boot, disarm and all-stop are flat as well: **the board starts
   disarmed**;
3. the position signal generator: ray i of 17 per fin at
   θ_i = θc + Θ(s_i) sin(2π K s_i − 2π φ), φ the wave's phase in cycles, integrated as
   dφ/dt = N so that a change of N never jumps the rays (Eqs. 3.1, 3.2, 4.20 -- the envelope
   ``sim.model.kinematics.ray_amplitudes_deg`` gives; tested equal to ``sim.model.kinematics.ray_angles_deg``);
4. servo limits: every angle clipped to ±``servo_range_deg`` (caudal ±``caudal_range_deg``)
   and to the calibration's hard limits where a calibration is given, then slewed at most
   ``servo_rate_deg_s``·dt per step; both raise a fault bit;
5. the servo sink (``sink.write(angles_deg, pistons_ml)``) gets the 36 servo angles and the
   two ballast piston set-points.  A write that raises marks the servo driver unhealthy
   (:meth:`BoardCore.note_servo_update`) and disarms: it may have half-written an update.

SQUID_BOARD_STATUS also carries the board's failsafe inputs (:meth:`BoardCore.failsafe_inputs`,
from its sensors): ``supply_voltage`` from the battery monitor while its reading is fresh,
SQUID_FAULT_LEAK while the leak detector reads water, and SQUID_FAULT_SERVO_DRIVER whenever
the driver is not known to be healthy (a failed update since the last status, its last update
failed, or -- ``servo_stale_s``, a real driver -- none completed within the failsafe bound).
SQUID_BOARD_INFO's flag 64 says a servo calibration is loaded (``calibrated``).

Telemetry at ``telemetry_hz`` (10 Hz): SQUID_BOARD_STATUS, SQUID_RAY_ANGLES and whatever
:meth:`BoardCore.state_telemetry` adds (the emulator: ATTITUDE and LOCAL_POSITION_NED of its
model; a real board: what its sensors measure, nothing when it has none); HEARTBEAT
(MAV_TYPE_SUBMARINE), SYS_STATUS and SQUID_BOARD_INFO at 1 Hz.

The clock: ``clock`` (default ``time.monotonic``) stamps frames and runs the watchdog;
:meth:`serve` ticks at ``dt`` of it in one loop with the link (the emulator), and
:class:`protocols.board.runtime.BoardRuntime` ticks in a servo thread of its own so that the
network side never delays a servo write.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from protocols.links.transport import Link
from protocols.wire import codec
from protocols.wire import messages as m
from sim.core.errors import InputError
from sim.model.envelope import envelope_for
from sim.model.kinematics import ray_amplitudes_deg
from sim.model.params import load_preset

MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_TYPE_SUBMARINE = 12
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_EMERGENCY = 3, 4, 6
FLAT = m.FinWaveSet()
N_PISTONS = 2

# The failsafe bound: every output neutral at most FLAT_BOUND_S after the controller's last
# frame, from any pose (full deflection: the servo range, 90°) and at any control rate.  The
# watchdog's threshold is derived from it (:func:`failsafe_timeout_s`), not set beside it.
FLAT_BOUND_S = 0.5
FLAT_MARGIN_S = 0.05          # kept free for scheduling jitter (a late servo tick)
# the least threshold a board may run with: two periods of the slowest controller
# heartbeat the protocol allows (10 Hz); a control rate that leaves less is refused
MIN_FAILSAFE_TIMEOUT_S = 0.2
# the threshold of the emulator's default 10 ms step (kept for importers; derived below)
FAILSAFE_TIMEOUT_S = 0.3


def ticks_to_flat(dt: float, deflection_deg: float, rate_deg_s: float) -> int:
    """Control steps from ``deflection_deg`` to 0° slewing at most ``rate_deg_s``."""
    return max(1, math.ceil(deflection_deg / (rate_deg_s * dt) - 1e-9))


def failsafe_timeout_s(dt: float, servo_range_deg: float = 90.0, servo_rate_deg_s: float = 600.0,
                       write_s: float = 0.0, bound_s: float = FLAT_BOUND_S,
                       margin_s: float = FLAT_MARGIN_S) -> float:
    """The watchdog threshold T that keeps the failsafe bound from full deflection.

    The last frame arrives at t0; the watchdog is checked once a control step, so it trips at
    most ``dt`` after t0 + T, at a step that already drives the first slew step; the n-th step
    (n = :func:`ticks_to_flat` from ``servo_range_deg``) is neutral, and its write ends
    ``write_s`` (one update's bus time) later:  t_flat <= t0 + T + n*dt + write_s.  So
    T = bound - margin - n*dt - write_s.  At 50 Hz (600°/s: 12° a step, 8 steps, 0.16 s)
    through a Maestro (86 bytes at 115200 baud, 7.5 ms): T = 0.28 s; the emulator's 10 ms
    step: 0.30 s."""
    n = ticks_to_flat(dt, servo_range_deg, servo_rate_deg_s)
    return round(bound_s - margin_s - n * dt - write_s, 6)


def lowest_rate_hz(servo_range_deg: float = 90.0, servo_rate_deg_s: float = 600.0,
                   write_s: float = 0.0) -> int:
    """The lowest whole rate from which every faster whole rate up to 1000 Hz keeps the bound
    with at least :data:`MIN_FAILSAFE_TIMEOUT_S` of watchdog (the step count from full
    deflection jumps, so a few slower rates would pass again below it: refused alike, one
    range is what a person can be told).  Model-4 (90°, 600°/s): 8 Hz, through a Maestro 9 Hz."""
    for r in range(1000, 0, -1):
        if failsafe_timeout_s(1.0 / r, servo_range_deg, servo_rate_deg_s,
                              write_s) < MIN_FAILSAFE_TIMEOUT_S - 1e-9:
            return r + 1
    return 1


def check_failsafe_timeout(dt: float, servo_range_deg: float, servo_rate_deg_s: float,
                           write_s: float = 0.0, what: str = "--rate") -> float:
    """:func:`failsafe_timeout_s`, refused (InputError) when it leaves less than
    :data:`MIN_FAILSAFE_TIMEOUT_S`: the bound cannot be met at that control rate."""
    t = failsafe_timeout_s(dt, servo_range_deg, servo_rate_deg_s, write_s)
    lowest = lowest_rate_hz(servo_range_deg, servo_rate_deg_s, write_s)
    if t < MIN_FAILSAFE_TIMEOUT_S - 1e-9 or 1.0 / dt < lowest - 1e-9:

        raise InputError(
            f"{what} {1.0 / dt:g} Hz cannot keep the fins flat within {FLAT_BOUND_S:g} s of the "
            f"last frame: the slew from {servo_range_deg:g}° at {servo_rate_deg_s:g}°/s takes "
            f"{ticks_to_flat(dt, servo_range_deg, servo_rate_deg_s)} steps of {dt * 1e3:.0f} ms, "
            f"leaving a watchdog of {max(t, 0.0) * 1e3:.0f} ms (at least "
            f"{MIN_FAILSAFE_TIMEOUT_S * 1e3:.0f} ms)"
            + f"; use {what} {lowest} or more")
    return t


# The reply a board sends a second TCP controller while it serves one (docs/protocol.md
# sec. 1, "One controller at a time"), then it closes that connection.
BUSY_TEXT = m.BUSY_TEXT


def busy_frame(encoder: codec.Encoder, served_ms: int) -> bytes:
    """SQUID_BOARD_BUSY from ``encoder`` (signed when it signs), ``served_ms`` held to its
    uint32 field."""
    return encoder.encode(m.BoardBusy(max(0, min(int(served_ms), 0xFFFFFFFF)),
                                      m.BUSY_ANOTHER_CONTROLLER))


class NullSink:
    """A servo sink that drives nothing (the emulator's simulated servos are the core's own
    angle state)."""

    def write(self, angles_deg: np.ndarray, pistons_ml: np.ndarray) -> None:
        pass

    def close(self) -> None:
        pass


class BoardCore:
    """Model-4's board behaviour on a :class:`protocols.links.transport.Link`.

    ``angle_limits``: optional (low, high) arrays of 36 angles (deg) the calibration allows
    (``protocols.board.servos.calibration.Calibration.angle_limits``); the core clips to them as it
    clips to the servo range, so it never commands a servo beyond its hard stops.
    ``piston_limits``: (low, high) of the two ballast set-points (mL), likewise."""

    board_name = "board"

    def __init__(self, link: Link, params=None, dt: float = 0.01,
                 signing: codec.Signing | None = None, system_id: int = 1, component_id: int = 1,
                 command_timeout_s: float | None = None,
                 heartbeat_timeout_s: float | None = None, telemetry_hz: float = 10.0,
                 supply_voltage_v: float | None = 7.4, on_event=None, sink=None,
                 angle_limits=None, piston_limits=None, clock=time.monotonic,
                 write_s: float = 0.0, calibrated: bool = False):
        self.link = link
        self.clock = clock
        # on_event(name, **info): "armed", "disarmed", "failsafe", "fins_flat", "fins_moving",
        # "session", "busy" with a time.monotonic() stamp -- the CLI's --events log, the
        # failsafe tests' probe
        self.on_event = on_event
        self.sink = sink if sink is not None else NullSink()
        self._fins_flat = True
        self.errors = 0
        self.params = load_preset() if params is None else params

        self.envelope = envelope_for(self.params)
        self.dt = float(dt)
        # the watchdog's threshold from the failsafe bound, this step and the servos' slew
        # from full deflection (``write_s``: one update's bus time); None: derived
        self.failsafe_timeout_s = check_failsafe_timeout(
            self.dt, float(self.params.servo_range_deg), float(self.params.servo_rate_deg_s),
            write_s, what="a control rate of")
        self.command_timeout_s = (self.failsafe_timeout_s if command_timeout_s is None
                                  else command_timeout_s)
        self.heartbeat_timeout_s = (self.failsafe_timeout_s if heartbeat_timeout_s is None
                                    else heartbeat_timeout_s)
        self.telemetry_period_s = 1.0 / telemetry_hz
        # the supply a board without a battery monitor reports (the emulator: its model's
        # nominal pack; a real board: None, unknown)
        self.supply_voltage_v = supply_voltage_v
        # SQUID_BOARD_INFO flag 64: the servos run on a loaded calibration
        self.calibrated = bool(calibrated)
        # the servo driver's health (SQUID_FAULT_SERVO_DRIVER): when it last took an update,
        # whether its last update failed; ``servo_stale_s``: how long without a completed
        # update it is no longer known to be healthy (None: servos that cannot go stale, the
        # emulator's own angle state -- a real board sets it)
        self.servo_stale_s: float | None = None
        self._servo_ok_t: float | None = None
        self._servo_failed = False
        self.encoder = codec.Encoder(system_id, component_id, signing=signing)
        # the controller's messages only: those the dispatch below has a handler for
        self.parser = codec.Parser(signing=signing, ids=set(codec.CONTROLLER_IDS),
                                   system_id=system_id)
        self.rejected_by_board = 0  # well-formed frames the envelope refused (not the codec)
        self._handling = False      # inside handle(): link writes go to the outbox
        self._outbox: list[bytes] = []
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._session_t: float | None = None
        if hasattr(link, "set_session_hooks"):  # a TCP server: one controller at a time
            link.set_session_hooks(self._on_session, self._busy_frame, self._on_busy,
                                   self._on_session_end)
        if hasattr(link, "set_claim_rule"):  # the slot is earned by a frame we would accept
            link.set_claim_rule(signing, codec.CONTROLLER_IDS, system_id,
                                hint=self._signed_hint if signing is not None else None)
        self._note_valid = getattr(link, "note_valid", None)
        self._build_dispatch()

        n = int(self.params.rays_per_fin)
        self.n_rays = n
        self.n_servos = 2 * n + 2
        self._s = np.linspace(0.0, 1.0, n)  # s_i / fL (sim.model.kinematics.ray_stations)
        self._angles = np.zeros(self.n_servos)   # what the servos are at now, deg
        self._target = np.zeros(self.n_servos)
        self._scratch = np.empty(n)
        self._step = np.empty(self.n_servos)
        self._work = np.empty(self.n_servos)
        self._env_cache: dict[float, np.ndarray] = {}
        self._max_step_deg = float(self.params.servo_rate_deg_s) * self.dt
        self._hi = np.full(self.n_servos, float(self.params.servo_range_deg))
        self._hi[2 * n:] = float(self.params.caudal_range_deg)
        self._lo = -self._hi
        if angle_limits is not None:
            lo, hi = (np.asarray(a, dtype=float) for a in angle_limits)
            self._lo = np.maximum(self._lo, lo)
            self._hi = np.minimum(self._hi, hi)
            # a servo whose calibrated range does not contain 0° cannot be made flat: refuse
            if np.any(self._lo > 0.0) or np.any(self._hi < 0.0):

                bad = int(np.flatnonzero((self._lo > 0.0) | (self._hi < 0.0))[0])
                raise InputError(f"servo {bad}: its calibrated range does not contain 0° "
                                 "(the flat fin); fix the calibration's min/max")
        self._piston_lo = np.full(N_PISTONS, -1e4)
        self._piston_hi = np.full(N_PISTONS, 1e4)
        if piston_limits is not None:
            self._piston_lo = np.maximum(self._piston_lo, np.asarray(piston_limits[0], float))
            self._piston_hi = np.minimum(self._piston_hi, np.asarray(piston_limits[1], float))
        self.pistons_ml = np.zeros(N_PISTONS)
        self._mask = np.empty(self.n_servos, dtype=bool)
        self.boot_t = self.clock()
        self._reboot(self.boot_t)

    # --- state ----------------------------------------------------------------------------
    def _reboot(self, now: float, keep_clock: bool = False) -> None:
        self.armed = False
        self.failsafe = m.Failsafe.DISARMED
        self.wave = FLAT
        self.ray_setpoints: m.RaySetpoints | None = None
        self.caudal_deg = 0.0
        self.bg_m: float | None = None
        self.last_command_t: float | None = None
        self.last_heartbeat_t: float | None = None
        self.commands_received = 0
        self.commands_rejected_base = self.parser.stats.rejected + self.rejected_by_board
        self.faults = m.Fault(0)
        self.steps = 0
        self.boot_t = now
        self._phase = [0.0, 0.0]  # wave phase in cycles, right and left
        self._angles[:] = 0.0
        self.pistons_ml[:] = np.clip(0.0, self._piston_lo, self._piston_hi)
        self._applied = FLAT

    @property
    def caudal_deg(self) -> float:
        """The commanded caudal angle, Eq. 4.19's ``ang``: the mean of the two servos'."""
        upper, lower = self.caudal_servos_deg
        return 0.5 * (upper + lower)

    @caudal_deg.setter
    def caudal_deg(self, value: float) -> None:  # both servos at one angle (0: neutral)
        self.caudal_servos_deg = (float(value), float(value))

    @property
    def applied_wave(self) -> m.FinWaveSet:
        return self._applied

    @property
    def active(self) -> bool:
        return self.armed and self.failsafe is m.Failsafe.NONE

    def ray_angles_deg(self) -> np.ndarray:
        with self._lock:
            return self._angles.copy()

    def _time_boot_ms(self) -> int:
        return int(round(self.steps * self.dt * 1000.0)) & 0xFFFFFFFF

    # --- sessions (a TCP server link) -----------------------------------------------------
    def _on_session(self, number: int) -> None:
        """A new controller took the link: nothing of the last one's byte stream is parsed
        into the new one's (a half frame of the departed controller is dropped)."""
        with self._lock:
            self.parser.reset()
            self._session_t = time.monotonic()
        self._event("session", number=number)

    def _busy_frame(self) -> bytes:
        with self._lock:
            served = 0 if self._session_t is None else (time.monotonic() - self._session_t) * 1e3
            return busy_frame(self.encoder, int(served))

    def _on_busy(self) -> None:
        self._event("busy")

    def _signed_hint(self) -> bytes:
        """Our signed HEARTBEAT, for a connection whose frames fail our signing."""
        with self._lock:
            return self.encoder.encode(m.Heartbeat(MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_INVALID,
                                                   128 if self.armed else 0, 0, MAV_STATE_STANDBY))

    def _on_session_end(self, reason: str) -> None:
        self._event("session_end", reason=reason)

    # --- messages in ----------------------------------------------------------------------
    def _send(self, msg) -> None:
        self._emit(self.encoder.encode(msg))

    def _emit(self, data: bytes) -> None:
        """Bytes to the link -- never while holding the core's lock: what a frame's handling
        answers (ACKs, replies) waits in an outbox written after the lock is released, so a
        slow link cannot stall the servo thread waiting for the lock."""
        if self._handling:
            self._outbox.append(data)
        else:
            self.link.write(data)

    def _reject(self) -> None:
        """A frame that decoded but that the board refuses whole (its envelope)."""
        self.rejected_by_board += 1
        self.faults |= m.Fault.COMMAND_REJECTED

    # --- the dispatch: one handler per message the controller sends ------------------------
    # type -> method name, for every dataclass bound with to_board=True (and RawMessage: the
    # COMMAND_LONGs that are not ArmDisarm); a fin command (messages.COMMAND_TYPES) instead
    # names its envelope check and what applying it does, COMMANDS.  Checked below the class
    # against messages.BOUND: a controller message without a handler fails at import.
    HANDLERS = {
        m.Heartbeat: "_on_heartbeat",
        m.ArmDisarm: "_on_arm_disarm",
        m.AllStop: "_on_all_stop",
        m.Timesync: "_on_timesync",
        m.SimStep: "sim_step",
        m.RawMessage: "_on_command_long",
    }
    COMMANDS = {
        m.FinWaveSet: ("_fin_wave_problem", "_apply_fin_wave"),
        m.RaySetpoints: ("_ray_setpoints_problem", "_apply_ray_setpoints"),
        m.CaudalAngles: ("_caudal_problem", "_apply_caudal"),
        m.Trim: ("_trim_problem", "_apply_trim"),
    }

    def _build_dispatch(self) -> None:
        # bound methods, so that a subclass's override (the emulator's sim_step) is the one
        self._problems = {t: getattr(self, check) for t, (check, _) in self.COMMANDS.items()}
        self._dispatch = {t: getattr(self, name) for t, name in self.HANDLERS.items()}
        for t, (_, apply) in self.COMMANDS.items():
            self._dispatch[t] = self._command_handler(getattr(self, apply))

    def command_problem(self, msg) -> str | None:
        """Why the board refuses a decoded command frame whole: the vehicle's command envelope
        (:mod:`sim.model.envelope`, from the board's parameter set -- the same limits and words as
        the CLI's), beyond the codec's field checks (docs/protocol.md sec. 5); None: apply
        (and None for a message that is not a fin command)."""
        check = self._problems.get(type(msg))
        return None if check is None else check(msg)

    def _fin_wave_problem(self, msg: m.FinWaveSet) -> str | None:
        env = self.envelope
        return (env.wave_problem("right", msg.right_freq_hz, msg.right_amplitude_deg,
                                 msg.right_center_deg, msg.right_wave_number)
                or env.wave_problem("left", msg.left_freq_hz, msg.left_amplitude_deg,
                                    msg.left_center_deg, msg.left_wave_number))

    def _caudal_problem(self, msg: m.CaudalAngles) -> str | None:
        env = self.envelope
        return env.caudal_problem(msg.upper_deg) or env.caudal_problem(msg.lower_deg)

    def _trim_problem(self, msg: m.Trim) -> str | None:
        return None if msg.bg_mm is None else self.envelope.bg_problem(msg.bg_mm / 1000.0)

    def _ray_setpoints_problem(self, msg: m.RaySetpoints) -> str | None:
        env = self.envelope
        n = 2 * self.n_rays
        for i, a in enumerate(msg.angles_cdeg):
            if msg.valid_mask >> i & 1:
                limit = env.servo_range_deg if i < n else env.caudal_range_deg
                if abs(a) > limit * 100.0 + 1e-6:
                    return f"ray set-point {i} {a / 100:g}° beyond the servo range ±{limit:g}°"
        return None

    def handle(self, received: codec.Received, now: float) -> None:
        with self._lock:
            outer = self._handling
            self._handling = True
            try:
                self._handle(received, now)
            finally:
                self._handling = outer
                out = b"" if outer else b"".join(self._outbox)
                if not outer:
                    self._outbox.clear()
        if out:
            self.link.write(out)

    def _handle(self, received: codec.Received, now: float) -> None:
        handler = self._dispatch.get(type(received.msg))
        if handler is not None:  # the parser passes only CONTROLLER_IDS: each has one
            handler(received.msg, now)

    def _command_handler(self, apply):
        def handle_command(msg, now: float) -> None:
            # every fin command alike: refused whole beyond the envelope (counted), counted,
            # applied only while active, and then it feeds the command watchdog
            if self.command_problem(msg) is not None:
                self._reject()
                return
            self.commands_received += 1
            if not self.active:
                return  # counted, not applied: flat until re-armed
            self.last_command_t = now
            apply(msg)
        return handle_command

    def _apply_fin_wave(self, msg: m.FinWaveSet) -> None:
        self.wave = msg
        self.ray_setpoints = None

    def _apply_ray_setpoints(self, msg: m.RaySetpoints) -> None:
        self.ray_setpoints = msg

    def _apply_caudal(self, msg: m.CaudalAngles) -> None:
        self.caudal_servos_deg = (msg.upper_deg, msg.lower_deg)  # each servo its own

    def _apply_trim(self, msg: m.Trim) -> None:
        if msg.bg_mm is not None:
            self.bg_m = msg.bg_mm / 1000.0
        for i, v in enumerate((msg.piston_fore_ml, msg.piston_aft_ml)):
            if v is not None:
                self.pistons_ml[i] = min(max(v, self._piston_lo[i]), self._piston_hi[i])

    def _on_heartbeat(self, msg: m.Heartbeat, now: float) -> None:
        self.last_heartbeat_t = now

    def _on_arm_disarm(self, msg: m.ArmDisarm, now: float) -> None:
        if msg.arm:
            self.armed = True
            self.failsafe = m.Failsafe.NONE
            self.last_command_t = self.last_heartbeat_t = now
            self._event("armed")
        else:
            self.armed = False
            self.failsafe = m.Failsafe.DISARMED
            self._event("disarmed")
        self.wave, self.ray_setpoints, self.caudal_deg = FLAT, None, 0.0
        self._send(m.CommandAck(codec.MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_ACCEPTED))

    def _on_all_stop(self, msg: m.AllStop, now: float) -> None:
        self.armed = False
        self.failsafe = m.Failsafe.ALL_STOP
        self._event("failsafe", failsafe="all_stop")
        self.wave, self.ray_setpoints, self.caudal_deg = FLAT, None, 0.0

    def _on_timesync(self, msg: m.Timesync, now: float) -> None:
        if msg.tc1 == 0:  # a request: answer with our clock and its ts1 (RTT probe)
            self._send(m.Timesync(time.monotonic_ns(), msg.ts1))

    def _on_command_long(self, msg: m.RawMessage, now: float) -> None:
        """A COMMAND_LONG other than arm/disarm: reboot, SQUID_BOARD_INFO on request, the
        rest unsupported."""
        if msg.name != "COMMAND_LONG":
            return
        cmd = msg.fields.get("command")
        if cmd == MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and msg.fields.get("param1") == 1.0:
            self._send(m.CommandAck(cmd, MAV_RESULT_ACCEPTED))
            self.reboot(now)
        elif cmd == codec.MAV_CMD_REQUEST_MESSAGE:
            if msg.fields.get("param1") == float(codec.MSG_BOARD_INFO):
                self._send(m.CommandAck(cmd, MAV_RESULT_ACCEPTED))
                self._emit(self.board_info_frame())
            else:
                self._send(m.CommandAck(cmd, MAV_RESULT_DENIED))
        else:
            self._send(m.CommandAck(int(cmd or 0), MAV_RESULT_UNSUPPORTED))

    def reboot(self, now: float) -> None:
        self._reboot(now)

    def sim_step(self, msg: m.SimStep, now: float) -> None:
        """The board firmware has no SQUID_SIM_STEP: no reply, its clock runs on."""

    def watchdog(self, now: float) -> None:
        with self._lock:
            if not self.active:
                return
            if self.last_heartbeat_t is None or now - self.last_heartbeat_t > self.heartbeat_timeout_s:
                self.failsafe = m.Failsafe.HEARTBEAT_TIMEOUT
            elif self.last_command_t is None or now - self.last_command_t > self.command_timeout_s:
                self.failsafe = m.Failsafe.COMMAND_TIMEOUT
            else:
                return
            # latched until re-armed, so the board *is* disarmed, and says so (status armed 0,
            # HEARTBEAT without the armed bit); the failsafe field keeps the reason
            self.armed = False
            self.wave, self.ray_setpoints, self.caudal_deg = FLAT, None, 0.0
            self._on_failsafe()
        self._event("failsafe", failsafe=self.failsafe.name.lower())

    def _on_failsafe(self) -> None:
        """Hook: what else a failsafe changes (the emulator gives its clock back)."""

    def _event(self, name: str, **info) -> None:
        if self.on_event is not None:
            self.on_event(name, t=time.monotonic(), **info)

    # --- one control step -----------------------------------------------------------------
    def _envelope(self, amplitude_deg: float) -> np.ndarray:
        env = self._env_cache.get(amplitude_deg)
        if env is None:

            env = ray_amplitudes_deg(amplitude_deg, self.n_rays, float(self.params.amplitude_taper))
            if len(self._env_cache) > 64:
                self._env_cache.clear()
            self._env_cache[amplitude_deg] = env
        return env

    def _fin_targets(self, side: int, freq: float, amp: float, center: float, k: float,
                     out: np.ndarray) -> None:
        self._phase[side] = (self._phase[side] + freq * self.dt) % 1.0
        if freq == 0.0:
            out[:] = center  # N = 0 is a flat fin at θc (thesis §3.3.1)
            return
        np.multiply(self._s, 2.0 * math.pi * k, out=self._scratch)
        self._scratch -= 2.0 * math.pi * self._phase[side]
        np.sin(self._scratch, out=self._scratch)
        np.multiply(self._envelope(amp), self._scratch, out=out)
        out += center

    def tick(self) -> None:
        """One control step: targets, servo range and rate, then the servo sink.  A sink that
        raises is an unhealthy driver: noted, and the board disarms (flat fins on any doubt,
        as ``board serve`` does); the loop goes on."""
        with self._lock:
            self._tick()
            angles, pistons = self._angles, self.pistons_ml
            try:
                self.sink.write(angles, pistons)
            except Exception as exc:  # noqa: BLE001 - any driver failure, named in the event
                onset = not self._servo_failed
                self.note_servo_update(False)
                if self.armed:
                    self.armed = False
                    self.failsafe = m.Failsafe.DISARMED
                self.errors += 1
                failed = f"servo driver: {type(exc).__name__}: {exc}"
            else:
                self.note_servo_update(True)
                return
        if onset:  # once per failure, not once a step
            self._event("error", error=failed)

    # --- the servo driver's health and the failsafe inputs ---------------------------------
    def note_servo_update(self, ok: bool, read_back: bool = False) -> None:
        """What the servo driver did with an update: ``ok``, it took it; not ok, it raised or
        reported an error.  A failure is in the next status (faults since the last one) and,
        for an update (not a position read-back, which the next one may bring), in every
        status until an update succeeds again."""
        with self._lock:
            if not ok:
                self.faults |= m.Fault.SERVO_DRIVER
                if not read_back:
                    self._servo_failed = True
            elif not read_back:
                self._servo_ok_t = self.clock()
                self._servo_failed = False

    def servo_driver_healthy(self, now: float) -> bool:
        """Whether the driver is known to be healthy now: its last update went through and,
        where updates can go stale (``servo_stale_s``), one completed that recently -- a
        board that has not written its servos, or whose servo loop stalled, cannot say."""
        if self._servo_failed:
            return False
        if self.servo_stale_s is None:
            return True
        return self._servo_ok_t is not None and now - self._servo_ok_t <= self.servo_stale_s

    def failsafe_inputs(self, now: float) -> dict:
        """The board's failsafe inputs now, for its status: ``voltage_v`` (the battery
        monitor's fresh reading, None while stale) where it has one, ``leak`` (True wet,
        False dry, None stale) where it has a detector; a key is absent when the board has
        no such sensor.  The core has none."""
        return {}

    def compute_tick(self) -> tuple[np.ndarray, np.ndarray]:
        """One control step without the sink: copies of the angles and piston set-points for
        a servo thread to write outside the core's lock."""
        with self._lock:
            self._tick()
            return self._angles.copy(), self.pistons_ml.copy()

    def _tick(self) -> None:
        n = self.n_rays
        wave = self.wave if self.active else FLAT
        self._applied = wave if self.ray_setpoints is None else FLAT
        tgt = self._target
        if self.active and self.ray_setpoints is not None:
            sp = self.ray_setpoints
            for i, a in enumerate(sp.angles_cdeg):
                if sp.valid_mask >> i & 1:
                    tgt[i] = a / 100.0
        else:
            self._fin_targets(0, wave.right_freq_hz, wave.right_amplitude_deg,
                              wave.right_center_deg, wave.right_wave_number, tgt[:n])
            self._fin_targets(1, wave.left_freq_hz, wave.left_amplitude_deg,
                              wave.left_center_deg, wave.left_wave_number, tgt[n:2 * n])
            if self.active:
                tgt[2 * n], tgt[2 * n + 1] = self.caudal_servos_deg
            else:
                tgt[2 * n:] = 0.0
        # servo range (and calibration), then servo rate, in preallocated buffers
        if np.greater(tgt, self._hi, out=self._mask).any() or np.less(tgt, self._lo, out=self._mask).any():
            self.faults |= m.Fault.RANGE_CLIPPED
            np.clip(tgt, self._lo, self._hi, out=tgt)
        step = self._step
        work = self._work
        np.subtract(tgt, self._angles, out=step)
        np.abs(step, out=work)
        if work.max() > self._max_step_deg + 1e-9:
            self.faults |= m.Fault.RATE_LIMITED
            np.clip(step, -self._max_step_deg, self._max_step_deg, out=step)
        self._angles += step
        np.abs(self._angles, out=work)
        flat = bool(work[:2 * n].max() < 0.5)
        if flat != self._fins_flat:
            self._fins_flat = flat
            self._event("fins_flat" if flat else "fins_moving")
        self._after_tick()
        self.steps += 1

    def _after_tick(self) -> None:
        """Hook: the emulator steps its 6-DOF model here."""

    # --- telemetry out --------------------------------------------------------------------
    def status(self, now: float | None = None) -> m.BoardStatus:
        now = self.clock() if now is None else now
        age = None if self.last_command_t is None else max(0, int((now - self.last_command_t) * 1000))
        n = self.n_rays
        inputs = self.failsafe_inputs(now)
        faults = self.faults
        if inputs.get("leak"):
            faults |= m.Fault.LEAK
        if not self.servo_driver_healthy(now):
            faults |= m.Fault.SERVO_DRIVER
        return m.BoardStatus(
            time_boot_ms=self._time_boot_ms(), armed=self.armed, failsafe=self.failsafe,
            # what the next step drives: flat the moment a disarm, all-stop or failsafe lands
            applied=self._applied if self.active else FLAT,
            caudal_deg=float(self._angles[2 * n:].mean()),
            # measured where the board has a battery monitor (unknown while it is stale)
            supply_voltage_v=inputs.get("voltage_v", self.supply_voltage_v), faults=faults,
            last_command_age_ms=age, commands_received=self.commands_received,
            commands_rejected=(self.parser.stats.rejected + self.rejected_by_board
                               - self.commands_rejected_base),
            max_ray_angle_deg=float(np.abs(self._angles[:2 * n]).max()))

    def ray_angle_telemetry(self) -> tuple[int, ...]:
        """SQUID_RAY_ANGLES' 36 values (cdeg): the angles driven now."""
        return tuple(int(round(a * 100.0)) for a in self._angles)

    def state_telemetry(self, ms: int) -> list:
        """Messages describing the vehicle's state (attitude, position) at ``ms``; a board
        with no sensor has none to send (it never passes a made-up state off as measured)."""
        return []

    def send_telemetry(self, now: float | None = None) -> None:
        with self._lock:
            status = self.status(now)
            self.faults = m.Fault(0)
            angles = self.ray_angle_telemetry()
            ms = status.time_boot_ms
            state = self.state_telemetry(ms)
        enc = self.encoder
        out = [enc.encode(status), enc.encode(m.RayAngles(ms, angles))]
        out += [enc.encode(x) for x in state]
        self._emit(b"".join(out))

    def board_info(self) -> m.BoardInfo:
        p = self.params
        return m.BoardInfo(self.dt, None, float(p.servo_range_deg), float(p.servo_rate_deg_s),
                           float(p.caudal_range_deg), int(p.rays_per_fin), emulator=False,
                           physics=False, calibrated=self.calibrated)

    def board_info_frame(self) -> bytes:
        return self.encoder.encode(self.board_info())

    def send_heartbeat(self) -> None:
        with self._lock:
            state = (MAV_STATE_ACTIVE if self.active else MAV_STATE_EMERGENCY
                     if self.failsafe in (m.Failsafe.COMMAND_TIMEOUT, m.Failsafe.HEARTBEAT_TIMEOUT)
                     else MAV_STATE_STANDBY)
            hb = m.Heartbeat(MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_INVALID, 128 if self.armed else 0,
                             0, state)
            data = (self.encoder.encode(hb) + self.encoder.encode(
                m.SysStatus(self.failsafe_inputs(self.clock()).get("voltage_v", self.supply_voltage_v),
                            0, self.parser.stats.rejected + self.rejected_by_board))
                + self.board_info_frame())
        self.link.write(data)

    # --- receiving --------------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> None:
        """Feed link bytes to the parser and act on every frame."""
        invalid = self.parser.stats.invalid
        got = self.parser.feed(data)
        if got and self._note_valid is not None:
            self._note_valid()  # the served controller keeps its slot
        for received in got:
            try:
                self.handle(received, now)
            except Exception as exc:  # noqa: BLE001 - a board loop must not die
                self.errors += 1
                self._event("error", error=f"{type(exc).__name__}: {exc}")
        if self.parser.stats.invalid != invalid:
            self.faults |= m.Fault.COMMAND_REJECTED

    # --- the one-thread loop (the emulator) -------------------------------------------------
    def serve(self, duration_s: float | None = None) -> None:
        """Run until :meth:`stop` (or ``duration_s`` of wall time): link, watchdog, ticks and
        telemetry in one loop."""
        t0 = self.clock()
        self._next_tick = self._next_telemetry = self._next_heartbeat = t0
        end = None if duration_s is None else t0 + duration_s
        while not self._stop.is_set():
            now = self.clock()
            if end is not None and now >= end:
                break
            wait = min(self._next_telemetry, self._next_heartbeat,
                       self._next_tick if self.ticks_on_clock() else now + 0.02) - now
            data = self.link.read(max(0.0, min(wait, 0.02)))
            now = self.clock()
            if data:
                self.receive(data, now)
            try:
                self._periodic(now)
            except Exception as exc:  # noqa: BLE001 - a board loop must not die; say so
                self.errors += 1
                self._event("error", error=f"{type(exc).__name__}: {exc}")
                time.sleep(0.01)

    def ticks_on_clock(self) -> bool:
        """Whether the loop ticks on its clock now (the emulator's controller may hold it)."""
        return True

    def _periodic(self, now: float) -> None:
        self.watchdog(now)
        if not self.ticks_on_clock():
            self._next_tick = now
        else:
            done = 0
            while now >= self._next_tick and done < 20:
                self.tick()
                self._next_tick += self.dt
                done += 1
            if now - self._next_tick > 0.25:  # overloaded: drop model time, stay real time
                self._next_tick = now
        if now >= self._next_telemetry:
            self.send_telemetry(now)
            self._next_telemetry = max(self._next_telemetry + self.telemetry_period_s, now)
        if now >= self._next_heartbeat:
            self.send_heartbeat()
            self._next_heartbeat = max(self._next_heartbeat + 1.0, now)

    def start(self):
        self._stop.clear()
        self._thread = threading.Thread(target=self.serve, name=f"{self.board_name}-loop", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None


def _check_dispatch() -> None:
    """Every message the controller sends (bound ``to_board``) has exactly one handler, every
    fin command an envelope check: a new controller message without one fails here, at
    import, not as a frame the board silently ignores."""
    controller = {cls for cls in m.BOUND if cls.TO_BOARD}
    handled = set(BoardCore.HANDLERS) | set(BoardCore.COMMANDS)
    missing = controller - handled
    extra = handled - controller - {m.RawMessage}
    if missing or extra or set(BoardCore.COMMANDS) != set(m.COMMAND_TYPES) \
            or set(BoardCore.HANDLERS) & set(BoardCore.COMMANDS):
        raise TypeError(
            "protocols.board.core dispatch out of step with messages.BOUND: "
            f"no handler for {sorted(c.__name__ for c in missing)}, "
            f"handlers for unbound {sorted(c.__name__ for c in extra)}, fin commands "
            f"{sorted(c.__name__ for c in m.COMMAND_TYPES)}")


_check_dispatch()
