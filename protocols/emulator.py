"""A stand-in for Model-4's servo board: the protocol, the wave generator, servo limits,
failsafes, and the 6-DOF model in place of the water.

What it does each model step (``dt``, default 0.01 s), as docs/protocol.md specifies for the
board firmware:

1. decode the controller's frames (:class:`protocols.codec.Parser`, controller ids only);
2. the watchdog (wall clock): armed and no valid fin command for ``command_timeout_s``
   (0.35 s) -> SQUID_FAILSAFE_COMMAND_TIMEOUT; no controller HEARTBEAT for
   ``heartbeat_timeout_s`` (0.35 s) -> SQUID_FAILSAFE_HEARTBEAT_TIMEOUT.  The 0.35 s leave
   the slowest ramp to flat (90° at 600°/s = 0.15 s) inside 0.5 s: the fins are flat at most
   0.5 s after the controller's last frame.  A failsafe latches:
   the fins go flat (N -> 0, all rays to 0°) and stay flat until the controller re-arms and
   sends the next valid command.  Disarmed or all-stop -> flat as well;
3. the position signal generator: ray i of 17 per fin at
   θ_i = θc + Θ(s_i) sin(2π K s_i − 2π φ), φ the wave's phase in cycles, integrated as
   dφ/dt = N so that a change of N never jumps the rays (Eqs. 3.1, 3.2, 4.20 -- the same
   envelope ``sim.kinematics.ray_amplitudes_deg`` gives; tested equal to
   ``sim.kinematics.ray_angles_deg``);
4. servo limits: every angle clipped to ±``servo_range_deg`` (caudal ±``caudal_range_deg``)
   and slewed at most ``servo_rate_deg_s``·dt per step; both raise a fault bit;
5. physics (``physics=True``): ``sim.sixdof.Simulator.step`` with the applied wave (the
   quasi-steady model takes N, θmax, θc, not the ray angles; in direct ray mode it sees a
   flat fin).

Telemetry at ``telemetry_hz`` (10 Hz): SQUID_BOARD_STATUS, SQUID_RAY_ANGLES, ATTITUDE and
LOCAL_POSITION_NED (:mod:`protocols.frames`: NED/FRD, not the simulator's z-up frame);
HEARTBEAT (MAV_TYPE_SUBMARINE) and SYS_STATUS at 1 Hz.

Clock: real time by default.  SQUID_SIM_STEP (emulator only) hands the model clock to the
controller -- it advances exactly the steps asked for, so a run over a wire reproduces an
in-process one step for step; the watchdog stays on the wall clock, and a failsafe gives the
clock back to real time (a vanished controller cannot hold it).  COMMAND_LONG
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 = 1) "reboots": the model goes back to rest at the
origin, time 0, disarmed.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from sim.commands import FinCommand, FinWave
from sim.params import VehicleParams, load_preset

from . import codec
from . import messages as m
from .frames import sim_to_ned
from .transport import Link

MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
MAV_RESULT_DENIED = 2
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_UNSUPPORTED = 3
MAV_TYPE_SUBMARINE = 12
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_EMERGENCY = 3, 4, 6
FLAT = m.FinWaveSet()


def model_fingerprint(params: VehicleParams | None = None, chart="ch4") -> int:
    """CRC-32 of the model's packed parameter vector (``sim.sixdof.pack_params``): equal
    fingerprints, equal model numbers.  Never 0 (0 on the wire means "unknown")."""
    import zlib

    from sim.sixdof import pack_params

    vec = np.ascontiguousarray(pack_params(params, chart), dtype=np.float64)
    return zlib.crc32(vec.tobytes()) or 1


# Watchdog: flat fins at most 0.5 s after the controller's last frame (DESIGN.md failsafes),
# so the trip leaves room for the slowest slew to flat, 90° at 600°/s = 0.15 s.
FAILSAFE_TIMEOUT_S = 0.35


class BoardEmulator:
    """Model-4's board on a :class:`protocols.transport.Link`.  ``serve()`` runs the loop;
    ``start()`` runs it in a thread (``stop()`` ends it)."""

    def __init__(self, link: Link, params: VehicleParams | None = None, chart: str = "ch4",
                 dt: float = 0.01, physics: bool = True, signing: codec.Signing | None = None,
                 system_id: int = 1, component_id: int = 1, command_timeout_s: float = FAILSAFE_TIMEOUT_S,
                 heartbeat_timeout_s: float = FAILSAFE_TIMEOUT_S, telemetry_hz: float = 10.0,
                 supply_voltage_v: float = 7.4, on_event=None, lockstep: bool = True):
        self.link = link
        # lockstep=False behaves as the board firmware does: its own real-time clock only,
        # SQUID_SIM_STEP ignored, BOARD_INFO without the emulator flag or a model fingerprint
        # -- so a client's real-hardware path can be tested without hardware
        self.lockstep = lockstep
        # on_event(name, **info): "armed", "disarmed", "failsafe", "fins_flat", "fins_moving"
        # with a time.monotonic() stamp -- the CLI's --events log, the failsafe test's probe
        self.on_event = on_event
        self._fingerprint: int | None = None
        self._fins_flat = True
        self.errors = 0
        self.params = load_preset() if params is None else params
        self.dt = float(dt)
        self.physics = physics
        self.command_timeout_s = command_timeout_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.telemetry_period_s = 1.0 / telemetry_hz
        self.supply_voltage_v = supply_voltage_v
        self.encoder = codec.Encoder(system_id, component_id, signing=signing)
        self.parser = codec.Parser(signing=signing, ids=set(codec.CONTROLLER_IDS),
                                   system_id=system_id)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

        n = int(self.params.rays_per_fin)
        self.n_rays = n
        self._s = np.linspace(0.0, 1.0, n)  # s_i / fL (sim.kinematics.ray_stations)
        self._angles = np.zeros(2 * n + 2)   # what the servos are at now, deg
        self._target = np.zeros(2 * n + 2)
        self._scratch = np.empty(n)
        self._step = np.empty(2 * n + 2)
        self._work = np.empty(2 * n + 2)
        self._env_cache: dict[float, np.ndarray] = {}
        self._max_step_deg = float(self.params.servo_rate_deg_s) * self.dt
        self._range = np.full(2 * n + 2, float(self.params.servo_range_deg))
        self._range[2 * n:] = float(self.params.caudal_range_deg)
        self._neg_range = -self._range
        self._mask = np.empty(2 * n + 2, dtype=bool)
        if physics:
            from sim.sixdof import Simulator

            self.sim = Simulator(self.params, chart, self.dt)
        else:
            self.sim = None
        self._reboot(time.monotonic())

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
        self.commands_rejected_base = self.parser.stats.rejected
        self.faults = m.Fault(0)
        self.steps = 0
        # a controller holding the clock keeps it over a reboot (a lockstep run starts at 0)
        self.held = self.held if keep_clock else False
        self._phase = [0.0, 0.0]  # wave phase in cycles, right and left
        self._angles[:] = 0.0
        self._applied = FLAT
        self._applied_command = FinCommand(FinWave(0.0, 0.0), FinWave(0.0, 0.0))
        self._applied_for = (FLAT, 0.0, None)
        if self.sim is not None:
            self.sim.reset()

    @property
    def applied_wave(self) -> m.FinWaveSet:
        return self._applied

    @property
    def active(self) -> bool:
        return self.armed and self.failsafe is m.Failsafe.NONE

    def ray_angles_deg(self) -> np.ndarray:
        with self._lock:
            return self._angles.copy()

    def state(self) -> np.ndarray:
        with self._lock:
            return self.sim.state if self.sim is not None else np.zeros(12)

    @property
    def model_time_s(self) -> float:
        return self.steps * self.dt

    def _time_boot_ms(self) -> int:
        return int(round(self.steps * self.dt * 1000.0)) & 0xFFFFFFFF

    # --- messages in ----------------------------------------------------------------------
    def _send(self, msg) -> None:
        self.link.write(self.encoder.encode(msg))

    def handle(self, received: codec.Received, now: float) -> None:
        msg = received.msg
        if isinstance(msg, m.Heartbeat):
            self.last_heartbeat_t = now
        elif isinstance(msg, m.COMMAND_TYPES):
            self.commands_received += 1
            if not self.active:
                return  # counted, not applied: flat until re-armed
            self.last_command_t = now
            if isinstance(msg, m.FinWaveSet):
                self.wave = msg
                self.ray_setpoints = None
            elif isinstance(msg, m.RaySetpoints):
                self.ray_setpoints = msg
            elif isinstance(msg, m.CaudalAngles):
                self.caudal_deg = msg.mean_deg
            elif isinstance(msg, m.Trim):
                if msg.bg_mm is not None:
                    self.bg_m = msg.bg_mm / 1000.0
        elif isinstance(msg, m.ArmDisarm):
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
        elif isinstance(msg, m.AllStop):
            self.armed = False
            self.failsafe = m.Failsafe.ALL_STOP
            self._event("failsafe", failsafe="all_stop")
            self.wave, self.ray_setpoints, self.caudal_deg = FLAT, None, 0.0
        elif isinstance(msg, m.Timesync):
            if msg.tc1 == 0:  # a request: answer with our clock and its ts1 (RTT probe)
                self._send(m.Timesync(time.monotonic_ns(), msg.ts1))
        elif isinstance(msg, m.SimStep):
            self._sim_step(msg, now)
        elif isinstance(msg, m.RawMessage) and msg.name == "COMMAND_LONG":
            cmd = msg.fields.get("command")
            if cmd == MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and msg.fields.get("param1") == 1.0:
                self._send(m.CommandAck(cmd, MAV_RESULT_ACCEPTED))
                self._reboot(now, keep_clock=True)
            elif cmd == codec.MAV_CMD_REQUEST_MESSAGE:
                if msg.fields.get("param1") == float(codec.MSG_BOARD_INFO):
                    self._send(m.CommandAck(cmd, MAV_RESULT_ACCEPTED))
                    self._send(self.board_info())
                else:
                    self._send(m.CommandAck(cmd, MAV_RESULT_DENIED))
            else:
                self._send(m.CommandAck(int(cmd or 0), MAV_RESULT_UNSUPPORTED))

    def _sim_step(self, msg: m.SimStep, now: float) -> None:
        if not self.lockstep:  # the firmware has no SIM_STEP: no reply, the clock runs on
            return
        if msg.steps == m.SimStep.RELEASE:
            self.held = False
        else:
            self.held = True
            for _ in range(msg.steps):
                self.tick()
        self.send_telemetry()
        self._send(m.SimStep(self.steps & 0xFFFFFFFF, msg.request_id))

    def watchdog(self, now: float) -> None:
        if not self.active:
            return
        if self.last_heartbeat_t is None or now - self.last_heartbeat_t > self.heartbeat_timeout_s:
            self.failsafe = m.Failsafe.HEARTBEAT_TIMEOUT
        elif self.last_command_t is None or now - self.last_command_t > self.command_timeout_s:
            self.failsafe = m.Failsafe.COMMAND_TIMEOUT
        else:
            return
        self.wave, self.ray_setpoints, self.caudal_deg = FLAT, None, 0.0
        self.held = False  # the controller is gone: the board's own clock takes over
        self._event("failsafe", failsafe=self.failsafe.name.lower())

    def _event(self, name: str, **info) -> None:
        if self.on_event is not None:
            self.on_event(name, t=time.monotonic(), **info)

    # --- one model step -------------------------------------------------------------------
    def _envelope(self, amplitude_deg: float) -> np.ndarray:
        env = self._env_cache.get(amplitude_deg)
        if env is None:
            from sim.kinematics import ray_amplitudes_deg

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
        n = self.n_rays
        with self._lock:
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
                tgt[2 * n:] = self.caudal_deg if self.active else 0.0
            # servo range, then servo rate (in preallocated buffers: this runs at 100 Hz)
            work = self._work
            np.abs(tgt, out=work)
            if np.greater(work, self._range, out=self._mask).any():
                self.faults |= m.Fault.RANGE_CLIPPED
                np.clip(tgt, self._neg_range, self._range, out=tgt)
            step = self._step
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
            if self.sim is not None:
                caudal = self.caudal_deg if self.active else 0.0
                key = (self._applied, caudal, self.bg_m)
                # rebuild the FinCommand only when it changes: Simulator.step re-packs a
                # command only when it is a new object, so no allocation per step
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
            self.steps += 1

    # --- telemetry out --------------------------------------------------------------------
    def status(self, now: float | None = None) -> m.BoardStatus:
        now = time.monotonic() if now is None else now
        age = None if self.last_command_t is None else int((now - self.last_command_t) * 1000)
        n = self.n_rays
        return m.BoardStatus(
            time_boot_ms=self._time_boot_ms(), armed=self.armed, failsafe=self.failsafe,
            # what the next step drives: flat the moment a disarm, all-stop or failsafe lands
            applied=self._applied if self.active else FLAT,
            caudal_deg=float(self._angles[2 * n:].mean()),
            supply_voltage_v=self.supply_voltage_v, faults=self.faults,
            last_command_age_ms=age, commands_received=self.commands_received,
            commands_rejected=self.parser.stats.rejected - self.commands_rejected_base,
            max_ray_angle_deg=float(np.abs(self._angles[:2 * n]).max()))

    def send_telemetry(self, now: float | None = None) -> None:
        with self._lock:
            status = self.status(now)
            self.faults = m.Fault(0)
            angles = tuple(int(round(a * 100.0)) for a in self._angles)
            # --no-physics: the vehicle stays at the origin (a board on the bench)
            state = self.sim.state if self.sim is not None else np.zeros(12)
        ms = status.time_boot_ms
        att, pos = sim_to_ned(state)
        out = [self.encoder.encode(status), self.encoder.encode(m.RayAngles(ms, angles)),
               self.encoder.encode(m.Attitude(ms, *att)),
               self.encoder.encode(m.LocalPositionNed(ms, *pos))]
        self.link.write(b"".join(out))

    def board_info(self) -> m.BoardInfo:
        if self._fingerprint is None and self.sim is not None:
            import zlib

            vec = np.ascontiguousarray(self.sim.param_vector, dtype=np.float64)
            self._fingerprint = zlib.crc32(vec.tobytes()) or 1
        p = self.params
        return m.BoardInfo(self.dt, self._fingerprint if self.lockstep else None,
                           float(p.servo_range_deg), float(p.servo_rate_deg_s),
                           float(p.caudal_range_deg), int(p.rays_per_fin),
                           emulator=self.lockstep, physics=self.sim is not None)

    def send_heartbeat(self) -> None:
        state = (MAV_STATE_ACTIVE if self.active else MAV_STATE_EMERGENCY
                 if self.failsafe in (m.Failsafe.COMMAND_TIMEOUT, m.Failsafe.HEARTBEAT_TIMEOUT)
                 else MAV_STATE_STANDBY)
        hb = m.Heartbeat(MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_INVALID, 128 if self.armed else 0, 0, state)
        self.link.write(self.encoder.encode(hb) + self.encoder.encode(
            m.SysStatus(self.supply_voltage_v, 0, self.parser.stats.rejected))
            + self.encoder.encode(self.board_info()))

    # --- loop -----------------------------------------------------------------------------
    def serve(self, duration_s: float | None = None) -> None:
        """Run until :meth:`stop` (or ``duration_s`` of wall time)."""
        t0 = time.monotonic()
        self._next_tick = self._next_telemetry = self._next_heartbeat = t0
        end = None if duration_s is None else t0 + duration_s
        while not self._stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            wait = min(self._next_telemetry, self._next_heartbeat,
                       self._next_tick if not self.held else now + 0.02) - now
            data = self.link.read(max(0.0, min(wait, 0.02)))
            now = time.monotonic()
            if data:
                invalid = self.parser.stats.invalid
                for received in self.parser.feed(data):
                    try:
                        self.handle(received, now)
                    except Exception as exc:  # noqa: BLE001 - a board loop must not die
                        self.errors += 1
                        self._event("error", error=f"{type(exc).__name__}: {exc}")
                if self.parser.stats.invalid != invalid:
                    self.faults |= m.Fault.COMMAND_REJECTED
            try:
                self._periodic(now)
            except Exception as exc:  # noqa: BLE001 - a board loop must not die; say so
                self.errors += 1
                self._event("error", error=f"{type(exc).__name__}: {exc}")
                time.sleep(0.01)

    def _periodic(self, now: float) -> None:
        self.watchdog(now)
        if self.held:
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

    def start(self) -> BoardEmulator:
        self._stop.clear()
        self._thread = threading.Thread(target=self.serve, name="board-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
