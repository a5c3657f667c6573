"""Vehicle backends with one interface: :class:`SimVehicle` (the model in-process) and
:class:`BoardVehicle` (the protocol over a link to Model-4's board or the emulator).

Interface (:class:`Vehicle`: what ``squidctl brake``/``sim run --target``, teleop and
``mavlink serve`` need)::

    v = connect("sim" | "loop://" | "socket://127.0.0.1:10001" | "/dev/ttyUSB0", ...)
    v.clock()                  # Clock.STEPPED (in-process), LOCKSTEP (the emulator), OWN (a board)
    v.model                    # the in-process sim.model.sixdof.Simulator, or None (behind a wire)
    v.has_servos               # False: the in-process model (no motor test)
    v.reboot()                 # model back to rest at the origin (board: reboot), disarmed
    v.arm(); v.disarm(); v.all_stop()
    v.set_command(FinCommand)  # takes effect now; a board client keeps streaming it
    v.keepalive()              # an operator's loop is alive: keep streaming it
    v.advance(steps)           # lockstep: exactly `steps` model steps of v.dt, returns state
    v.release_clock()          # the emulator runs on its own clock from now
    v.state, v.time            # 12-state (sim.core.states.STATE_NAMES), model time (s)
    v.estimate()               # what is known of the state (sim.model.estimation.Estimate)
    v.health(), v.servo_health()   # the failsafe inputs and the pre-arm's servo checks
    v.status()                 # BoardStatus (the sim fills the same fields)
    v.link_state(), v.link_stats()  # the link now; loss, round-trip time, reconnects
    v.close()                  # also: with connect(...) as v:

A board client sends a HEARTBEAT at ``heartbeat_hz`` (default 20 Hz, >= 10 Hz required) and
the current command at ``command_hz`` (20 Hz) from a background thread, probes the
round-trip time with TIMESYNC once a second, and rebuilds the 12-state from ATTITUDE and
LOCAL_POSITION_NED (:mod:`protocols.wire.frames`).  Commands travel as float32; both backends
round them the same way, so the same command schedule gives the same state.
"""

from __future__ import annotations

import enum
import threading
import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Protocol, runtime_checkable

import numpy as np

from protocols.board.emulator import (
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    BoardEmulator,
    model_fingerprint,
)
from protocols.board.sensors.simulated import SensorConfig, SimulatedSensors
from protocols.links.transport import DEFAULT_BAUD, Link, LoopPair, classify, open_link, scheme_for
from protocols.wire import codec
from protocols.wire import messages as m
from protocols.wire.codec import FrameSplitter
from protocols.wire.frames import ned_to_sim, unwrap
from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError
from sim.core.states import ATTITUDE, IPHI, IPSI, ITHETA, IZ, N_STATE, RATES
from sim.model.envelope import MAX_STEPS_PER_REQUEST
from sim.model.estimation import Estimate, StateEstimator
from sim.model.sixdof import Simulator, load_kernels
from sim.operator.failsafe import HEALTH_STALE_S, Health

# How old telemetry may be and still be "now" (docs/protocol.md, sec. 3: SQUID_BOARD_STATUS
# and the state at 10 Hz).  Three periods missed and a status is stale: never returned as
# current.  Half a second of silence and the operator is told LINK LOST (within 1 s).
STATUS_PERIOD_S = 0.1
STALE_AFTER_S = 3 * STATUS_PERIOD_S
LINK_LOST_AFTER_S = 0.5
# SQUID_BOARD_INFO comes at 1 Hz: three missed and the one held may be another board's (a
# restart, a reconnect); the pre-arm check then asks for it, waiting at most INFO_REQUEST_S
INFO_STALE_S = 3.0
INFO_REQUEST_S = 0.5
# the slowest failsafe-input report a board sends is 1 Hz (the simulated enclosure; BOARD_INFO):
# a client that has listened this long since connecting has heard each once
HEALTH_LISTEN_S = 1.1


# the sensor frames a real board sends beside ATTITUDE (docs/protocol.md, "Sensor telemetry")
_MSG_SCALED_PRESSURE = 29
_MSG_VISION_POSITION_ESTIMATE = 102
_MSG_ODOMETRY = 331
_MAV_FRAME_BODY_FRD = 12
_SENSOR_MESSAGES = frozenset({_MSG_SCALED_PRESSURE, _MSG_VISION_POSITION_ESTIMATE, _MSG_ODOMETRY})
# the failsafe inputs a board reports (sim.operator.failsafe.Health; protocols/sensors): the battery,
# the enclosure's barometer and temperature, the leak detector (NAMED_VALUE_INT "LEAK")
_MSG_BATTERY_STATUS = 147
_MSG_SCALED_PRESSURE2 = 137
_MSG_NAMED_VALUE_INT = 252
_HEALTH_MESSAGES = frozenset({_MSG_BATTERY_STATUS, _MSG_SCALED_PRESSURE2, _MSG_NAMED_VALUE_INT})


# an operator's loop that has not renewed its command for this long has stalled: the client
# stops streaming it and the board's watchdog flattens the fins (BoardVehicle.command_ttl_s);
# a loop steps at 50-100 Hz, and arming or a lockstep step blocks it for at most 0.25 s
OPERATOR_COMMAND_TTL_S = 0.5


class LinkLostError(InputError):
    """The board has gone silent (or never answered): nothing it said is current."""


def measurement_into(estimator, msg, disarmed: bool = False, board_now: float | None = None
                     ) -> bool:
    """One sensor frame of a board into ``estimator`` (``sim.model.estimation.StateEstimator``):
    ATTITUDE (BNO055; NED/FRD -> the model's frame), SCALED_PRESSURE (MS5837; ``disarmed``:
    the vehicle rests at the surface, so the reading also calibrates the surface pressure),
    ODOMETRY in the body frame (a DVL) and VISION_POSITION_ESTIMATE (a fix, applied at
    ``board_now`` with its latency).  False: not a frame the estimator takes."""
    if isinstance(msg, m.Attitude):
        state = ned_to_sim((msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                            msg.yawspeed), (0.0,) * 6)
        estimator.attitude(msg.time_boot_ms / 1000.0, *state[ATTITUDE], *state[RATES])
        return True
    if not isinstance(msg, m.RawMessage):
        return False
    f = msg.fields
    if msg.msg_id == _MSG_SCALED_PRESSURE:
        estimator.pressure(f["time_boot_ms"] / 1000.0, float(f["press_abs"]), disarmed)
    elif msg.msg_id == _MSG_ODOMETRY:
        if int(f.get("child_frame_id", 0)) != _MAV_FRAME_BODY_FRD:
            return False  # only a body-frame velocity (a DVL) is understood here
        # FRD body -> the model's x forward, y port, z up
        estimator.velocity(f["time_usec"] / 1e6, float(f["vx"]), -float(f["vy"]), -float(f["vz"]))
    elif msg.msg_id == _MSG_VISION_POSITION_ESTIMATE:
        measured = f["usec"] / 1e6
        now = measured if board_now is None else max(board_now, measured)
        estimator.position(now, float(f["x"]), -float(f["y"]), measured_at_s=measured)
    else:
        return False
    return True


def wire_rounded(command: FinCommand) -> FinCommand:
    """``command`` as the board decodes it (float32 fields, caudal as the mean of 2 servos)."""
    msgs = m.messages_from_command(command)
    wave, caudal = msgs[0], msgs[1]
    bg = msgs[2].bg_mm / 1000.0 if len(msgs) > 2 else None
    return wave.to_fin_command(caudal_deg=caudal.mean_deg, bg_m=bg)


class Clock(enum.Enum):
    """Whose clock a vehicle's model time is, which decides how a caller drives it."""

    STEPPED = "stepped"    # the in-process model: time moves only by the caller's advance()
    LOCKSTEP = "lockstep"  # the emulator: advance() steps it exactly (SQUID_SIM_STEP), and
    #                        release_clock() hands it back its own real-time clock
    OWN = "own"            # a real board (or `board emulate --no-lockstep`): its own real-time
    #                        clock; advance() is refused, a caller paces to the wall clock

    @property
    def steppable(self) -> bool:
        """Whether advance() works: a run can be exact, step by step, on this vehicle."""
        return self is not Clock.OWN


@runtime_checkable
class Vehicle(Protocol):
    """The one vehicle interface: what scenarios (``sim.runs.scenario.run_scenario_on_vehicle``),
    braking (``sim.runs.braking.brake_on_vehicle``), the operator's session
    (``protocols.ground.operator.SteppedVehicle``), the ground-station bridge
    (``protocols.ground.gcs_bridge``) and the CLI call.  :class:`SimVehicle` (the model in-process)
    and :class:`BoardVehicle` (the board or its emulator over any link) implement all of it,
    so a caller asks the vehicle (its :meth:`clock`, its :attr:`model`, :attr:`has_servos`)
    and never which class it is."""

    dt: float
    # the in-process model (sim.model.sixdof.Simulator) whose state *is* the vehicle's -- its
    # parameters may be changed in flight (a ground station's PARAM_SET) -- or None: the
    # model (if any) is behind a wire (the emulator) or there is none (the real board)
    model: object | None
    has_servos: bool  # False: no servo to drive directly (set_ray_setpoints refuses)
    state_measured: bool  # False: a board without sensors, its state is not known

    def clock(self) -> Clock: ...
    def reboot(self) -> None: ...
    def arm(self) -> bool: ...
    def disarm(self) -> None: ...
    def all_stop(self) -> None: ...
    def set_command(self, command: FinCommand) -> None: ...
    def set_ray_setpoints(self, setpoints: m.RaySetpoints) -> None: ...
    def keepalive(self) -> None: ...
    def release_clock(self) -> None: ...
    def advance(self, steps: int, timeout: float | None = None) -> np.ndarray: ...
    @property
    def state(self) -> np.ndarray: ...
    @property
    def time(self) -> float: ...
    def board_time_now(self) -> float | None: ...
    def estimate(self): ...  # sim.model.estimation.Estimate
    def health(self): ...  # sim.operator.failsafe.Health
    def servo_health(self) -> tuple[bool | None, bool | None]: ...
    def pressure_reading(self) -> tuple[float, float, float] | None: ...
    def status(self, timeout: float | None = None) -> m.BoardStatus: ...
    def silent_s(self) -> float | None: ...
    def link_state(self) -> LinkState: ...
    def link_stats(self) -> LinkStats: ...
    def close(self) -> None: ...


@dataclass(frozen=True)
class LinkState:
    """What the operator must know about the link *now* (no round trip to find out).

    ``silent_s``: seconds since the board's last frame (None: never heard).  ``lost``: silent
    for more than :data:`LINK_LOST_AFTER_S`.  ``frames_lost`` counts sequence gaps plus, while
    the board is silent, the telemetry frames that should have arrived, so the counter keeps
    rising during an outage.  ``failsafe``/``armed`` come from a status younger than
    :data:`STALE_AFTER_S`, else None: a stale state is never shown as current."""

    target: str
    lost: bool = False
    silent_s: float | None = 0.0
    frames_lost: int = 0
    loss_fraction: float = 0.0
    rtt_median_s: float | None = None
    failsafe: str | None = None
    armed: bool | None = None
    reconnects: int = 0
    in_process: bool = False
    measured: bool = True  # the state is the board's measurement (False: no state telemetry)
    sensors: str | None = None  # what the estimate rests on ("attitude, depth"), if estimated

    def text(self) -> str:
        if self.in_process:
            return "in-process simulator"
        if self.silent_s is None:
            return f"NO ANSWER from {self.target}"
        rtt = f"{self.rtt_median_s * 1e3:.2f} ms" if self.rtt_median_s else "—"
        tail = (f"loss {self.frames_lost} ({self.loss_fraction:.1%}), reconnects {self.reconnects}")
        if self.lost:
            return f"LINK LOST {self.silent_s:.1f} s, {tail}, failsafe unknown"
        text = f"rtt {rtt}, {tail}, failsafe {self.failsafe or 'no status'}"
        if self.armed is False and self.failsafe not in (None, "NONE", "DISARMED"):
            text += " -- board DISARMED, re-arm"  # a failsafe latches and disarms the board
        if self.measured:
            return text
        if self.sensors:
            return text + f"; state ESTIMATED from {self.sensors}"
        return text + "; state NOT MEASURED (no sensors)"


@dataclass
class LinkStats:
    frames_received: int = 0
    frames_lost: int = 0
    loss_fraction: float = 0.0
    rejected: int = 0
    rtt_s: float | None = None
    rtt_median_s: float | None = None
    reconnects: int = 0
    connected: bool = True


class SimVehicle:
    """The 6-DOF model in-process, behind the vehicle interface (no wire, no failsafe)."""

    has_servos = False  # the model has fin forces, not servos

    def __init__(self, params=None, chart: str = "ch4", dt: float = 0.01, current=None):
        self.model = Simulator(params, chart, dt, current=current)  # current: sim.model.current
        self.dt = self.model.dt
        self.armed = False
        self._bg_m = None
        self._command = None
        self._applied = self._flat()

    def _flat(self) -> FinCommand:
        # the board's flat fin: N = 0, θmax = 0, θc = 0; caudal 0; the BG set-point is kept
        return FinCommand(m_wave(), m_wave(), 0.0, self._bg_m)

    def reboot(self) -> None:
        self.model.reset()
        self.armed = False
        self._bg_m = None
        self._applied = self._flat()

    def arm(self) -> bool:
        self.armed = True
        self._stopped = False
        self._applied = self._flat()  # as the board: flat until the next command
        return True

    def disarm(self) -> None:
        self.armed = False
        self._applied = self._flat()

    def all_stop(self) -> None:
        self.disarm()
        self._stopped = True

    _stopped = False

    def set_command(self, command: FinCommand) -> None:
        self._command = wire_rounded(command)
        if self.armed:  # as the board: a command while disarmed is counted, not applied
            if self._command.bg_m is not None:
                self._bg_m = self._command.bg_m
            # bg_m None = "keep": the moving weight stays where the last set-point put it
            self._applied = replace(self._command, bg_m=self._bg_m)

    def clock(self) -> Clock:
        return Clock.STEPPED  # the in-process model steps only when asked

    def release_clock(self) -> None:
        pass  # no clock of its own to hand back: it stays where the last advance() left it

    def set_ray_setpoints(self, setpoints: m.RaySetpoints) -> None:
        raise InputError("the in-process simulator has no servos to drive directly "
                         "(a motor test needs a board: loop://, board emulate or the robot)")

    def ping(self, count: int = 1, timeout: float | None = None) -> list[float]:
        return [0.0] * count  # no wire

    def advance(self, steps: int, timeout: float | None = None) -> np.ndarray:
        for _ in range(int(steps)):
            self.model.step(self._applied)
        return self.model.state

    @property
    def state(self) -> np.ndarray:
        return self.model.state

    @property
    def time(self) -> float:
        return self.model.time

    def status(self, timeout: float | None = None) -> m.BoardStatus:
        a = m.fin_wave_from_command(self._applied)
        failsafe = (m.Failsafe.NONE if self.armed else
                    m.Failsafe.ALL_STOP if self._stopped else m.Failsafe.DISARMED)
        return m.BoardStatus(time_boot_ms=int(round(self.model.time * 1000)), armed=self.armed,
                             failsafe=failsafe,
                             applied=a, caudal_deg=self._applied.caudal_deg)

    def wait_status(self, predicate, timeout: float) -> m.BoardStatus:
        status = self.status()
        if not predicate(status):
            raise InputError("the simulated vehicle's status does not match (no wire to wait on)")
        return status

    def link_stats(self) -> LinkStats:
        return LinkStats()

    def silent_s(self) -> float:
        return 0.0  # in-process: the model is always "heard"

    state_measured = True  # the model's state is the state

    def estimate(self):
        return Estimate.truth(self.model.state, self.model.time)

    def board_time_now(self) -> float:
        return self.model.time

    def keepalive(self) -> None:
        pass  # in-process: nothing streams behind the loop's back

    def health(self):
        """The in-process model has no battery, leak detector or enclosure: all unknown."""

        return Health()

    def servo_health(self) -> tuple[bool | None, bool | None]:
        """(driver healthy, calibration loaded) for the pre-arm checks: the in-process model
        has no servos -- no driver that could fail (healthy by construction) and nothing to
        calibrate (not applicable, so not a reason to refuse)."""
        return True, True

    def pressure_reading(self) -> tuple[float, float, float]:
        """(absolute mbar, above the surface mbar, temperature cdegC) as an MS5837 would read
        the model's depth (standard atmosphere at the surface, 20 °C water)."""
        depth = -float(self.model.state[IZ])
        diff = float(self.model.params.density_kg_m3) * 9.80665 * depth / 100.0
        return 1013.25 + diff, diff, 2000.0

    def link_state(self) -> LinkState:
        status = self.status()
        return LinkState("sim", failsafe=status.failsafe.name, armed=self.armed, in_process=True)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def m_wave():
    return FinWave(0.0, 0.0, 0.0, 1.0)


class BoardVehicle:
    """The board client: commands out, status and state in, over any :class:`Link`."""

    model = None  # the emulator's model, where there is one, is behind the wire
    has_servos = True  # the board drives them (simulated ones in the emulator)

    def __init__(self, link: Link, dt: float = 0.01, signing: codec.Signing | None = None,
                 heartbeat_hz: float = 20.0, command_hz: float = 20.0, timeout_s: float = 2.0,
                 on_close=None, params=None, chart="ch4", check_model: bool = True,
                 command_ttl_s: float | None = None):
        if heartbeat_hz < 10.0:
            raise InputError("the board needs a heartbeat at >= 10 Hz")
        # an operator's loop (teleop, mavlink serve) renews its command every step
        # (set_command, keepalive); with command_ttl_s set, a command not renewed for that
        # long is no longer streamed, so a stalled loop lets the board's command watchdog
        # flatten the fins instead of this thread repeating its last command for ever
        # (ArduSub's main-loop failsafe); None: stream until told otherwise (a one-shot CLI)
        self.command_ttl_s = command_ttl_s
        self._renewed = time.monotonic()
        self._created = self._renewed
        self.stalled = False  # the last command went stale (the loop behind it stopped)
        self.link = link
        self.dt = dt
        self.timeout_s = timeout_s
        self.encoder = codec.Encoder(signing=signing)
        self.parser = codec.Parser(signing=signing)
        self.seq = codec.SequenceTracker()
        self._on_close = on_close
        # the model this client expects a lockstep emulator to run (checked on first advance)
        self._expected_model = (params, chart) if check_model else None
        self._model_checked = False
        self._clock_kind: Clock | None = None  # asked once (clock())
        self._info: m.BoardInfo | None = None
        self._info_rx: float | None = None  # when the last SQUID_BOARD_INFO arrived
        self._write_lock = threading.Lock()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._command: FinCommand | None = None
        # direct servo set-points (a ground station's motor test): streamed instead of the
        # command while set; set_command, disarm and all_stop clear them
        self._setpoints: m.RaySetpoints | None = None
        self._status: m.BoardStatus | None = None
        self._attitude: m.Attitude | None = None
        self._position: m.LocalPositionNed | None = None
        self._state = np.zeros(N_STATE)
        self._state_ms = -1
        self._acks: dict[int, int] = {}
        self._steps_done: dict[int, int] = {}
        self._request_id = 0
        self._rtts: list[float] = []
        self._rtt_count = 0
        self._board_heartbeat: m.Heartbeat | None = None
        self._last_rx: float | None = None    # monotonic time of the board's last frame
        self._status_rx: float | None = None  # ... of its last SQUID_BOARD_STATUS
        self._heard_signed = False             # the board signs: it expects signed frames
        self._busy_ms: int | None = None       # SQUID_BOARD_BUSY: another controller is served
        self._state_rx: float | None = None    # when the last measured state arrived
        # what the board measures (attitude, pressure, DVL, a fix) -> the model-aided
        # estimate of the state (sim.model.estimation); built on the first sensor frame
        self._estimator = None
        self._estimator_model = (params, chart)
        self._board_ms = -1                    # the latest board time any frame carried
        self._board_rx: float | None = None    # ... and when that frame arrived
        self._estimator_errors = 0
        # sensor frames waiting for the estimator's thread (5 s of IMU at most: a thread that
        # fell behind loses the oldest, never the reader's time)
        self._measurements: deque = deque(maxlen=600)
        self._estimator_wake = threading.Event()
        self._estimator_thread: threading.Thread | None = None
        self._pressure: tuple[float, float, float, float] | None = None
        self._health_frames: dict[int, tuple[float, dict]] = {}  # msg id -> (rx time, fields)
        self._checked_reconnects = 0
        # steps since the emulator's reboot as its last SIM_STEP reply said (None: not yet
        # held): each reply must be the one before plus the steps asked, or lockstep broke
        self._lockstep_steps: int | None = None
        self._heartbeat_period = 1.0 / heartbeat_hz
        self._command_period = 1.0 / command_hz
        # a protocols.ground.tlog.TlogWriter recording the link both ways (record_to), or None
        self._tlog = None
        self._tlog_rx = None
        self._tlog_lock = threading.Lock()
        # the estimator's kernels before any thread of ours runs: compiled later (a fresh
        # install's first command), numba's compiler would hold the GIL past the board's
        # watchdog while the sender owes it heartbeats (sim.model.sixdof.load_kernels)
        load_kernels(params, chart)
        self._reader = threading.Thread(target=self._read_loop, name="board-reader", daemon=True)
        self._sender = threading.Thread(target=self._send_loop, name="board-sender", daemon=True)
        self._reader.start()
        self._sender.start()

    # --- plumbing -------------------------------------------------------------------------
    def _send(self, *msgs) -> None:
        with self._write_lock:
            frames = [self.encoder.encode(x) for x in msgs]
            self.link.write(b"".join(frames))
            if self._tlog is not None:
                self._log_frames(frames)

    def record_to(self, tlog) -> None:
        """Record every frame of the link from now, the board's and ours, to ``tlog`` (a
        :class:`protocols.ground.tlog.TlogWriter`, closed with this client: ``teleop --tlog``)."""

        self._tlog_rx = FrameSplitter()
        self._tlog = tlog

    def _log_frames(self, frames) -> None:
        with self._tlog_lock:  # the reader and the sender threads both log
            if self._tlog is not None:
                for frame in frames:
                    self._tlog.write(frame)

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.link.read(0.02)
            except (OSError, ConnectionError):
                time.sleep(0.02)
                continue
            if not data:
                continue
            if self._tlog is not None:
                self._log_frames(self._tlog_rx.feed(data))
            for r in self.parser.feed(data):
                self.seq.update(r.sysid, r.compid, r.seq)
                self._last_rx = time.monotonic()
                self._heard_signed |= r.signed
                self._handle(r.msg)

    def _handle(self, msg) -> None:
        with self._cond:
            if isinstance(msg, m.BoardBusy):
                self._busy_ms = int(msg.served_ms)
                self._cond.notify_all()
                return
            self._busy_ms = None  # the board talks to us: it serves us now (a takeover)
            if isinstance(msg, m.BoardStatus):
                was_active = self._status is not None and self._status.armed and \
                    self._status.failsafe is m.Failsafe.NONE
                self._status = msg
                self._status_rx = self._last_rx
                self._clock(msg.time_boot_ms)
                active = msg.armed and msg.failsafe is m.Failsafe.NONE
                if self._estimator is not None and was_active != active:
                    # armed: the board applies what we stream from now; disarmed, all-stop
                    # or a failsafe: its fins are flat from now
                    self._estimator.set_command(self._command if active else None,
                                                msg.time_boot_ms / 1000.0)
            elif isinstance(msg, m.Attitude):
                self._attitude = msg
                self._clock(msg.time_boot_ms)
                self._update_state()
                if self._position is None and self._state_ms < 0:  # no state of its own
                    self._to_estimator(msg, False, None)
            elif isinstance(msg, m.RawMessage) and msg.msg_id in _SENSOR_MESSAGES:
                self._sensor_frame(msg)
            elif isinstance(msg, m.RawMessage) and msg.msg_id in _HEALTH_MESSAGES:
                self._health_frames[msg.msg_id] = (self._last_rx, msg.fields)
            elif isinstance(msg, m.LocalPositionNed):
                self._position = msg
                self._update_state()
            elif isinstance(msg, m.CommandAck):
                self._acks[msg.command] = msg.result
            elif isinstance(msg, m.SimStep):
                self._steps_done[msg.request_id] = msg.steps
            elif isinstance(msg, m.Timesync):
                if msg.tc1 != 0:  # an answer to our probe: ts1 is our send time
                    rtt = (time.monotonic_ns() - msg.ts1) / 1e9
                    if 0 <= rtt < 10:
                        self._rtts.append(rtt)
                        self._rtt_count += 1
                        del self._rtts[:-200]  # the recent ones are the link quality now
            elif isinstance(msg, m.Heartbeat):
                self._board_heartbeat = msg
            elif isinstance(msg, m.BoardInfo):
                self._info = msg
                self._info_rx = self._last_rx
            else:
                return
            self._cond.notify_all()

    def _clock(self, time_boot_ms: int) -> None:
        if time_boot_ms >= self._board_ms or self._board_ms - time_boot_ms > 60_000:
            self._board_ms, self._board_rx = time_boot_ms, self._last_rx

    def board_time_now(self) -> float | None:
        """The board's clock now: its latest time stamp plus the time since it arrived."""
        if self._board_rx is None:
            return None
        return self._board_ms / 1000.0 + max(0.0, time.monotonic() - self._board_rx)

    def _to_estimator(self, msg, disarmed: bool, board_now: float | None) -> None:
        """A sensor frame for the estimator, which runs in a thread of its own: building it
        (importing filterpy and scipy, ~0.6 s) and its updates (~0.4 ms each) must never
        delay the reader's handling of ACKs and status -- an ARM's ACK that came 0.65 s late
        let the board's watchdog trip before the first command."""
        self._measurements.append((msg, disarmed, board_now))
        if self._estimator_thread is None:
            self._estimator_thread = threading.Thread(target=self._estimator_loop,
                                                      name="board-estimator", daemon=True)
            self._estimator_thread.start()
        self._estimator_wake.set()

    def _estimator_loop(self) -> None:
        params, chart = self._estimator_model
        estimator = StateEstimator(params, chart)
        estimator.set_command(self._command if self._board_active() else None)
        self._estimator = estimator
        while not self._stop.is_set():
            self._estimator_wake.wait(0.1)
            self._estimator_wake.clear()
            while self._measurements:
                msg, disarmed, board_now = self._measurements.popleft()
                try:
                    measurement_into(estimator, msg, disarmed, board_now)
                except (ValueError, ArithmeticError, np.linalg.LinAlgError):
                    self._estimator_errors += 1  # one bad frame; the next ones go on

    def _board_active(self) -> bool:
        s = self._status
        return s is not None and s.armed and s.failsafe is m.Failsafe.NONE

    def _sensor_frame(self, msg) -> None:
        f = msg.fields
        if msg.msg_id == _MSG_SCALED_PRESSURE:
            self._clock(int(f["time_boot_ms"]))
            self._pressure = (self._last_rx, float(f["press_abs"]), float(f["press_diff"]),
                              float(f["temperature"]))
        # the board boots disarmed and no controller arms it before its first status: until
        # then, and while a status says so, the vehicle rests at the surface
        disarmed = self._status is None or not self._status.armed
        self._to_estimator(msg, disarmed, self.board_time_now())

    def pressure_reading(self) -> tuple[float, float, float] | None:
        """The board's last SCALED_PRESSURE (absolute mbar, above its surface mbar,
        temperature cdegC) if it is younger than :data:`STALE_AFTER_S`, else None."""
        reading = self._pressure
        if reading is None or time.monotonic() - reading[0] > STALE_AFTER_S:
            return None
        return reading[1:]

    def health(self):
        """The board's failsafe inputs now (:class:`sim.operator.failsafe.Health`): each from its last
        report if younger than ``sim.operator.failsafe.HEALTH_STALE_S``, else None (unknown); a leak
        also from a fresh status's SQUID_FAULT_LEAK."""

        now = time.monotonic()
        fresh = {i: f for i, (rx, f) in list(self._health_frames.items())
                 if rx is not None and now - rx <= HEALTH_STALE_S}
        kw = {}
        battery = fresh.get(_MSG_BATTERY_STATUS)
        if battery is not None and battery["voltages"][0] != 0xFFFF:
            kw["voltage_v"] = battery["voltages"][0] / 1000.0
            kw["current_a"] = None if battery["current_battery"] == -1 else \
                battery["current_battery"] / 100.0
            kw["consumed_mah"] = None if battery["current_consumed"] == -1 else \
                float(battery["current_consumed"])
            kw["remaining_pct"] = None if battery["battery_remaining"] == -1 else \
                int(battery["battery_remaining"])
        leak = fresh.get(_MSG_NAMED_VALUE_INT)
        if leak is not None and bytes(leak["name"]).rstrip(b"\0") == b"LEAK":
            kw["leak"] = bool(leak["value"])
        status = self._status if self.status_age_s() <= STALE_AFTER_S else None
        if status is not None and m.Fault.LEAK in status.faults:
            # the board's own status says water (SQUID_FAULT_LEAK, 10 Hz): wet even before
            # its LEAK report is heard, or while those are lost; its absence says nothing
            kw["leak"] = True
        enclosure = fresh.get(_MSG_SCALED_PRESSURE2)
        if enclosure is not None:
            p = float(enclosure["press_abs"])
            kw["enclosure_pressure_pa"] = p * 100.0 if p == p else None  # hPa; NaN: none
            kw["enclosure_temperature_c"] = enclosure["temperature"] / 100.0
        return Health(**kw)

    def failsafe_inputs(self, listen_s: float = HEALTH_LISTEN_S):
        """What the board says of its failsafe inputs, once this client has listened long
        enough to hear each report (``listen_s`` since it connected; they come at 1-10 Hz):
        ``(sim.operator.failsafe.Health, servo driver healthy, calibration loaded)``, each None where
        the board did not say (``board status``)."""
        left = self._created + listen_s - time.monotonic()
        if left > 0:
            time.sleep(left)
        driver, calibrated = self.servo_health()
        return self.health(), driver, calibrated

    def servo_health(self) -> tuple[bool | None, bool | None]:
        """(driver healthy, calibration loaded) as the board says them now, None where it
        does not say: the driver from a fresh SQUID_BOARD_STATUS (no SQUID_FAULT_SERVO_DRIVER;
        None without one), the calibration from SQUID_BOARD_INFO's flag 64 (sent at 1 Hz:
        one younger than :data:`INFO_STALE_S`, else asked for once; None if none comes)."""
        driver = None
        if self.status_age_s() <= STALE_AFTER_S:
            status = self._status
            driver = status is not None and m.Fault.SERVO_DRIVER not in status.faults
        info, rx = self._info, self._info_rx
        if info is None or rx is None or time.monotonic() - rx > INFO_STALE_S:
            info = None
            if driver is not None:  # it answers: ask (an old one may be another board's)
                try:
                    info = self.board_info(timeout=INFO_REQUEST_S)
                except InputError:
                    info = None
        return driver, None if info is None else info.calibrated

    def estimate(self):
        """The state as the controller knows it now (:class:`sim.model.estimation.Estimate`): the
        board's own state where it sends one (the emulator: MEASURED, σ 0), the model-aided
        estimate from its sensors, or UNKNOWN for every component (no sensors)."""

        now = self.board_time_now()
        if self._state_ms >= 0:  # the board sends its state (the emulator)
            if not self.state_measured:  # ... but not lately: nothing is current
                return Estimate.unknown(self._state_ms / 1000.0)
            with self._cond:
                return Estimate.truth(self._state, self._state_ms / 1000.0)
        if self._estimator is None or now is None:
            return Estimate.unknown(0.0 if now is None else now)
        return self._estimator.estimate(now)

    def _update_state(self) -> None:
        a, p = self._attitude, self._position
        if a is not None and p is not None and a.time_boot_ms == p.time_boot_ms:
            state = ned_to_sim((a.roll, a.pitch, a.yaw, a.rollspeed, a.pitchspeed, a.yawspeed),
                               (p.x, p.y, p.z, p.vx, p.vy, p.vz))
            if a.time_boot_ms:  # keep the multi-turn heading the wire wraps to ±π
                for i in (IPHI, ITHETA, IPSI):
                    state[i] = unwrap(state[i], self._state[i])
            self._state = np.array(state)
            self._state_ms = a.time_boot_ms
            self._state_rx = self._last_rx

    def _send_loop(self) -> None:
        now = time.monotonic()
        next_hb = next_cmd = now
        next_trim = next_ping = now
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                if now >= next_hb:
                    self._send(m.Heartbeat())
                    next_hb = max(next_hb + self._heartbeat_period, now)
                cmd = self._command
                setpoints = self._setpoints
                ttl = self.command_ttl_s
                if ttl is not None and (cmd is not None or setpoints is not None) \
                        and now - self._renewed > ttl:
                    cmd = setpoints = None  # stale: the loop that set it has stopped
                    self.stalled = True
                if setpoints is not None and now >= next_cmd:
                    self._send(setpoints)
                    next_cmd = max(next_cmd + self._command_period, now)
                    cmd = setpoints
                elif cmd is not None and now >= next_cmd:
                    msgs = m.messages_from_command(cmd)
                    if now < next_trim:
                        msgs = msgs[:2]  # trim once a second is plenty; it is a set-point
                    else:
                        next_trim = now + 1.0
                    self._send(*msgs)
                    next_cmd = max(next_cmd + self._command_period, now)
                if now >= next_ping:
                    self.ping_async()
                    next_ping = now + 1.0
            except (OSError, ConnectionError):
                pass  # the link reconnects on its own; keep the rhythm
            wake = min(next_hb, next_cmd if cmd is not None else next_hb, next_ping)
            self._stop.wait(max(0.0, min(wake - time.monotonic(), 0.05)))

    def _wait(self, predicate, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                value = predicate()
                if value is not None and value is not False:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise self._no_answer(what, timeout)
                self._cond.wait(left)

    def silent_s(self) -> float | None:
        """Seconds since the board's last frame; None if it never answered."""
        last = self._last_rx
        return None if last is None else time.monotonic() - last

    def _no_answer(self, what: str, timeout: float) -> InputError:
        """The real reason nothing came: silence, a dead board, or a board that talks but
        will not take our frames."""
        url = self.link.url
        silent = self.silent_s()
        if self._busy_ms is not None:
            return InputError(f"{m.BUSY_TEXT} at {url} (serving it for "
                              f"{self._busy_ms / 1000:.1f} s); no {what}")
        if silent is None and self.parser.stats.bad_signature:  # it answers, signed
            return InputError(f"no {what} from {url}: the board answers with signed frames "
                              "that fail our signature check: the --key is wrong")
        if silent is None:
            hint = ("is the board powered, on this port, and the baud rate right?"
                    if classify(url) == "serial" else
                    "is the board or `squidctl board emulate` running there?")
            return LinkLostError(f"no answer from {url} within {timeout:g} s ({hint})")
        if silent > min(STALE_AFTER_S, 0.9 * timeout):  # nothing at all came while we waited
            return LinkLostError(f"the board at {url} stopped answering {silent:.1f} s ago "
                                 f"(waiting for {what})")
        if self._heard_signed and self.encoder.signing is None:
            return InputError(f"no {what} from {url}: the board signs its frames and expects "
                              "signed frames (give the key with --key FILE)")
        if self.parser.stats.bad_signature:
            return InputError(f"no {what} from {url}: its frames fail our signature check "
                              "(another signing key?)")
        return InputError(f"no {what} from {url} within {timeout:g} s (the board is sending "
                          "telemetry but did not answer)")

    # --- interface ------------------------------------------------------------------------
    def _command_long(self, command: int, param1: float, timeout: float | None = None) -> int:
        """Send a command and wait for its COMMAND_ACK, resending every 0.3 s until then, as
        MAVLink's command protocol does (a board that has just accepted the connection
        discards what arrived before it, so one send can be lost)."""
        with self._cond:
            self._acks.pop(command, None)
        if command == codec.MAV_CMD_COMPONENT_ARM_DISARM:
            def frame() -> bytes:
                return self.encoder.encode(m.ArmDisarm(param1 == 1.0))
            what = "COMMAND_ACK for arm/disarm"
        else:
            request = codec.raw(codec.MSG_COMMAND_LONG, {
                "target_system": self.encoder.target_system,
                "target_component": self.encoder.target_component,
                "command": command, "param1": param1})

            def frame() -> bytes:
                return self.encoder.encode(request)
            what = f"COMMAND_ACK for command {command}"
        wait = timeout or self.timeout_s
        deadline = time.monotonic() + wait
        while True:
            with self._write_lock:  # each resend is a new frame with its own sequence number
                sent = frame()
                self.link.write(sent)
                if self._tlog is not None:
                    self._log_frames((sent,))
            try:
                return self._wait(lambda: self._acks.get(command),
                                  min(0.3, max(0.01, deadline - time.monotonic())), what)
            except InputError:
                if time.monotonic() >= deadline:
                    raise self._no_answer(what, wait) from None

    def board_info(self, timeout: float | None = None) -> m.BoardInfo:
        """SQUID_BOARD_INFO, requested now (MAV_CMD_REQUEST_MESSAGE)."""
        with self._cond:
            self._info = None
        self._command_long(codec.MAV_CMD_REQUEST_MESSAGE, float(codec.MSG_BOARD_INFO), timeout)
        return self._wait(lambda: self._info, timeout or self.timeout_s, "SQUID_BOARD_INFO")

    def clock(self) -> Clock:
        """Whether the board can hand its model clock over (SQUID_SIM_STEP): the emulator
        can (:attr:`Clock.LOCKSTEP`), the real board's firmware cannot -- it runs on its own
        real-time clock (:attr:`Clock.OWN`).  Asked once (again after a reconnect)."""
        if self._clock_kind is None:
            try:
                lockstep = bool(self.board_info().emulator)
            except LinkLostError:
                raise  # a board that does not answer at all is not "a board on its own clock"
            except InputError:
                lockstep = False  # it answers, but not SQUID_BOARD_INFO: not the emulator
            self._clock_kind = Clock.LOCKSTEP if lockstep else Clock.OWN
        return self._clock_kind

    def _check_model(self) -> None:
        """Before trusting lockstep numbers: the board steps our dt and runs our model (again
        after every reconnect: another board, or a restarted emulator, may be there now)."""
        self._model_checked = True
        self._checked_reconnects = getattr(self.link, "reconnects", 0)
        if not self.clock().steppable:
            raise InputError(f"the board at {self.link.url} runs on its own clock (it is not the "
                             "emulator): lockstep runs (advance, replay) need "
                             "`squidctl board emulate`")
        info = self.board_info()
        if abs(info.dt_s - self.dt) > 1e-9:
            raise InputError(f"the board at {self.link.url} steps {info.dt_s:g} s, this run "
                             f"{self.dt:g} s: start the emulator with --dt {self.dt:g}")
        if self._expected_model is not None and info.model_crc is not None:

            params, chart = self._expected_model
            if model_fingerprint(params, chart) != info.model_crc:
                raise InputError(f"the emulator at {self.link.url} runs other parameters or "
                                 "another fin chart than this run: start it with the same "
                                 "--params and --chart")

    def reboot(self) -> None:
        self._command = None
        if not self.clock().steppable:
            # the real board: reboot, then wait for the status sent after its ACK (frames
            # arrive in order, so it describes the fresh boot).  A board without sensors
            # sends no state at all: its state stays "not measured" (state_measured)
            self._command_long(MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
            with self._cond:
                self._status = None
                self._state_ms = -1
                self._state_rx = None
                self._state = np.zeros(N_STATE)
                self._measurements.clear()  # frames of the board before its reboot
                if self._estimator is not None:
                    self._estimator.reset()
                self._board_ms, self._board_rx = -1, None
            self._wait(lambda: self._status, self.timeout_s, "SQUID_BOARD_STATUS")
            return
        self.advance(0)  # hold the clock first: the emulator keeps a held clock over a reboot
        self._command_long(MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
        with self._cond:
            self._status = None
            self._lockstep_steps = None  # the step count starts again
        self.advance(0)  # the fresh state at t = 0

    def arm(self) -> bool:
        return self._command_long(codec.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == 0

    def disarm(self) -> None:
        self._command = self._setpoints = None
        self._command_long(codec.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        self._fins_flat_now()

    def all_stop(self) -> None:
        self._command = self._setpoints = None
        self._send(m.AllStop(0), m.AllStop(0), m.AllStop(0))  # no ACK: repeat on a lossy link
        self._fins_flat_now()

    def _fins_flat_now(self) -> None:
        if self._estimator is not None:
            self._estimator.set_command(None, self.board_time_now())

    def set_command(self, command: FinCommand) -> None:
        msgs = m.messages_from_command(command)  # raises InputError for an impossible one
        for x in msgs:
            if x.problem():
                raise InputError(x.problem())
        self._command = command
        self._setpoints = None
        self.keepalive()
        self._send(*msgs)
        if self._estimator is not None:
            self._estimator.set_command(command if self._board_active() else None,
                                        self.board_time_now())

    def keepalive(self) -> None:
        """The operator's loop is alive: keep streaming the current command (see
        ``command_ttl_s``)."""
        self._renewed = time.monotonic()
        self.stalled = False

    def set_ray_setpoints(self, setpoints: m.RaySetpoints) -> None:
        """Drive the servos directly (SQUID_RAY_SETPOINTS, streamed like a command until
        set_command, disarm or all_stop): a ground station's motor test.  The board applies
        them only while armed, within its servo range, calibration and rate limits."""
        if setpoints.problem():
            raise InputError(setpoints.problem())
        self._setpoints = setpoints
        self.keepalive()
        self._send(setpoints)
        if self._estimator is not None:  # the model sees flat fins in direct ray mode
            self._estimator.set_command(None, self.board_time_now())

    def advance(self, steps: int, timeout: float | None = None) -> np.ndarray:
        """Lockstep: the board advances exactly ``steps`` model steps (emulator only).
        ``timeout``: how long to wait for each reply (default the client's ``timeout_s``);
        a silent board raises :class:`LinkLostError`."""
        steps = int(steps)
        if steps < 0:
            raise InputError("cannot advance a negative number of steps")
        if getattr(self.link, "reconnects", 0) != self._checked_reconnects:
            self._model_checked = False  # reconnected: check step size and model again
            self._clock_kind = None
            self._lockstep_steps = None
        if not self._model_checked:
            self._check_model()
        wait = self.timeout_s if timeout is None else timeout
        while True:
            chunk = min(steps, MAX_STEPS_PER_REQUEST)
            with self._cond:
                self._request_id = (self._request_id + 1) & 0xFFFF
                rid = self._request_id
            self._send(m.SimStep(chunk, rid))
            total = self._wait(lambda rid=rid: self._steps_done.pop(rid, None), wait + chunk * 0.01,
                               "SQUID_SIM_STEP reply (lockstep needs the emulator)")
            before, self._lockstep_steps = self._lockstep_steps, total
            if before is not None and total != (before + chunk) & 0xFFFFFFFF:
                # the emulator gave the clock back mid-run (its watchdog tripped: a silent
                # controller) -- what it reports from here is not this schedule's state
                self._lockstep_steps = None
                status = self._status
                why = status.failsafe.name if status is not None else "unknown"
                raise LinkLostError(
                    f"the board at {self.link.url} left lockstep: {(total - before) & 0xFFFFFFFF}"
                    f" steps where {chunk} were asked (its failsafe: {why}); the run is void")
            steps -= chunk
            if steps <= 0:
                break
        return self._wait_state(int(round(total * self.dt * 1000)) & 0xFFFFFFFF, wait)

    def _wait_state(self, ms: int, timeout: float | None = None) -> np.ndarray:
        return self._wait(lambda: self._state.copy() if self._state_ms == ms else None,
                          self.timeout_s if timeout is None else timeout, "state telemetry")

    def release_clock(self) -> None:
        """Give the model clock back to the board (real time)."""
        self._lockstep_steps = None  # it runs on from here without us
        self._send(m.SimStep(m.SimStep.RELEASE, 0))

    @property
    def state(self) -> np.ndarray:
        """The board's own state (the emulator), else the estimate's mean -- which may hold
        UNKNOWN components: ask :meth:`estimate` before using one."""
        if self._state_ms < 0:  # a board that sends no state of its own
            return self.estimate().mean
        with self._cond:
            return self._state.copy()

    @property
    def time(self) -> float:
        """The board's clock: from its state telemetry, or from its status and sensor frames
        where it sends no state (a real board)."""
        if self._state_ms < 0:
            return max(self._board_ms, 0) / 1000.0
        return max(self._state_ms, 0) / 1000.0

    def status(self, timeout: float | None = None) -> m.BoardStatus:
        """The board's status *now*: the latest SQUID_BOARD_STATUS if it is younger than
        :data:`STALE_AFTER_S`, else waits up to ``timeout`` for a fresh one and raises
        :class:`LinkLostError` ("the board stopped answering 2.3 s ago") -- an old status is
        never returned as current."""
        return self._wait(lambda: self._status if self.status_age_s() <= STALE_AFTER_S else None,
                          self.timeout_s if timeout is None else timeout, "SQUID_BOARD_STATUS")

    def status_age_s(self) -> float:
        """Seconds since the latest SQUID_BOARD_STATUS arrived (inf: none yet)."""
        received = self._status_rx
        return float("inf") if received is None else time.monotonic() - received

    def wait_status(self, predicate, timeout: float) -> m.BoardStatus:
        """Wait until a received BOARD_STATUS satisfies ``predicate``."""
        return self._wait(lambda: self._status if self._status is not None and predicate(self._status) else None,
                          timeout, "matching SQUID_BOARD_STATUS")

    def ping_async(self) -> None:
        self._send(m.Timesync(0, time.monotonic_ns()))

    def ping(self, count: int = 1, timeout: float | None = None) -> list[float]:
        """Round-trip times (s) of ``count`` TIMESYNC probes."""
        out = []
        for _ in range(count):
            with self._cond:
                n0 = self._rtt_count
            self.ping_async()
            self._wait(lambda n0=n0: self._rtt_count > n0 or None, timeout or self.timeout_s, "TIMESYNC answer")
            with self._cond:
                out.append(self._rtts[-1])
        return out

    @property
    def state_measured(self) -> bool:
        """Whether :attr:`state` is a measurement younger than :data:`STALE_AFTER_S` (a board
        without sensors never sends one: its state is not known, not zero)."""
        received = self._state_rx
        return received is not None and time.monotonic() - received <= STALE_AFTER_S

    def link_state(self) -> LinkState:
        """The link now, without a round trip (cheap enough for every screen refresh)."""
        silent = self.silent_s()
        lost = silent is None or silent > LINK_LOST_AFTER_S
        with self._cond:
            rtts = sorted(self._rtts)
            status = self._status if self.status_age_s() <= STALE_AFTER_S else None
        # while silent, every telemetry period without a frame is a frame lost
        missed = int(silent / STATUS_PERIOD_S) if silent is not None and silent > STALE_AFTER_S else 0
        lost_frames = self.seq.lost + missed
        expected = self.seq.received + lost_frames
        return LinkState(self.link.url, lost, silent, lost_frames,
                         lost_frames / expected if expected else 0.0,
                         rtts[len(rtts) // 2] if rtts else None,
                         status.failsafe.name if status is not None else None,
                         bool(status.armed) if status is not None else None,
                         getattr(self.link, "reconnects", 0), measured=self.state_measured,
                         sensors=self._sensors_text())

    def _sensors_text(self) -> str | None:
        if self._estimator is None or self.state_measured:
            return None
        est = self.estimate()
        fresh = [s for s in est.ages_s if est.fresh(s)]
        return ", ".join(fresh) if fresh else None

    def link_stats(self) -> LinkStats:
        with self._cond:
            rtts = sorted(self._rtts)
            return LinkStats(self.seq.received, self.seq.lost, self.seq.loss_fraction,
                             self.parser.stats.rejected, self._rtts[-1] if self._rtts else None,
                             rtts[len(rtts) // 2] if rtts else None,
                             getattr(self.link, "reconnects", 0), self.link.connected)

    def close(self) -> None:
        self._stop.set()
        self._sender.join(1.0)
        self._reader.join(1.0)
        self.link.close()
        with self._tlog_lock:
            tlog, self._tlog = self._tlog, None
        if tlog is not None:
            tlog.close()  # complete: renamed from PATH.partial
        if self._on_close is not None:
            self._on_close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _in_process_emulator(target, baud, signing, params, chart, dt, **kw):
    """``loop://``: a board emulator in this process over a pyserial loop:// pair."""

    pair = LoopPair()
    emulator = BoardEmulator(pair.b, params=params, chart=chart, dt=dt, signing=signing).start()

    def _shutdown():
        emulator.stop()
        pair.close()

    vehicle = BoardVehicle(pair.a, dt=dt, signing=signing, on_close=_shutdown,
                           params=params, chart=chart, **kw)
    vehicle.emulator = emulator
    return vehicle


def in_process_sensor_board(config=None, params=None, chart="ch4", dt: float = 0.01,
                            truth=None, current=None, board_params=None, **kw) -> BoardVehicle:
    """A board that measures like the real one, in this process (tests, benchmarks): the
    emulator on its own clock with simulated sensors (``protocols.board.sensors.simulated``) over a
    loop:// pair, and its client.  ``board_params``: the emulator's model (e.g. perturbed)
    where it differs from ``params``, the set the client's estimator uses; ``truth``: a
    :class:`protocols.board.sensors.simulated.TruthLog`; ``.emulator`` is the board."""

    pair = LoopPair()
    sensors = SimulatedSensors(config if config is not None else SensorConfig.load())
    emulator = BoardEmulator(pair.b, params=board_params if board_params is not None else params,
                             chart=chart, dt=dt, sensors=sensors, truth=truth, current=current)
    emulator.warm_up()
    emulator.start()

    def _shutdown():
        emulator.stop()
        pair.close()
        if truth is not None:
            truth.close()

    vehicle = BoardVehicle(pair.a, dt=dt, on_close=_shutdown, params=params, chart=chart, **kw)
    vehicle.emulator = emulator
    return vehicle


# the vehicle behind each in-process scheme (protocols.links.transport.SCHEMES); every scheme with a
# wire is a board client over its link
IN_PROCESS_VEHICLES = {
    "sim": lambda target, baud, signing, params, chart, dt, current=None, **kw:
        SimVehicle(params, chart, dt, current),
    "loop": _in_process_emulator,
}


def connect(target: str, baud: int = DEFAULT_BAUD, signing: codec.Signing | None = None,
            params=None, chart: str = "ch4", dt: float = 0.01, **kw):
    """A vehicle for ``target``: 'sim' (in-process model), 'loop://' (an in-process emulator
    over a pyserial loop:// pair), or any transport URL (a board or an emulator).
    ``current=`` (a :class:`sim.model.current.OceanCurrent`) is for the in-process model only: a
    board swims in real water."""
    scheme = scheme_for(target)
    current = kw.pop("current", None)
    if current is not None and scheme.name != "sim":
        raise InputError("--current is for the in-process simulator (--target sim): a board "
                         "swims in the water it is in")
    if scheme.name == "sim":
        kw["current"] = current
    if not scheme.wire:
        return IN_PROCESS_VEHICLES[scheme.name](target, baud, signing, params, chart, dt, **kw)
    return BoardVehicle(open_link(target, baud), dt=dt, signing=signing, params=params,
                        chart=chart, **kw)
