"""A stand-in for Model-4's servo board: the board core (:mod:`protocols.board.core`: the
protocol, the wave generator, servo limits, failsafes) with simulated servos and the 6-DOF
model in place of the water, and lockstep (SQUID_SIM_STEP).

What it does each model step (``dt``, default 0.01 s), as docs/protocol.md specifies for the
board firmware (steps 1-4 are the core's):

1. decode the controller's frames (:class:`protocols.wire.codec.Parser`, controller ids only);
2. the watchdog (wall clock): armed and no valid fin command for ``command_timeout_s``
   -> SQUID_FAILSAFE_COMMAND_TIMEOUT; no controller HEARTBEAT for ``heartbeat_timeout_s`` ->
   SQUID_FAILSAFE_HEARTBEAT_TIMEOUT, both derived from the 0.5 s bound and ``dt``
   (:func:`protocols.board.core.failsafe_timeout_s`: 0.30 s at 10 ms).  A failsafe latches
   and disarms: the fins go flat (N -> 0, all rays to 0°) and stay flat until the controller
   re-arms and sends the next valid command.  Disarmed or all-stop -> flat as well;
3. the position signal generator: ray i of 17 per fin at
   θ_i = θc + Θ(s_i) sin(2π K s_i − 2π φ), φ the wave's phase in cycles, integrated as
   dφ/dt = N so that a change of N never jumps the rays (Eqs. 3.1, 3.2, 4.20 -- the same
   envelope ``sim.model.kinematics.ray_amplitudes_deg`` gives; tested equal to
   ``sim.model.kinematics.ray_angles_deg``);
4. servo limits: every angle clipped to ±``servo_range_deg`` (caudal ±``caudal_range_deg``)
   and slewed at most ``servo_rate_deg_s``·dt per step; both raise a fault bit;
5. physics (``physics=True``): ``sim.model.sixdof.Simulator.step`` with the applied wave (the
   quasi-steady model takes N, θmax, θc, not the ray angles; in direct ray mode it sees a
   flat fin).

Telemetry at ``telemetry_hz`` (10 Hz): SQUID_BOARD_STATUS, SQUID_RAY_ANGLES, ATTITUDE and
LOCAL_POSITION_NED (:mod:`protocols.wire.frames`: NED/FRD, not the simulator's z-up frame);
HEARTBEAT (MAV_TYPE_SUBMARINE) and SYS_STATUS at 1 Hz.  Its servos are the core's own angle
state: healthy (no SQUID_FAULT_SERVO_DRIVER) unless the simulated board injects a ``servo``
dropout, and calibrated (SQUID_BOARD_INFO flag 64) -- the commanded angle is the servo's by
construction, there is no mechanism a calibration could describe.  With simulated sensors its
status carries their battery voltage and leak (``SimulatedSensors.failsafe_inputs``); without
a battery it reports its model's nominal supply (``supply_voltage_v``, 7.4 V).

Clock: real time by default.  SQUID_SIM_STEP (emulator only) hands the model clock to the
controller -- it advances exactly the steps asked for, so a run over a wire reproduces an
in-process one step for step; the watchdog stays on the wall clock, and a failsafe gives the
clock back to real time (a vanished controller cannot hold it).  One frame asks for at most
:data:`MAX_SIM_STEPS_PER_FRAME` steps (more: rejected whole, counted, no reply), and while it
steps the emulator keeps reading the link and running the watchdog, so no frame delays the
failsafe: the fins are flat 0.5 s after the controller's last frame whatever it asked.  COMMAND_LONG
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 = 1) "reboots": the model goes back to rest at the
origin, time 0, disarmed.
"""

from __future__ import annotations

import time

import numpy as np

from protocols.board.core import (
    FAILSAFE_TIMEOUT_S,
    FLAT,
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
    MAV_STATE_ACTIVE,
    MAV_STATE_EMERGENCY,
    MAV_STATE_STANDBY,
    MAV_TYPE_SUBMARINE,
    BoardCore,
)
from protocols.board.sensors.simulated import FaultyServos
from protocols.links.transport import Link
from protocols.wire import codec
from protocols.wire import messages as m
from protocols.wire.frames import sim_to_ned
from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError
from sim.core.states import N_STATE
from sim.model.envelope import MAX_STEPS_PER_REQUEST
from sim.model.params import VehicleParams, load_preset
from sim.model.sixdof import Simulator, pack_params

__all__ = ["BoardEmulator", "model_fingerprint", "FAILSAFE_TIMEOUT_S", "FLAT",
           "MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN", "MAV_RESULT_ACCEPTED", "MAV_RESULT_DENIED",
           "MAV_RESULT_UNSUPPORTED", "MAV_TYPE_SUBMARINE", "MAV_AUTOPILOT_INVALID",
           "MAV_STATE_STANDBY", "MAV_STATE_ACTIVE", "MAV_STATE_EMERGENCY",
           "MAX_SIM_STEPS_PER_FRAME"]

# The most model steps one SQUID_SIM_STEP may ask for: the command envelope's bound on a
# lockstep request (sim.model.envelope.MAX_STEPS_PER_REQUEST, 250 = 2.5 s of model time at 10 ms;
# the client asks for at most that many per frame)
MAX_SIM_STEPS_PER_FRAME = MAX_STEPS_PER_REQUEST
# while a SIM_STEP runs, the link is read and the watchdog run every this many steps
_WATCH_EVERY_STEPS = 8
# SQUID_SIM_STEP frames waiting at once beyond the one running: more are refused whole
# (counted in commands_rejected, no reply).  A lockstep client sends one and waits for its
# reply; 2000 queued (2000 x 250 steps, > 5 s) kept TIMESYNC unanswered behind them.
MAX_QUEUED_SIM_STEPS = 4


def model_fingerprint(params: VehicleParams | None = None, chart="ch4") -> int:
    """CRC-32 of the model's packed parameter vector (``sim.model.sixdof.pack_params``): equal
    fingerprints, equal model numbers.  Never 0 (0 on the wire means "unknown")."""
    import zlib

    vec = np.ascontiguousarray(pack_params(params, chart), dtype=np.float64)
    return zlib.crc32(vec.tobytes()) or 1


class BoardEmulator(BoardCore):
    """Model-4's board on a :class:`protocols.links.transport.Link`: the board core, simulated
    servos (the core's own angle state), the 6-DOF model and lockstep.  ``serve()`` runs the
    loop; ``start()`` runs it in a thread (``stop()`` ends it)."""

    board_name = "board-emulator"

    def __init__(self, link: Link, params: VehicleParams | None = None, chart: str = "ch4",
                 dt: float = 0.01, physics: bool = True, signing: codec.Signing | None = None,
                 system_id: int = 1, component_id: int = 1, command_timeout_s: float | None = None,
                 heartbeat_timeout_s: float | None = None, telemetry_hz: float = 10.0,
                 supply_voltage_v: float = 7.4, on_event=None, lockstep: bool = True,
                 sensors=None, truth=None, current=None):
        # sensors (protocols.board.sensors.simulated.SimulatedSensors): a board that measures like
        # the real one -- its own clock, only what its sensors would measure goes out, the
        # true state only to ``truth`` (a TruthLog); ``current``: the water the model swims in
        self.sensors = sensors
        self.truth = truth
        if sensors is not None:
            lockstep = False
            if not physics:

                raise InputError("simulated sensors measure the model: they need the physics")
            link = _FaultyLink(link, sensors, lambda: self.model_time_s)
        # lockstep=False behaves as the board firmware does: its own real-time clock only,
        # SQUID_SIM_STEP ignored, BOARD_INFO without the emulator flag or a model fingerprint
        # -- so a client's real-hardware path can be tested without hardware
        self.lockstep = lockstep
        self.physics = physics
        self.held = False
        self._fingerprint: int | None = None
        self._deferred: list = []  # (received, arrival time) read during a SIM_STEP batch
        self._pending_sim_steps = 0

        params = load_preset() if params is None else params
        if physics:

            self.sim = Simulator(params, chart, dt, current=current)
        else:
            self.sim = None
        self._applied_command = FinCommand(FinWave(0.0, 0.0), FinWave(0.0, 0.0))
        self._applied_for = (FLAT, 0.0, None)
        super().__init__(link, params=params, dt=dt, signing=signing, system_id=system_id,
                         component_id=component_id, command_timeout_s=command_timeout_s,
                         heartbeat_timeout_s=heartbeat_timeout_s, telemetry_hz=telemetry_hz,
                         supply_voltage_v=supply_voltage_v, on_event=on_event, calibrated=True)
        if sensors is not None and sensors.has_servo_faults:

            self.sink = FaultyServos(self.sink, lambda: sensors.servo_down(self.model_time_s))

    # --- state ----------------------------------------------------------------------------
    def _reboot(self, now: float, keep_clock: bool = False) -> None:
        super()._reboot(now)
        # a controller holding the clock keeps it over a reboot (a lockstep run starts at 0)
        self.held = self.held if keep_clock else False
        self._applied_command = FinCommand(FinWave(0.0, 0.0), FinWave(0.0, 0.0))
        self._applied_for = (FLAT, 0.0, None)
        if self.sim is not None:
            self.sim.reset()
        if getattr(self, "sensors", None) is not None:
            self.sensors.reset()

    def reboot(self, now: float) -> None:
        self._reboot(now, keep_clock=True)

    def state(self) -> np.ndarray:
        with self._lock:
            return self.sim.state if self.sim is not None else np.zeros(N_STATE)

    @property
    def model_time_s(self) -> float:
        return self.steps * self.dt

    def warm_up(self) -> None:
        """Run every lazily compiled path once (the 6-DOF kernels: seconds with an empty
        numba cache, the telemetry encoders, BOARD_INFO's fingerprint) and reboot, so the
        board answers at once when the CLI prints its ready line."""
        with self._lock:
            sink, self.link = self.link, _NullLink()
            on_event, self.on_event = self.on_event, None
            truth, self.truth = self.truth, None  # the truth log starts with the board's boot
            try:
                self.armed, self.failsafe = True, m.Failsafe.NONE
                self.wave = m.FinWaveSet(1.0, 30.0, 0.0, 1.0, 1.0, 30.0, 0.0, 1.0)
                self.tick()
                self.send_telemetry()
                self.send_heartbeat()
            finally:
                self.link, self.on_event, self.truth = sink, on_event, truth
                self._reboot(self.clock())
                self._fins_flat = True

    # --- lockstep -------------------------------------------------------------------------
    def ticks_on_clock(self) -> bool:
        return not self.held

    def _on_failsafe(self) -> None:
        self.held = False  # the controller is gone: the board's own clock takes over

    def sim_step(self, msg: m.SimStep, now: float) -> None:
        if not self.lockstep:  # the firmware has no SIM_STEP: no reply, the clock runs on
            return
        if msg.steps == m.SimStep.RELEASE:
            self.held = False
        elif msg.steps > MAX_SIM_STEPS_PER_FRAME:
            self._reject()  # refused whole: never a batch long enough to outlast the watchdog
            return
        else:
            self.held = True
            for k in range(msg.steps):
                if k and k % _WATCH_EVERY_STEPS == 0:
                    # a controller gone silent mid-batch trips the failsafe here; the batch
                    # ends (the clock is the board's again) and real time slews the fins flat
                    self._watch_while_stepping()
                    if not self.held:
                        break
                self.tick()
        self.send_telemetry()
        self._send(m.SimStep(self.steps & 0xFFFFFFFF, msg.request_id))

    def _watch_while_stepping(self) -> None:
        """During a SIM_STEP batch: note the controller's heartbeats and *accepted* commands
        as they arrive, each at its own arrival time (their frames are acted on after the
        batch, in order, with that time), answer TIMESYNC at once (a link-level probe, no
        model state), and run the watchdog on the wall clock, so a long batch cannot delay
        the failsafe.  A command the board would refuse (its envelope) or not apply
        (disarmed, in failsafe) feeds nothing, here as in :meth:`handle`."""
        data = self.link.read(0.0)
        now = self.clock()
        if data:
            got = self.parser.feed(data)
            if got and self._note_valid is not None:
                self._note_valid()
            for received in got:
                msg = received.msg
                if isinstance(msg, m.Timesync) and msg.tc1 == 0:
                    self._send(m.Timesync(time.monotonic_ns(), msg.ts1))
                    continue
                if isinstance(msg, m.SimStep) and self._queued_sim_steps() >= MAX_QUEUED_SIM_STEPS:
                    self._reject()  # a burst: refused whole (counted), the link stays answered
                    continue
                self._deferred.append((received, now))
                if isinstance(msg, m.Heartbeat):
                    self.last_heartbeat_t = now
                elif (isinstance(msg, m.COMMAND_TYPES) and self.active
                      and self.command_problem(msg) is None):
                    self.last_command_t = now
        self.watchdog(now)

    def _queued_sim_steps(self) -> int:
        return sum(isinstance(r.msg, m.SimStep) for r, _ in self._deferred) + self._pending_sim_steps

    def receive(self, data: bytes, now: float) -> None:
        """Feed link bytes to the parser and act on every frame; a burst of SQUID_SIM_STEP
        beyond :data:`MAX_QUEUED_SIM_STEPS` waiting at once is refused whole (counted, no
        reply), so requests behind it (TIMESYNC, ARM) are answered within a few batches."""
        invalid = self.parser.stats.invalid
        got = self.parser.feed(data)
        if got and self._note_valid is not None:
            self._note_valid()
        pending: list = []
        steps = 0
        for r in got:
            if isinstance(r.msg, m.SimStep):
                steps += 1
                if steps > 1 + MAX_QUEUED_SIM_STEPS:
                    self._reject()  # the burst's tail: refused whole, no reply
                    continue
            pending.append((r, now))
        self._pending_sim_steps = min(steps, 1 + MAX_QUEUED_SIM_STEPS)
        while pending:
            received, t = pending.pop(0)
            if isinstance(received.msg, m.SimStep):
                self._pending_sim_steps -= 1
            try:
                self.handle(received, t)  # at its own arrival time, not this call's
            except Exception as exc:  # noqa: BLE001 - a board loop must not die
                self.errors += 1
                self._event("error", error=f"{type(exc).__name__}: {exc}")
            if self._deferred:  # frames read while a SIM_STEP batch ran: after these, in order
                self._pending_sim_steps += sum(isinstance(r.msg, m.SimStep) for r, _ in self._deferred)
                pending += self._deferred
                self._deferred = []
        self._pending_sim_steps = 0
        if self.parser.stats.invalid != invalid:
            self.faults |= m.Fault.COMMAND_REJECTED

    # --- physics --------------------------------------------------------------------------
    def _after_tick(self) -> None:
        if self.sim is None:
            return
        caudal = self.caudal_deg if self.active else 0.0
        key = (self._applied, caudal, self.bg_m)
        # rebuild the FinCommand only when it changes: Simulator.step re-packs a command only
        # when it is a new object, so no allocation per step
        if key != self._applied_for:
            a = self._applied
            self._applied_command = FinCommand(
                FinWave(a.right_freq_hz, a.right_amplitude_deg, a.right_center_deg,
                        a.right_wave_number),
                FinWave(a.left_freq_hz, a.left_amplitude_deg, a.left_center_deg,
                        a.left_wave_number),
                caudal_deg=caudal, bg_m=self.bg_m)
            self._applied_for = key
        self.sim.step(self._applied_command)
        if self.truth is not None:
            self.truth.write(self.model_time_s + self.dt, self.sim.state)
        if self.sensors is not None:
            frames = self.sensors.sample(self.model_time_s + self.dt, self.sim.state,
                                         self._applied_command)
            if frames:
                self._emit(b"".join(self.encoder.encode(f) for f in frames))

    # --- telemetry out --------------------------------------------------------------------
    def failsafe_inputs(self, now: float) -> dict:
        return {} if self.sensors is None else self.sensors.failsafe_inputs(self.model_time_s)

    def state_telemetry(self, ms: int) -> list:
        if self.sensors is not None:
            return []  # the sensors' frames go out as they are measured (_after_tick)
        # --no-physics: the vehicle stays at the origin (a board on the bench)
        state = self.sim.state if self.sim is not None else np.zeros(N_STATE)
        att, pos = sim_to_ned(state)
        return [m.Attitude(ms, *att), m.LocalPositionNed(ms, *pos)]

    def board_info(self) -> m.BoardInfo:
        if self._fingerprint is None and self.sim is not None:
            import zlib

            vec = np.ascontiguousarray(self.sim.param_vector, dtype=np.float64)
            self._fingerprint = zlib.crc32(vec.tobytes()) or 1
        p = self.params
        # the flags of the simulated sensors fitted (protocols.board.sensors.simulated.SENSOR_FLAGS)
        fitted = {} if self.sensors is None else m.sensor_flags(self.sensors.flags)
        return m.BoardInfo(self.dt, self._fingerprint if self.lockstep else None,
                           float(p.servo_range_deg), float(p.servo_rate_deg_s),
                           float(p.caudal_range_deg), int(p.rays_per_fin),
                           emulator=self.lockstep, physics=self.sim is not None,
                           calibrated=self.calibrated, **fitted)


class _FaultyLink:
    """The link as the simulated board's ``link`` faults leave it: while one is active the
    board neither sends nor hears anything (a cable pulled, a tether's modem down)."""

    def __init__(self, link, sensors, board_time):
        self._link, self._sensors, self._board_time = link, sensors, board_time

    def __getattr__(self, name):
        return getattr(self._link, name)

    def write(self, data: bytes) -> None:
        if not self._sensors.link_down(self._board_time()):
            self._link.write(data)

    def read(self, timeout: float) -> bytes:
        data = self._link.read(timeout)
        return b"" if self._sensors.link_down(self._board_time()) else data


class _NullLink(Link):
    url = "null://"

    def write(self, data: bytes) -> None:
        pass

    def read(self, timeout: float) -> bytes:
        time.sleep(min(timeout, 0.001))
        return b""
