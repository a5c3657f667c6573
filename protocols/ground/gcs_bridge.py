"""The MAVLink face: a simulated or real squid as a vehicle for QGroundControl and MAVProxy.

:class:`GcsBridge` sits between a ground station (GCS) and a vehicle from
:func:`protocols.client.vehicle.connect`.  It speaks plain MAVLink 2 common messages -- what a stock
GCS understands -- and turns them into :class:`sim.core.commands.FinCommand` through the pure
core in :mod:`protocols.ground.gcs_core` and :mod:`protocols.ground.gcs_params`:

* identity: HEARTBEAT at 1 Hz as MAV_TYPE_SUBMARINE with autopilot MAV_AUTOPILOT_ARDUPILOTMEGA
  and ArduSub's custom mode 19 (MANUAL).  Both MAVProxy and QGroundControl name modes from
  the ArduPilot tables keyed by vehicle type, so they show "MANUAL" and use ArduSub's
  joystick workflow; with MAV_AUTOPILOT_GENERIC QGC's generic plugin shows no mode name and
  MAVProxy prints ``Mode(0x...)``.  ArduSub's MANUAL (19), STABILIZE (0), ALT_HOLD (2),
  POSHOLD (16) and GUIDED (4) are offered (``sim.control.pilot_modes``: the sticks' meaning in each,
  the assisted-control loops of ``sim.control.autopilot``); other modes are refused with a reason;
  SET_POSITION_TARGET_LOCAL_NED gives GUIDED its point;
* telemetry at default rates like ArduSub's stream rates (HEARTBEAT 1 Hz, SYS_STATUS 1 Hz,
  ATTITUDE 10 Hz, LOCAL_POSITION_NED / GLOBAL_POSITION_INT 5 Hz, VFR_HUD 4 Hz,
  SERVO_OUTPUT_RAW 2 Hz on 3 ports = the 34 ray angles + 2 caudal servos), changed by
  REQUEST_DATA_STREAM and MAV_CMD_SET_MESSAGE_INTERVAL;
* MANUAL_CONTROL / RC_CHANNELS_OVERRIDE -> fins (ArduSub semantics, gcs_core), COMMAND_LONG
  (arm/disarm, message intervals, REQUEST_MESSAGE, DO_SET_MODE) with COMMAND_ACK, the
  parameter protocol, STATUSTEXT for failsafes;
* failsafes on by default (gcs_core.Failsafes): 3 s without pilot input -> neutral fins,
  5 s without a GCS heartbeat (after one was seen) -> all stop;
* optional MAVLink 2 signing (pymavlink's, with a key file as :func:`protocols.wire.codec.load_key`
  reads): outgoing frames signed, unsigned or badly signed incoming frames dropped.

Frames: the model's body frame is x forward, y port, z up; MAVLink's is NED/FRD
(:mod:`protocols.wire.frames`).  GLOBAL_POSITION_INT is the local NED position added to a home
point on a flat earth (the tank is 100 m long: the error is below a millimetre).

The loop: a :class:`sim.operator.realtime.Pacer` at ``rate_hz`` (50 Hz) locked to the wall clock; the
in-process simulator is advanced by exactly ``1/(rate_hz·dt)`` model steps per tick (2 of
0.01 s), so model time follows wall time; a board runs on its own clock and is only read.
Between ticks the Pacer's sleep is a ``select`` on the GCS socket, so input is handled
within milliseconds of arrival.

GCS links (:class:`protocols.links.transport.GcsLink`, the schemes of ``transport.GCS_SCHEMES``,
re-exported here with :func:`parse_gcs_url`): ``udpout:HOST:PORT`` (send to a GCS listening there, the
QGC/MAVProxy default 127.0.0.1:14550), ``udpin:HOST:PORT`` (listen; answer the last sender),
``tcpin:HOST:PORT`` (listen; one GCS at a time).  HOST defaults to 127.0.0.1: nothing listens
on another interface unless its address is written out.
"""

from __future__ import annotations

import math
import select
import threading
import time
from dataclasses import dataclass, field

from protocols.board.servos.tools import SAFE_AMPLITUDE_DEG
from protocols.client.vehicle import STALE_AFTER_S, Clock, LinkLostError
from protocols.ground import gcs_core as core
from protocols.ground.gcs_params import ParamTable
from protocols.links.transport import GcsLink
from protocols.wire import messages as m
from protocols.wire.dialect import load
from protocols.wire.frames import sim_to_ned
from protocols.wire.messages import FinWaveSet
from sim.control.autopilot import Autopilot
from sim.control.modes import (
    DEPTH_SIGMA_MAX_M,
    HEADING_SIGMA_MAX_RAD,
    POSITION_SIGMA_MAX_M,
    SPEED_SIGMA_MAX_M_S,
)
from sim.control.pilot_modes import ArduSubModes, Sticks
from sim.core.errors import InputError
from sim.core.states import IPHI, IR, ITHETA, IU, IZ
from sim.model.envelope import envelope_for
from sim.model.kinematics import ray_angles_deg
from sim.model.params import load_preset
from sim.operator.failsafe import (
    ArmingInputs,
    HealthFailsafes,
    HealthSettings,
    prearm_failure,
    surface_command,
    tilt_error_deg,
)
from sim.operator.realtime import Pacer

# Osaka University's towing tank (Department of Naval Architecture and Ocean Engineering,
# Suita campus, building S3; 100 m x 7.8 m x 4.35 m).  Approximate: the campus is at about
# 34.82 N, 135.52 E; this point is good to a few hundred metres -- pass --home for better.
DEFAULT_HOME = (34.8220, 135.5215, 0.0)  # lat, lon (deg), altitude of the water surface (m)
EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius

MAV_TYPE_SUBMARINE = 12
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
CUSTOM_MODE_MANUAL = 19  # ArduSub's MANUAL
MODE_FLAG_CUSTOM = 1
MODE_FLAG_MANUAL_INPUT = 64
MODE_FLAG_STABILIZE = 16  # MAV_MODE_FLAG_STABILIZE_ENABLED: set by ArduSub outside MANUAL
MODE_FLAG_GUIDED = 8  # MAV_MODE_FLAG_GUIDED_ENABLED
MAV_FRAME_LOCAL_NED = 1
MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 0, 2, 3, 4
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
MAV_CMD_GET_HOME_POSITION = 410
MAV_CMD_DO_MOTOR_TEST = 209

# MAV_CMD_DO_MOTOR_TEST as ArduSub handles it (ArduSub/motors.cpp): the vehicle armed, the
# command repeated at >= 2 Hz (0.5 s without one ends the test: output neutral, disarmed),
# a 10 s cooldown after a test timed out.  Output numbers are SERVO_OUTPUT_RAW's: 1-17 right
# fin rays 1-17, 18-34 left fin rays 1-17, 35-36 caudal upper/lower; 37-38 are the ballast
# pistons (board servo-test's numbering), not in this test.
MOTOR_TEST_THROTTLE_PERCENT, MOTOR_TEST_THROTTLE_PWM, MOTOR_TEST_THROTTLE_PILOT = 0, 1, 2
MOTOR_TEST_ORDER_DEFAULT, MOTOR_TEST_ORDER_BOARD = 0, 2
MOTOR_TEST_KEEPALIVE_S = 0.5
MOTOR_TEST_COOLDOWN_S = 10.0
MOTOR_TEST_OUTPUTS = 36
# the accepted PWM band (ArduSub's radio min..max for percent) and the angle it spans: the
# band's ends are board servo-test's largest amplitude, never the servo's stops
MOTOR_TEST_PWM_MIN, MOTOR_TEST_PWM_MAX = 1100.0, 1900.0
MSG_AUTOPILOT_VERSION = 148
MSG_HOME_POSITION = 242
CAPABILITIES = 2 | 8192  # MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | MAVLINK2

# SYS_STATUS sensor bits we can vouch for: attitude (gyro/accel), depth (pressure),
# motor outputs (the fins) and the pilot's input (RC receiver)
SENSOR_GYRO, SENSOR_ACCEL, SENSOR_PRESSURE = 1, 2, 8
SENSOR_MOTORS, SENSOR_RC = 0x8000, 0x10000
SENSOR_BATTERY = 0x2000000  # MAV_SYS_STATUS_SENSOR_BATTERY
# No geofence here, but MAVProxy's fence module reads a clear GEOFENCE health bit as a
# breach whatever "present" says; ArduPilot reports it healthy when no fence is set.
SENSOR_GEOFENCE = 0x100000

# Default intervals (s), near ArduSub's SR0_* defaults; None = off
DEFAULT_INTERVALS: dict[str, float | None] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "ATTITUDE": 0.1,
    "LOCAL_POSITION_NED": 0.2,
    "GLOBAL_POSITION_INT": 0.2,
    "VFR_HUD": 0.25,
    "SERVO_OUTPUT_RAW": 0.5,
    "SCALED_PRESSURE": 0.5,
    "EKF_STATUS_REPORT": 0.5,
    "BATTERY_STATUS": 1.0,
}
# REQUEST_DATA_STREAM (MAV_DATA_STREAM ids) -> the messages ArduPilot puts in each stream
DATA_STREAMS: dict[int, tuple[str, ...]] = {
    2: ("SYS_STATUS", "BATTERY_STATUS"),              # EXTENDED_STATUS
    3: ("SERVO_OUTPUT_RAW",),                          # RC_CHANNELS
    6: ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),  # POSITION
    10: ("ATTITUDE",),                                 # EXTRA1
    11: ("VFR_HUD",),                                  # EXTRA2
    12: ("SCALED_PRESSURE", "EKF_STATUS_REPORT"),      # EXTRA3
}
# EKF_STATUS_REPORT flags (ArduPilot's EKF_STATUS_FLAGS) for what the estimate has
EKF_ATTITUDE, EKF_VELOCITY_HORIZ, EKF_VELOCITY_VERT = 1, 2, 4
EKF_POS_HORIZ_REL, EKF_POS_HORIZ_ABS, EKF_POS_VERT_ABS = 8, 16, 32
EKF_PRED_POS_HORIZ_REL, EKF_UNINITIALIZED = 256, 1024
SENSOR_MAG = 4
MAX_RATE_HZ = 50.0  # the loop's own rate: faster streams would repeat the same state

# servo PWM for a ray angle: ±90° <-> 1000..2000 µs around 1500 (SERVO_OUTPUT_RAW)
PWM_CENTER_US = 1500.0
PWM_US_PER_DEG = 500.0 / 90.0


def _verifying_first(mavlink_class):
    """pymavlink's MAVLink with the signature checked before the replay guard is touched.

    pymavlink's ``check_signature`` records a new stream's timestamp before it compares the
    signature, so one forged frame with the timestamp 2⁴⁸ − 100 made every later frame of that
    stream "old": the ground station was locked out for good.  Here a frame whose signature
    is wrong is refused first and changes nothing; pymavlink's own rules then run as before
    (``protocols.wire.codec.Signing`` does the same on the board link)."""
    import hashlib

    class VerifyingFirst(mavlink_class):
        def check_signature(self, msgbuf, src_system, src_component):
            expected = hashlib.sha256(self.signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
            if expected != bytes(msgbuf[-6:]):
                return False
            return super().check_signature(msgbuf, src_system, src_component)

    return VerifyingFirst


class _Writer:
    """What pymavlink's MAVLink object writes to."""

    def __init__(self, bridge):
        self.bridge = bridge

    def write(self, data: bytes) -> None:
        self.bridge.frames_sent += 1
        self.bridge.link.write(bytes(data))
        if self.bridge.tlog is not None:
            self.bridge.tlog.write(data)


def parse_home(text: str) -> tuple[float, float, float]:
    """'LAT,LON' or 'LAT,LON,ALT' (degrees, metres) -> a checked home point."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) not in (2, 3):
        raise InputError(f"malformed --home {text!r}: expected LAT,LON or LAT,LON,ALT")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"malformed --home {text!r}: not numbers") from None
    lat, lon = values[0], values[1]
    alt = values[2] if len(values) == 3 else 0.0
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"malformed --home {text!r}: values must be finite")
    if not -90.0 < lat < 90.0 or not -180.0 <= lon <= 180.0:
        raise InputError(f"--home {text!r} out of range: latitude in (-90, 90), longitude in [-180, 180]")
    return lat, lon, alt


def ned_to_global(home: tuple[float, float, float], x_n: float, y_e: float, z_d: float):
    """(lat, lon, alt) of a local NED offset from ``home`` on a flat earth."""
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(x_n / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(y_e / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - z_d


@dataclass
class BridgeStats:
    frames_received: int = 0
    bad_frames: int = 0
    manual_controls: int = 0
    ignored_targets: int = 0
    vehicle_errors: int = 0
    sent: dict[str, int] = field(default_factory=dict)


class GcsBridge:
    """A vehicle behind a MAVLink GCS link.  ``serve()`` runs the loop (until ``stop()`` or
    ``duration_s``); everything it does is also reachable as methods for tests."""

    def __init__(self, vehicle, link: GcsLink, home=DEFAULT_HOME, signing_key: bytes | None = None,
                 system_id: int = 1, component_id: int = 1, rate_hz: float = 50.0,
                 params=None, clock=time.monotonic, on_event=None, tlog=None):
        self.vehicle = vehicle
        self.link = link
        self.home = home
        self.system_id = system_id
        self.component_id = component_id
        self.rate_hz = float(rate_hz)
        self.clock = clock
        self.on_event = on_event
        # tlog: a protocols.ground.tlog.TlogWriter recording every frame both ways (--tlog FILE)
        self.tlog = tlog
        self.frames_sent = 0
        self.stats = BridgeStats()
        self.d = load()
        self.mav = _verifying_first(self.d.MAVLink)(_Writer(self), srcSystem=system_id,
                                                    srcComponent=component_id)
        self.mav.robust_parsing = True  # a bad frame is counted and dropped, never raised
        if signing_key is not None:
            self.mav.signing.secret_key = bytes(signing_key)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            # MAVLink signing time: 10 µs units since 2015-01-01, never going backwards
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
            self.mav.signing.allow_unsigned_callback = None
        self.pilot = core.PilotSettings()
        self.failsafe = core.Failsafes()
        # the vehicle failsafes and pre-arm checks (sim.operator.failsafe: the one implementation,
        # teleop's too); their parameters are health.* and arming.check
        self.health = HealthSettings()
        self.health_failsafes = HealthFailsafes(self.health)
        self.arming = _ArmingSettings()
        self._health_now = None
        self.surfacing = False
        self.arm_refused: str | None = None
        self.mapper = core.PilotMapper(self.pilot)
        sim_model = vehicle.model  # the in-process model, None behind a wire
        base_params = params if params is not None else (
            sim_model.params if sim_model is not None else load_preset())
        self._chart = sim_model.chart if sim_model is not None else "ch4"
        self.modes = self._new_modes(base_params)
        self.pilot.servo_range_deg = base_params.servo_range_deg
        self.param_table = ParamTable(base_params, self, writable_vehicle=sim_model is not None,
                                      on_vehicle_change=self._apply_vehicle_params)
        self.intervals: dict[str, float | None] = dict(DEFAULT_INTERVALS)
        self._due: dict[str, float] = {}
        self.armed = False
        self._armed_at = -math.inf
        self._sent_command = None
        self._command_error: str | None = None
        self._last_vehicle_problem: str | None = None
        self._statustext_id = 0
        # MAV_CMD_DO_MOTOR_TEST: the test running now (None: none), when one last timed out
        # (ArduSub's cooldown), the last refusal said (not repeated to a station resending)
        self.motor_test: _MotorTest | None = None
        self.motor_test_cooldown_s = MOTOR_TEST_COOLDOWN_S
        self._motor_test_timed_out_at = -math.inf
        self._motor_test_refused: tuple[str, float] | None = None
        self.events: list[tuple[float, str]] = []  # (clock time, STATUSTEXT) for the operator
        self.pacer = None
        self._stop = threading.Event()
        self._busy_s = 0.0
        self._load_window_start = None
        self.load_permille = 0
        if self.vehicle.clock() is Clock.STEPPED:  # this loop is the in-process model's clock
            steps = 1.0 / (self.rate_hz * self.vehicle.dt)
            if not (math.isfinite(steps) and steps >= 1.0 - 1e-9 and abs(steps - round(steps)) < 1e-6):
                # a whole number of model steps per tick, or model time drifts off wall time
                model_hz = 1.0 / self.vehicle.dt
                raise InputError(f"loop rate {self.rate_hz:g} Hz must divide the model rate "
                                 f"{model_hz:g} Hz (e.g. {model_hz:g}, {model_hz / 2:g}, "
                                 f"{model_hz / 4:g}, {model_hz / 5:g})")
            self.steps_per_tick = int(round(steps))
            # the first model step loads the compiled kernels (~0.5 s): take it before the
            # real-time clock starts, then put the model back at rest at the origin
            self.vehicle.advance(1)
            self.vehicle.reboot()
        else:
            self.steps_per_tick = 0
            self.vehicle.release_clock()  # a board (or the emulator) runs on its own clock
            self.vehicle.status()  # wait for the board's first status here, not in the loop

    # --- vehicle side ------------------------------------------------------------------------
    def _new_modes(self, params):
        """ArduSub's modes over an autopilot designed on ``params`` (sim.control.pilot_modes)."""

        return ArduSubModes(Autopilot(params, self._chart))

    def _apply_vehicle_params(self, params) -> None:
        """PARAM_SET on a coefficient: the in-process model takes the new set at once (with
        its current), and the autopilot is designed again on it, in the same mode."""
        model = self.vehicle.model  # a writable coefficient table only with a model
        model.set_params(params)
        self.pilot.servo_range_deg = params.servo_range_deg
        mode = self.modes.custom_mode
        self.modes = self._new_modes(params)
        self.modes.set_mode(mode, self.vehicle.state, self.vehicle.time)
        self._sent_command = None  # re-send: the command is packed against the parameters

    def prearm_failure(self) -> str | None:
        """The first failing pre-arm check ("PreArm: ..."), or None (sim.operator.failsafe)."""

        silent = self.vehicle.silent_s()
        fresh = silent is not None and silent <= STALE_AFTER_S
        problem = None
        if not fresh:
            problem = "no status yet" if silent is None else f"silent {silent:.1f} s"
        mode_problem = None
        if self.modes.mode != "MANUAL":
            mode_problem = self.modes.problem(self.modes.mode, self.vehicle.estimate())
        # the board's status bits and BOARD_INFO flag (protocols.client.vehicle); None: not said
        driver_ok, calibrated = self.vehicle.servo_health()
        return prearm_failure(ArmingInputs(fresh, problem, self.vehicle.health(), mode_problem,
                                           self.health.batt_low_volt, driver_ok, calibrated),
                              int(self.arming.check))

    def arm(self) -> bool:
        """Arm after the pre-arm checks; a refusal is said in a STATUSTEXT and returns False
        (:attr:`arm_refused` keeps the reason for the COMMAND_ACK)."""
        self.arm_refused = self.prearm_failure()
        if self.arm_refused is not None:
            self.statustext(core.SEVERITY_CRITICAL, self.arm_refused)
            return False
        try:
            ok = bool(self.vehicle.arm())
        except InputError as exc:  # a board that does not answer: refused, loop goes on
            self._vehicle_problem(exc)
            ok = False
        self.armed = ok
        self.surfacing = False
        self._armed_at = time.monotonic()
        self._sent_command = None  # the vehicle goes flat on arming: send the sticks again
        if ok:
            self.statustext(core.SEVERITY_INFO, "Armed")
        return ok

    def _follow_board_arming(self) -> None:
        """The arming a ground station sees is the board's last fresh one: a board that
        disarmed itself (a restart, a failsafe) is shown disarmed, and nothing re-arms it.
        A status older than our arm (its first half second) does not count."""
        if not self.armed or time.monotonic() - self._armed_at < 0.5:
            return
        link = self.vehicle.link_state()
        if link.armed is False:
            self.armed = False
            self.motor_test = None
            self._sent_command = None
            self.mapper.neutral()
            self.statustext(core.SEVERITY_WARNING,
                            f"Disarmed by the board ({link.failsafe or 'status'})")

    def _vehicle_problem(self, exc: Exception) -> None:
        """A vehicle call failed (a board link timing out): say so once, keep serving."""
        self.stats.vehicle_errors += 1
        text = f"Vehicle: {exc}"
        if text != self._last_vehicle_problem:
            self._last_vehicle_problem = text
            self.statustext(core.SEVERITY_WARNING, text)

    def disarm(self, why: str = "Disarmed") -> None:
        self.motor_test = None
        try:
            self.vehicle.disarm()
        except InputError as exc:
            self._vehicle_problem(exc)
        self.armed = False
        self._sent_command = None
        self.statustext(core.SEVERITY_INFO, why)

    def all_stop(self) -> None:
        self.motor_test = None
        try:
            self.vehicle.all_stop()
        except InputError as exc:
            self._vehicle_problem(exc)
        self.armed = False
        self._sent_command = None

    def _body_rates(self) -> tuple[float, float]:
        s = self.vehicle.state
        return float(s[IU]), float(s[IR])  # u, r in the model frame

    def _push_command(self) -> None:
        if self.motor_test is not None:
            return  # the servos follow the motor test's set-points, not the sticks
        command = None
        if self.armed and self.surfacing:
            command = self._surface_command()
            if command is None:
                return
        elif self.armed and self.modes.mode != "MANUAL":
            # an assisted mode: the autopilot's command (disarmed, the sticks' flat fins); a
            # mode whose source went stale falls back to MANUAL with neutral sticks
            est = self.vehicle.estimate()
            command = self.modes.command(self.vehicle.time, est.mean, est)
            if self.modes.dropped is not None:
                why, self.modes.dropped = self.modes.dropped, None
                self.mapper.neutral()
                self.statustext(core.SEVERITY_WARNING, why)
        if command is None:
            command = self._gcs_wave_command() or self.mapper.command()
        if command == self._sent_command:
            return
        try:
            self.vehicle.set_command(command)
            self._command_error = None
        except InputError as exc:  # e.g. a PILOT_* setting the servos cannot follow
            if str(exc) != self._command_error:
                self._command_error = str(exc)
                self.statustext(core.SEVERITY_WARNING, f"Command refused: {exc}")
        self._sent_command = command

    def _surface_command(self):
        """The "surface" action (sim.operator.failsafe.surface_command): climb while the measured
        depth says we are under; at the surface, or with no depth to tell, flat fins and
        disarm."""

        est = self.vehicle.estimate()
        # the in-process model's depth is its truth: never stale
        depth = -float(est.mean[IZ]) if est.fresh("depth") or self.vehicle.model is not None \
            else None
        command = surface_command(depth)
        if command is None:
            self.surfacing = False
            self.disarm("Surface: " + ("at the surface" if depth is not None
                                       else "no depth measured") + ", disarmed")
        return command

    def _health_tick(self, now: float) -> None:
        """The vehicle failsafes of this tick (sim.operator.failsafe.HealthFailsafes)."""

        try:
            health = self.vehicle.health()
        except InputError as exc:
            self._vehicle_problem(exc)
            return
        self._health_now = health
        est = self.vehicle.estimate()
        tilt = tilt_error_deg(float(est.mean[IPHI]), float(est.mean[ITHETA])) if (
            est.valid(IPHI) and est.valid(ITHETA)) else None
        depth_fresh = None if est.ages_s.get("depth") is None else est.fresh("depth")
        if self.vehicle.model is not None:
            depth_fresh = None  # the in-process model's depth is its truth, never lost
        self._failsafe_events(self.health_failsafes.tick(
            now, health, self.armed, tilt, self.armed and self.modes.mode != "MANUAL",
            depth_fresh))

    # --- failsafe events ------------------------------------------------------------------
    def _failsafe_events(self, events) -> None:
        for ev in events:
            if ev.action == "surface" and self.armed:
                self.statustext(ev.severity, ev.text)
                self.statustext(core.SEVERITY_CRITICAL, "Failsafe: surfacing")
                self.surfacing = True
                self.modes.set_mode(19, self.vehicle.state, self.vehicle.time)  # MANUAL
                self._sent_command = None
                self._push_command()
                continue
            if ev.action in ("neutral", "disarm"):
                self.mapper.neutral()
                self._mode_sticks(0, 0, 500, 0)  # an assisted mode then holds where it is
                self._push_command()
            if ev.action == "disarm" and self.armed:
                self.disarm("Disarmed by failsafe")
            if ev.action == "stop":
                self.all_stop()
            self.statustext(ev.severity, ev.text)

    def statustext(self, severity: int, text: str) -> None:
        self.events.append((self.clock(), text))
        if self.on_event is not None:
            self.on_event(text)
        data = text.encode("ascii", "replace")
        if len(data) <= 50:
            self.mav.statustext_send(severity, data)
            return
        # MAVLink 2 chunking: one id, numbered 50-byte pieces (MAVProxy and QGC rejoin them)
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        for seq, start in enumerate(range(0, min(len(data), 50 * 255), 50)):
            self.mav.statustext_send(severity, data[start:start + 50], self._statustext_id, seq)

    # --- GCS input ------------------------------------------------------------------------
    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, self.system_id) and (
            target_component is None or target_component in (0, self.component_id))
        if not ok:
            self.stats.ignored_targets += 1
        return ok

    def poll(self, timeout_s: float = 0.0) -> None:
        """Wait up to ``timeout_s`` for GCS input and handle all of it."""
        if timeout_s > 0:
            try:
                ready, _, _ = select.select(self.link.fds(), [], [], timeout_s)
            except (OSError, ValueError):
                time.sleep(timeout_s)
                return
            if not ready:
                return
        for data in self.link.read():
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # pymavlink raises on some malformed input even when robust
                self.stats.bad_frames += 1
                continue
            for msg in msgs:
                if self.tlog is not None and msg.get_type() != "BAD_DATA":
                    self.tlog.write(msg.get_msgbuf())
                self.handle(msg)

    def handle(self, msg) -> None:
        name = msg.get_type()
        if name == "BAD_DATA":
            self.stats.bad_frames += 1
            return
        self.stats.frames_received += 1
        now = self.clock()
        if name == "HEARTBEAT":
            if msg.type == MAV_TYPE_GCS:
                self._failsafe_events(self.failsafe.gcs_heartbeat(now))
        elif name == "MANUAL_CONTROL":
            if msg.target != self.system_id:  # as ArduSub: only input addressed to us drives
                self.stats.ignored_targets += 1
                return
            self._gcs_wave = None  # the pilot's sticks take over from a direct fin command
            self.stats.manual_controls += 1
            sample = core.input_from_manual_control(msg.x, msg.y, msg.z, msg.r, msg.buttons)
            self._pilot_sample(sample, now)
        elif name == "RC_CHANNELS_OVERRIDE":
            if msg.target_system != self.system_id:  # pilot input: never from a broadcast
                self.stats.ignored_targets += 1
                return
            self._gcs_wave = None  # the pilot's sticks take over from a direct fin command
            channels = [getattr(msg, f"chan{i}_raw") for i in range(1, 9)]
            self._pilot_sample(core.input_from_rc_override(channels, self.mapper.last), now)
        elif name == "SQUID_FIN_WAVE":
            # fins move only for a frame addressed to us, never for a broadcast
            if msg.target_system == self.system_id and msg.target_component in (0, self.component_id):
                self._gcs_fin_wave(msg, now)
            else:
                self.stats.ignored_targets += 1
        elif name == "COMMAND_LONG":
            if not self._for_us(msg.target_system, msg.target_component):
                return
            if msg.command == MAV_CMD_DO_MOTOR_TEST and self.motor_test is None and (
                    self._gcs_wave_command() is not None):
                # the motor test's "sticks centred" looks at the sticks; a GCS wave swims too
                self._motor_test_refusal("Motor test: fins swimming (SQUID_FIN_WAVE), stop "
                                         "the waves")
                self._ack(msg.command, MAV_RESULT_DENIED)
            else:
                self._command_long(msg)
        elif name == "SET_MODE":
            if self._for_us(msg.target_system):
                self._set_mode(msg.custom_mode)
        elif name == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_us(msg.target_system, msg.target_component):
                self._position_target(msg)
        elif name == "REQUEST_DATA_STREAM":
            if self._for_us(msg.target_system, msg.target_component):
                self._request_data_stream(msg.req_stream_id, msg.req_message_rate, msg.start_stop)
        elif name == "PARAM_REQUEST_LIST":
            if self._for_us(msg.target_system, msg.target_component):
                for entry in self.param_table.entries():
                    self._send_param(entry)
        elif name == "PARAM_REQUEST_READ":
            if self._for_us(msg.target_system, msg.target_component):
                entry = self.param_table.entry(msg.param_index if msg.param_index >= 0 else msg.param_id)
                if entry is not None:
                    self._send_param(entry)
        elif name == "PARAM_SET":
            if self._for_us(msg.target_system, msg.target_component):
                entry, problem = self.param_table.set(msg.param_id, float(msg.param_value))
                if entry is not None:
                    self._send_param(entry)  # the value now in force: the GCS's acknowledgement
                if problem:
                    self.statustext(core.SEVERITY_WARNING, problem)
        elif name == "FILE_TRANSFER_PROTOCOL":
            if self._for_us(msg.target_system, msg.target_component):
                self._ftp_nak(msg)
        elif name == "MISSION_REQUEST_LIST":
            if self._for_us(msg.target_system, msg.target_component):
                # no missions on a manual vehicle; answering stops a GCS from retrying
                self.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                            getattr(msg, "mission_type", 0))

    # A direct fin command from the GCS (our SQUID_FIN_WAVE, e.g. a script flying an
    # excitation plan): (FinCommand, clock time received, the arming it was given in)
    _gcs_wave: tuple | None = None
    _gcs_wave_refused: str | None = None  # the last refusal said (not repeated at 20 Hz)

    def _gcs_fin_wave(self, msg, now: float) -> None:
        """SQUID_FIN_WAVE from the GCS: the fins' wave itself, taken only armed, in MANUAL
        (not surfacing, no motor test) and inside the board's own command envelope
        (``sim.model.envelope``, the limits ``protocols.board.core`` refuses a frame by). It is pilot
        input: it feeds the pilot-input failsafe and lasts FS_PILOT_TIMEOUT after it came
        (:meth:`_gcs_wave_command`), so fins go flat when the GCS stops; sticks
        (MANUAL_CONTROL / RC_CHANNELS_OVERRIDE) take over from it. A refused one is said in
        a STATUSTEXT once per reason."""

        wave = FinWaveSet(float(msg.right_freq), float(msg.right_amplitude),
                          float(msg.right_center), float(msg.right_wave_number),
                          float(msg.left_freq), float(msg.left_amplitude),
                          float(msg.left_center), float(msg.left_wave_number))
        env = envelope_for(self.param_table.params)
        if not self.armed:
            problem = "disarmed"
        elif self.modes.mode != "MANUAL" or self.surfacing or self.motor_test is not None:
            problem = ("surfacing" if self.surfacing else "a motor test runs"
                       if self.motor_test is not None else
                       f"mode {self.modes.mode}: fin waves are flown in MANUAL only")
        else:
            problem = wave.problem() or env.wave_problem(
                "right", wave.right_freq_hz, wave.right_amplitude_deg, wave.right_center_deg,
                wave.right_wave_number) or env.wave_problem(
                "left", wave.left_freq_hz, wave.left_amplitude_deg, wave.left_center_deg,
                wave.left_wave_number)
        if problem is not None:
            if problem != self._gcs_wave_refused:
                self._gcs_wave_refused = problem
                self.statustext(core.SEVERITY_WARNING, f"SQUID_FIN_WAVE ignored: {problem}")
            return
        self._gcs_wave_refused = None
        self.mapper.neutral()  # when the wave ends, the sticks' old input must not come back
        self._gcs_wave = (wave.to_fin_command(), now, self._armed_at)
        self._failsafe_events(self.failsafe.pilot_input(now))
        self._push_command()

    def _gcs_wave_command(self):
        """The GCS's fin command while it holds: armed in the arming it came in, MANUAL, not
        surfacing, and younger than the pilot-input timeout; otherwise None (and forgotten)."""
        held = self._gcs_wave
        if held is None:
            return None
        command, received, armed_at = held
        if (not self.armed or armed_at != self._armed_at or self.modes.mode != "MANUAL"
                or self.surfacing or self.clock() - received > self.failsafe.pilot_timeout_s):
            self._gcs_wave = None
            return None
        return command

    def _ftp_nak(self, msg) -> None:
        """No MAVLink FTP here: refuse at once.  MAVProxy (and QGC for ArduPilot) first try to
        fetch parameters as the file @PARAM/param.pck; a NAK sends them straight to
        PARAM_REQUEST_LIST instead of waiting out their FTP timeouts (~10 s)."""
        req = bytes(msg.payload)
        if len(req) < 12:
            return
        seq = int.from_bytes(req[0:2], "little")
        session, opcode = req[2], req[3]
        error = 10 if opcode == 4 else 7  # OpenFileRO: FileNotFound; else UnknownCommand
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        reply[2], reply[3], reply[4], reply[5] = session, 129, 1, opcode  # 129: NAK, size 1
        reply[12] = error
        self.mav.file_transfer_protocol_send(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                             list(reply))

    def _pilot_sample(self, sample: core.PilotInput, now: float) -> None:
        self._mode_sticks(sample.x, sample.y, sample.z, sample.r)  # an assisted mode's sticks
        u, r = self._body_rates()
        for action in self.mapper.input(sample, self.vehicle.time, u, r):
            if action == "arm":
                self.arm()
            elif action == "disarm" and self.armed:
                self.disarm()
        self._failsafe_events(self.failsafe.pilot_input(now))
        self._push_command()

    # --- ArduSub modes (sim.control.pilot_modes) ------------------------------------------------------
    def _set_mode(self, custom_mode: int) -> bool:
        est = self.vehicle.estimate()
        problem = self.modes.set_mode(int(custom_mode), est.mean, self.vehicle.time, est)
        if problem is not None:
            self.statustext(core.SEVERITY_WARNING, problem)
            return False
        self._sent_command = None
        self.statustext(core.SEVERITY_INFO, f"Mode {self.modes.mode}")
        return True

    def _mode_sticks(self, x: int, y: int, z: int, r: int) -> None:
        """MANUAL_CONTROL's axes (x, y, r ±1000, z 0..1000 with 500 neutral) as the modes'
        sticks (ArduSub's meaning in each mode)."""

        def axis(value, centre=0.0, span=1000.0):
            return 0.0 if value in (None, 0x7FFF) else (float(value) - centre) / span

        self.modes.sticks(Sticks(axis(x), axis(y), axis(z, 500.0, 500.0), axis(r)))

    def _position_target(self, msg) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: GUIDED's point (the position fields; a type mask that
        ignores the position is not a point to go to)."""
        if msg.coordinate_frame != MAV_FRAME_LOCAL_NED or msg.type_mask & 0b111:
            self.statustext(core.SEVERITY_WARNING,
                            "Position target: LOCAL_NED positions only")
            return
        problem = self.modes.go_to(msg.x, msg.y, msg.z, self.vehicle.estimate().mean,
                                   self.vehicle.time)
        if problem is not None:
            self.statustext(core.SEVERITY_WARNING, problem)
        else:
            self._sent_command = None
            self.statustext(core.SEVERITY_INFO, f"Guided to N {msg.x:.2f} E {msg.y:.2f} "
                                                f"D {msg.z:.2f}")

    def _ack(self, command: int, result: int) -> None:
        self.mav.command_ack_send(command, result)

    def _command_long(self, msg) -> None:
        cmd = msg.command
        if cmd == MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1.0:
                if self.armed:
                    self._ack(cmd, MAV_RESULT_ACCEPTED)
                    return
                ok = self.arm()
                self._ack(cmd, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
                          if self.arm_refused else MAV_RESULT_FAILED)
            elif msg.param1 == 0.0:
                self.disarm()
                self._ack(cmd, MAV_RESULT_ACCEPTED)
            else:
                self._ack(cmd, MAV_RESULT_DENIED)
        elif cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
            name = self._message_name(msg.param1)
            if name is None:
                self._ack(cmd, MAV_RESULT_UNSUPPORTED)
                return
            interval_us = msg.param2
            if interval_us < 0:
                self.intervals[name] = None
            elif interval_us == 0:
                self.intervals[name] = DEFAULT_INTERVALS[name]
            else:
                self.intervals[name] = max(interval_us / 1e6, 1.0 / MAX_RATE_HZ)
            self._due.pop(name, None)
            self._ack(cmd, MAV_RESULT_ACCEPTED)
        elif cmd == MAV_CMD_GET_MESSAGE_INTERVAL:
            name = self._message_name(msg.param1)
            if name is None:
                self.mav.message_interval_send(int(msg.param1), 0)
            else:
                iv = self.intervals[name]
                self.mav.message_interval_send(int(msg.param1), -1 if iv is None else int(iv * 1e6))
            self._ack(cmd, MAV_RESULT_ACCEPTED)
        elif cmd in (MAV_CMD_REQUEST_MESSAGE, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = MSG_AUTOPILOT_VERSION if cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES else int(msg.param1)
            if msg_id == MSG_AUTOPILOT_VERSION:
                self._ack(cmd, MAV_RESULT_ACCEPTED)
                self._send_autopilot_version()
            elif msg_id == MSG_HOME_POSITION:
                self._ack(cmd, MAV_RESULT_ACCEPTED)
                self._send_home_position()
            elif (name := self._message_name(msg_id)) is not None:
                self._ack(cmd, MAV_RESULT_ACCEPTED)
                self._send(name, self.clock())
            else:
                self._ack(cmd, MAV_RESULT_UNSUPPORTED)
        elif cmd == MAV_CMD_GET_HOME_POSITION:  # deprecated, still sent by older GCSs
            self._ack(cmd, MAV_RESULT_ACCEPTED)
            self._send_home_position()
        elif cmd == MAV_CMD_DO_SET_MODE:
            ok = self._set_mode(int(msg.param2))
            self._ack(cmd, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED)
        elif cmd == MAV_CMD_DO_MOTOR_TEST:
            problem = self._motor_test_command(msg)
            if problem is not None:
                self._motor_test_refusal(problem)
            self._ack(cmd, MAV_RESULT_ACCEPTED if problem is None else MAV_RESULT_DENIED)
        else:
            self._ack(cmd, MAV_RESULT_UNSUPPORTED)

    # --- MAV_CMD_DO_MOTOR_TEST (ArduSub's motors.cpp) -----------------------------------------
    def _motor_test_start_problem(self, now: float) -> str | None:
        """Why a motor test may not start now (ArduSub's init_motor_test, and ours)."""
        if now < self._motor_test_timed_out_at + self.motor_test_cooldown_s:
            return f"{self.motor_test_cooldown_s:g} second cooldown required after motor test"
        if not self.vehicle.has_servos:
            return "Motor test: the simulator has no servos"
        if not self.armed:
            return "Arm motors before testing motors."
        if self.surfacing:
            return "Motor test: not while surfacing"
        if self.modes.mode != "MANUAL":
            return f"Motor test: MANUAL only, mode is {self.modes.mode}"
        command = self.mapper.command()
        if command.right.freq_hz != 0.0 or command.left.freq_hz != 0.0:
            return "Motor test: fins swimming, centre the sticks"
        return None

    def motor_test_angle(self, output: float, throttle_type: float, value: float,
                         test_type: float = MOTOR_TEST_ORDER_BOARD) -> tuple[int, float]:
        """(servo index 0-35, angle in degrees) for a DO_MOTOR_TEST's parameters, or
        InputError saying why not.  1100..1900 µs (0..100 %, ArduSub's radio min..max) span
        ±board servo-test's largest amplitude (30°), 1500 µs / 50 % neutral."""

        if test_type not in (MOTOR_TEST_ORDER_DEFAULT, MOTOR_TEST_ORDER_BOARD):
            raise InputError(f"bad test type {test_type:.2f}")
        if not (math.isfinite(output) and output == round(output)):
            raise InputError(f"Motor test: output {output:g} is not a number 1-36")
        number = int(output)
        if number in (37, 38):
            raise InputError("Motor test: no ballast piston test (board servo-test)")
        if not 1 <= number <= MOTOR_TEST_OUTPUTS:
            raise InputError(f"Motor test: no output {number} (1-{MOTOR_TEST_OUTPUTS})")
        if not math.isfinite(value):
            raise InputError("Motor test: throttle must be finite")
        if throttle_type == MOTOR_TEST_THROTTLE_PERCENT:
            if not 0.0 <= value <= 100.0:
                raise InputError(f"Motor test: {value:g}% outside 0-100%")
            pwm = MOTOR_TEST_PWM_MIN + value * 0.01 * (MOTOR_TEST_PWM_MAX - MOTOR_TEST_PWM_MIN)
        elif throttle_type == MOTOR_TEST_THROTTLE_PWM:
            if not MOTOR_TEST_PWM_MIN <= value <= MOTOR_TEST_PWM_MAX:
                raise InputError(f"Motor test: PWM {value:g} outside "
                                 f"{MOTOR_TEST_PWM_MIN:g}-{MOTOR_TEST_PWM_MAX:g}")
            pwm = value
        else:
            raise InputError(f"bad throttle type {throttle_type:.2f}")
        half = 0.5 * (MOTOR_TEST_PWM_MAX - MOTOR_TEST_PWM_MIN)
        angle = (pwm - PWM_CENTER_US) / half * SAFE_AMPLITUDE_DEG
        params = self.param_table.params
        caudal = number > 34
        limit = float(params.caudal_range_deg if caudal else params.servo_range_deg)
        if abs(angle) > limit:
            raise InputError(f"Motor test: {angle:+.1f} deg beyond the "
                             f"{'caudal' if caudal else 'servo'} range {limit:g}")
        return number - 1, angle

    def _motor_test_command(self, msg) -> str | None:
        """One DO_MOTOR_TEST: start or keep the test, or why not (None: accepted).  A bad
        command during a test ends it: output neutral, disarmed."""
        now = self.clock()
        if self.motor_test is None:
            problem = self._motor_test_start_problem(now)
            if problem is not None:
                return problem
        try:
            index, angle = self.motor_test_angle(msg.param1, msg.param2, msg.param3, msg.param6)
        except InputError as exc:
            if self.motor_test is not None:
                self._end_motor_test(f"Motor test stopped: {exc}"[:50], timed_out=False)
            return str(exc)

        angles = [0] * m.N_SERVOS  # every other servo at neutral, as ArduSub's output_min
        angles[index] = int(round(angle * 100.0))
        try:
            self.vehicle.set_ray_setpoints(m.RaySetpoints(tuple(angles), m.ALL_SERVOS_MASK))
        except InputError as exc:
            self._end_motor_test("Motor test stopped: vehicle refused", timed_out=False)
            return f"Motor test: {exc}"[:50]
        started = self.motor_test is None or self.motor_test.index != index
        if started:
            self.motor_test = _MotorTest(index, angle, now, now)
            self.statustext(core.SEVERITY_INFO, f"Motor test: output {index + 1} {angle:+.1f} deg")
        else:
            self.motor_test.angle_deg, self.motor_test.last_s = angle, now
        self._motor_test_refused = None
        # the operator is at the station commanding an output: that is pilot input
        self._failsafe_events(self.failsafe.pilot_input(now))
        return None

    def _motor_test_refusal(self, problem: str) -> None:
        """Say why, once: a station resending at 2+ Hz hears a reason again only when it
        changes or 2 s on (ArduSub goes silent for 2 s after a failed start)."""
        now = self.clock()
        last = self._motor_test_refused
        if last is None or last[0] != problem or now - last[1] >= 2.0:
            self._motor_test_refused = (problem, now)
            self.statustext(core.SEVERITY_WARNING, problem)

    def _end_motor_test(self, why: str, timed_out: bool) -> None:
        """The tested output back at neutral, then disarmed (ArduSub disarms at the end)."""

        self.motor_test = None
        if timed_out:
            self._motor_test_timed_out_at = self.clock()
        try:
            self.vehicle.set_ray_setpoints(m.RaySetpoints((0,) * m.N_SERVOS, m.ALL_SERVOS_MASK))
        except InputError as exc:
            self._vehicle_problem(exc)
        self.disarm(why)

    def _motor_test_tick(self, now: float) -> None:
        """ArduSub's verify_motor_test: 0.5 s without a DO_MOTOR_TEST ends the test.  A
        board that clipped the output to its calibration ends it too."""
        test = self.motor_test
        if test is None:
            return
        if now - test.last_s > MOTOR_TEST_KEEPALIVE_S:
            self._end_motor_test("Motor test timed out!", timed_out=True)
            return
        if now - test.started_s > 0.2:  # statuses from before the set-points do not count

            status = self.vehicle.status(timeout=0.0)
            if status is not None and status.faults & m.Fault.RANGE_CLIPPED:
                self._end_motor_test(f"Motor test: output {test.index + 1} beyond its "
                                     "calibration", timed_out=False)

    def _message_name(self, msg_id: float) -> str | None:
        cls = self.d.mavlink_map.get(int(msg_id))
        name = getattr(cls, "msgname", None) if cls is not None else None
        return name if name in DEFAULT_INTERVALS else None

    def _request_data_stream(self, stream_id: int, rate_hz: int, start: int) -> None:
        names = [n for s in DATA_STREAMS.values() for n in s] if stream_id == 0 else DATA_STREAMS.get(stream_id, ())
        for name in names:
            if start == 0 or rate_hz <= 0:
                self.intervals[name] = None
            else:
                self.intervals[name] = 1.0 / min(float(rate_hz), MAX_RATE_HZ)
            self._due.pop(name, None)

    # --- telemetry ------------------------------------------------------------------------
    def _send_param(self, entry) -> None:
        self.mav.param_value_send(entry.param_id.encode("ascii"), entry.value, entry.param_type,
                                  len(self.param_table), entry.index)

    def _send_autopilot_version(self) -> None:
        from importlib.metadata import PackageNotFoundError, version

        try:  # the distribution's version (protocols must not import the squidctl package)
            parts = [int(x) for x in version("squidctl").split(".")[:3]]
        except (PackageNotFoundError, ValueError):
            parts = [0, 0, 0]
        parts += [0] * (3 - len(parts))
        # MAVLink's encoding: major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE_DEV
        sw = parts[0] << 24 | parts[1] << 16 | parts[2] << 8
        self.mav.autopilot_version_send(CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                        0, 0, 0)

    def _send_home_position(self) -> None:
        """HOME_POSITION: where GLOBAL_POSITION_INT counts from (the local origin)."""
        lat, lon, alt = self.home
        self.mav.home_position_send(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                    int(round(alt * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                    0.0, 0.0, 0.0)

    def _time_boot_ms(self) -> int:
        return int(round(self.vehicle.time * 1000)) & 0xFFFFFFFF

    def _send(self, name: str, now: float) -> None:
        try:
            getattr(self, "_tx_" + name.lower())(now)
        except _NotSent:  # nothing measured to say: the message is left out, quietly
            return
        except InputError as exc:  # a board's status late: skip this one, not the loop
            self._vehicle_problem(exc)
            return
        self.stats.sent[name] = self.stats.sent.get(name, 0) + 1

    def _tx_heartbeat(self, now: float) -> None:
        base = MODE_FLAG_CUSTOM | MODE_FLAG_MANUAL_INPUT | (MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        mode = self.modes.mode
        if mode != "MANUAL":
            base |= MODE_FLAG_STABILIZE
        if mode == "GUIDED":
            base |= MODE_FLAG_GUIDED
        state = (MAV_STATE_CRITICAL if (self.failsafe.active or self.health_failsafes.active)
                 and self.armed
                 else MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY)
        self.mav.heartbeat_send(MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                self.modes.custom_mode, state, 3)

    def _sensor_bits(self, est) -> tuple[int, int]:
        """(present, healthy) SYS_STATUS bits: the sensors the vehicle has shown it has (a
        source that ever measured), healthy while fresh; motors and the pilot's input."""
        present = SENSOR_MOTORS | SENSOR_RC
        healthy = present
        for source, bits in (("attitude", SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG),
                             ("depth", SENSOR_PRESSURE)):
            if est.ages_s.get(source) is not None:
                present |= bits
                if est.fresh(source):
                    healthy |= bits
        return present, healthy

    def _tx_sys_status(self, now: float) -> None:
        status = self.vehicle.status(timeout=0.0)  # never stall the loop; stale raises
        present, healthy = self._sensor_bits(self.vehicle.estimate())
        health = (healthy | SENSOR_GEOFENCE) & ~(SENSOR_RC if self.failsafe.pilot_lost else 0)
        volts = status.supply_voltage_v
        current_ca, remaining = -1, -1
        battery = self._health_now
        if battery is not None and battery.has_battery:  # the battery monitor's, as ArduSub
            present |= SENSOR_BATTERY
            if not self.health_failsafes.active & {"battery_low", "battery_critical"}:
                health |= SENSOR_BATTERY
            volts = battery.voltage_v
            if battery.current_a is not None:
                current_ca = int(round(battery.current_a * 100))
            if battery.remaining_pct is not None:
                remaining = battery.remaining_pct
        received = max(self.stats.frames_received + self.stats.bad_frames, 1)
        self.mav.sys_status_send(present, present, health, min(self.load_permille, 1000),
                                 0xFFFF if volts is None else int(round(volts * 1000)),
                                 current_ca, remaining,
                                 min(int(10000 * self.stats.bad_frames / received), 10000),
                                 min(self.stats.bad_frames, 0xFFFF), 0, 0, 0, 0)

    def _tx_battery_status(self, now: float) -> None:
        """BATTERY_STATUS as ArduPilot sends it, from the board's battery monitor."""
        h = self._health_now
        if h is None or not h.has_battery:
            raise _NotSent("no battery monitor: BATTERY_STATUS not sent")
        cells = [min(int(round(h.voltage_v * 1000)), 65534)] + [0xFFFF] * 9
        self.mav.battery_status_send(
            0, 1, 3, 0x7FFF, cells,  # id 0, MAV_BATTERY_FUNCTION_ALL, TYPE_LIPO, temp unknown
            -1 if h.current_a is None else int(round(h.current_a * 100)),
            -1 if h.consumed_mah is None else int(round(h.consumed_mah)), -1,
            -1 if h.remaining_pct is None else h.remaining_pct)

    def _estimate(self):
        """The estimate now; a silent board's is not now (LinkLostError: nothing is sent)."""
        silent = self.vehicle.silent_s()
        if silent is None or silent > STALE_AFTER_S:  # a silent board's last state is not now
            raise LinkLostError("no state from the board" if silent is None else
                                f"the board stopped answering {silent:.1f} s ago")
        return self.vehicle.estimate()

    def _ned(self, *needs: str):
        """(attitude, position) in NED of the estimate, if it has every component of
        ``needs`` (``sim.core.states`` names); otherwise InputError: that message is not sent --
        a board that measures nothing of it has nothing to say (never a made-up zero)."""
        est = self._estimate()
        for name in needs:
            if not est.valid(name):
                raise _NotSent(f"the estimate has no {name}: not sent")
        return sim_to_ned(est.mean), est

    def _position_known(self, est) -> bool:
        return est.fresh("position") and est.valid("X")

    def _tx_attitude(self, now: float) -> None:
        (att, _), _ = self._ned("phi", "theta", "psi", "p", "q", "r")
        self.mav.attitude_send(self._time_boot_ms(), *att)

    def _tx_local_position_ned(self, now: float) -> None:
        (_, pos), est = self._ned("X", "Y", "Z", "u", "v", "w", "phi", "theta", "psi")
        if not self._position_known(est):
            raise _NotSent("no position source: LOCAL_POSITION_NED not sent")
        self.mav.local_position_ned_send(self._time_boot_ms(), *pos)

    def _tx_global_position_int(self, now: float) -> None:
        """Depth as ArduSub sends it (relative_alt, mm, negative below the surface) whenever
        it is measured; latitude/longitude only with a position source (else 0, as ArduPilot
        sends an unknown location), velocities where estimated, heading where measured."""
        (att, (x, y, z, vx, vy, vz)), est = self._ned("Z")
        lat = lon = 0.0
        alt = self.home[2] - z
        if self._position_known(est):
            lat, lon, alt = ned_to_global(self.home, x, y, z)
        velocity = est.valid("u") and est.valid("phi")
        hdg = int(round(math.degrees(att[2]) * 100)) % 36000 if est.valid("psi") else 0xFFFF
        self.mav.global_position_int_send(self._time_boot_ms(), int(round(lat * 1e7)),
                                          int(round(lon * 1e7)), int(round(alt * 1000)),
                                          int(round(-z * 1000)),
                                          _i16(vx * 100) if velocity else 0,
                                          _i16(vy * 100) if velocity else 0,
                                          _i16(vz * 100) if velocity else 0, hdg)

    def _tx_vfr_hud(self, now: float) -> None:
        (att, (x, y, z, vx, vy, vz)), est = self._ned("Z", "psi")
        speed = math.hypot(vx, vy) if est.valid("u") else 0.0
        heading = int(round(math.degrees(att[2]))) % 360
        cmd = self._sent_command
        throttle = 0
        if cmd is not None and self.armed and self.pilot.max_freq_hz > 0:
            mean = (abs(cmd.right.freq_hz) + abs(cmd.left.freq_hz)) / 2
            throttle = int(round(min(100.0, 100.0 * mean / self.pilot.max_freq_hz)))
        # ArduSub reports depth as a negative altitude
        climb = -vz if est.valid("w") else 0.0
        self.mav.vfr_hud_send(speed, speed, heading, throttle, -z, climb)

    def _tx_scaled_pressure(self, now: float) -> None:
        """The pressure sensor's reading as the board sent it (an in-process model: its
        depth as the MS5837 would read it)."""
        reading = self.vehicle.pressure_reading()
        if reading is None:
            raise _NotSent("no pressure sensor: SCALED_PRESSURE not sent")
        press_abs, press_diff, temperature_cdeg = reading
        self.mav.scaled_pressure_send(self._time_boot_ms(), press_abs, press_diff,
                                      int(temperature_cdeg))

    def _tx_ekf_status_report(self, now: float) -> None:
        """The estimator's health as ArduPilot reports its EKF's: the flags of what it has,
        and σ over the σ each mode accepts (ArduPilot's test ratios: < 1 is good)."""

        est = self._estimate()
        flags = 0
        if est.valid("phi"):
            flags |= EKF_ATTITUDE
        if est.valid("u"):
            flags |= EKF_VELOCITY_HORIZ
        if est.valid("w"):
            flags |= EKF_VELOCITY_VERT
        if est.valid("Z"):
            flags |= EKF_POS_VERT_ABS
        if self._position_known(est):
            flags |= EKF_POS_HORIZ_REL | EKF_POS_HORIZ_ABS
        elif est.valid("X"):
            flags |= EKF_PRED_POS_HORIZ_REL  # dead reckoning only
        if not flags:
            flags = EKF_UNINITIALIZED

        def ratio(value: float, limit: float) -> float:
            return float(min(value / limit, 100.0)) if math.isfinite(value) else 100.0

        # EKF_STATUS_REPORT is ardupilotmega.xml's, not common's (our dialect's base): its
        # generated class packs itself with its own CRC extra on our link
        from pymavlink.dialects.v20 import ardupilotmega

        self.mav.send(ardupilotmega.MAVLink_ekf_status_report_message(
            flags, ratio(est.sigma_of("u"), SPEED_SIGMA_MAX_M_S),
            ratio(max(est.sigma_of("X"), est.sigma_of("Y")), POSITION_SIGMA_MAX_M),
            ratio(est.sigma_of("Z"), DEPTH_SIGMA_MAX_M),
            ratio(est.sigma_of("psi"), HEADING_SIGMA_MAX_RAD), 0.0))

    def ray_angles_deg(self) -> list[float]:
        """The 34 ray angles (right fin rays 1-17, left 1-17) and both caudal servos, now
        (during a motor test: its set-points, every other servo at neutral)."""

        test = self.motor_test
        if test is not None:
            angles = [0.0] * MOTOR_TEST_OUTPUTS
            angles[test.index] = test.angle_deg
            return angles

        status = self.vehicle.status(timeout=0.0)
        a = status.applied
        t = self.vehicle.time
        n = int(self.param_table.params.rays_per_fin)
        taper = self.param_table.params.amplitude_taper
        right = ray_angles_deg(t, a.right_freq_hz, a.right_amplitude_deg, a.right_center_deg,
                               a.right_wave_number, n, taper)
        left = ray_angles_deg(t, a.left_freq_hz, a.left_amplitude_deg, a.left_center_deg,
                              a.left_wave_number, n, taper)
        return [float(v) for v in right] + [float(v) for v in left] + [status.caudal_deg] * 2

    def _tx_servo_output_raw(self, now: float) -> None:
        angles = self.ray_angles_deg()
        pwm = [int(round(min(max(PWM_CENTER_US + PWM_US_PER_DEG * a, 500.0), 2500.0))) for a in angles]
        usec = int(self.vehicle.time * 1e6) & 0xFFFFFFFF
        for port in range((len(pwm) + 15) // 16):
            chunk = pwm[16 * port:16 * port + 16]
            chunk += [0] * (16 - len(chunk))  # 0: no servo on this output
            self.mav.servo_output_raw_send(usec, port, *chunk)

    def send_telemetry(self, now: float) -> None:
        for name, interval in self.intervals.items():
            if interval is None:
                continue
            due = self._due.get(name)
            if due is None or now >= due:
                self._send(name, now)
                # keep the rhythm (no drift), but never burst to catch up after a stall
                self._due[name] = now + interval if due is None or now - due > interval else due + interval

    # --- the loop -------------------------------------------------------------------------
    def tick(self) -> None:
        """One loop iteration after the Pacer's wait: failsafes, command, physics, telemetry."""
        now = self.clock()
        self.poll(0.0)
        self._motor_test_tick(now)
        self._failsafe_events(self.failsafe.tick(now, self.armed))
        self._health_tick(now)
        self._follow_board_arming()
        u, r = self._body_rates()
        self.mapper.tick(self.vehicle.time, u, r)
        self._push_command()
        self.vehicle.keepalive()  # this loop is alive: the board client may go on streaming
        if self.steps_per_tick:
            self.vehicle.advance(self.steps_per_tick)
        self.send_telemetry(self.clock())

    def _sleep(self, seconds: float) -> None:
        self.poll(seconds) if seconds > 0 else self.poll(0.0)

    def serve(self, duration_s: float | None = None, on_ready=None) -> None:
        """Run the loop; ``on_ready()`` is called once after the first tick has sent the
        first HEARTBEAT (so a "ready" line is printed only when the vehicle answers)."""

        self.pacer = Pacer(self.rate_hz, clock=self.clock, sleep=self._sleep)
        self.pacer.start()
        start = self.clock()
        window = start
        busy = 0.0
        while not self._stop.is_set():
            if duration_s is not None and self.clock() - start >= duration_s:
                break
            self.pacer.wait()
            t0 = self.clock()
            self.tick()
            if on_ready is not None:
                on_ready()
                on_ready = None
            t1 = self.clock()
            busy += t1 - t0
            if t1 - window >= 1.0:
                self.load_permille = int(1000 * busy / (t1 - window))
                window, busy = t1, 0.0

    def stop(self) -> None:
        self._stop.set()

    def summary(self) -> dict:
        p = self.pacer
        return {
            "model_time_s": self.vehicle.time,
            "realtime_factor": p.realtime_factor() if p else None,
            "late_p99_ms": 1000 * p.lateness_percentile(99) if p else None,
            "dropped_ticks": p.dropped if p else None,
            "frames_received": self.stats.frames_received, "bad_frames": self.stats.bad_frames,
            "manual_controls": self.stats.manual_controls, "frames_sent": self.frames_sent,
            "sent": dict(self.stats.sent), "events": [text for _, text in self.events],
        }

    def close(self) -> None:
        self.link.close()
        if self.tlog is not None:
            self.tlog.close()


@dataclass
class _MotorTest:
    index: int          # servo 0-35 (SQUID_RAY_SETPOINTS' layout; output number - 1)
    angle_deg: float
    started_s: float
    last_s: float       # the last DO_MOTOR_TEST (the keepalive)


@dataclass
class _ArmingSettings:
    check: int = 1  # ARMING_CHECK: 1 all (ArduPilot's default)


class _NotSent(Exception):
    """A telemetry message with nothing measured to carry (a board without that sensor)."""


def _i16(value: float) -> int:
    return int(min(max(round(value), -32768), 32767))
