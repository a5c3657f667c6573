"""``squidctl board serve``: the board core on real servos and the wall clock.

Two threads, so that the network side never delays a servo write:

* the **servo thread** ticks at ``rate`` Hz on an absolute schedule (``next += dt``, never
  drifting): watchdog, one control step of the core (:meth:`BoardCore.compute_tick`, a short
  lock), then the driver write through the calibration **outside** the core's lock.  A late
  tick is counted (``overruns``) and the schedule skips ahead rather than bursting;
* the **link thread** reads the controller's frames (blocking at most until its next
  telemetry), acts on them under the core's lock and sends telemetry and heartbeats.  Writes
  to a TCP client never block (a controller that stops reading loses telemetry, not servo
  updates).

Ready: the driver is opened and every output written to neutral (the flat fin) before
:meth:`BoardRuntime.start` returns, so a caller (the CLI's ready line, systemd's
``READY=1``) reports ready only when the board answers.  On stop, the servos are written to
neutral once more before the driver closes.

``stats()`` reports the servo loop's measured rate, period jitter, write time and the
frame-in -> servo-write latency (from a command frame's arrival to the end of the driver
write that first carried it).
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np

from protocols.board.core import FLAT_BOUND_S, BoardCore, check_failsafe_timeout
from protocols.board.servos.base import CalibratedSink
from protocols.wire import codec
from protocols.wire import messages as m
from sim.core.errors import InputError
from sim.model.params import load_preset


class ServedBoard(BoardCore):
    """The core as a real board runs it: board time is wall time since boot; the servos'
    measured angles (a driver that reads them back) go out as SQUID_RAY_ANGLES; sensors
    feed ATTITUDE (and depth) when present, nothing when not."""

    board_name = "board-serve"

    def __init__(self, *args, sensors=None, **kw):
        super().__init__(*args, **kw)
        self.sensors = sensors
        self.measured_angles: np.ndarray | None = None  # from the driver, deg
        self.measured_t: float | None = None
        # a real driver goes stale: a servo loop that completed no update within the
        # failsafe bound is not keeping the fins' failsafe, and cannot say it is healthy
        self.servo_stale_s = FLAT_BOUND_S

    def _reboot(self, now: float, keep_clock: bool = False) -> None:
        super()._reboot(now, keep_clock)
        reset = getattr(getattr(self, "sensors", None), "reset", None)
        if reset is not None:  # simulated sensors: their clocks restart with the board's
            reset()

    def failsafe_inputs(self, now: float) -> dict:
        inputs = getattr(self.sensors, "failsafe_inputs", None)
        return {} if inputs is None else inputs()

    def board_info(self) -> m.BoardInfo:
        """The core's SQUID_BOARD_INFO with the flags of the sensors fitted (4 depth, 8 IMU,
        16 DVL, 32 position fix)."""
        info = super().board_info()
        if self.sensors is None:
            return info
        return replace(info, **m.sensor_flags(self.sensors.flags))

    def _time_boot_ms(self) -> int:
        return int((self.clock() - self.boot_t) * 1000.0) & 0xFFFFFFFF

    def state_telemetry(self, ms: int) -> list:
        return [] if self.sensors is None else self.sensors.telemetry(ms)

    def ray_angle_telemetry(self) -> tuple[int, ...]:
        angles = self._angles
        if self.measured_angles is not None and self.measured_t is not None \
                and self.clock() - self.measured_t < 0.5:
            angles = self.measured_angles  # where the servos are, not where they were sent
        return tuple(int(round(max(-18000.0, min(18000.0, a * 100.0)))) for a in angles)


def update_bus_time_s(driver, reads: bool = True) -> float:
    """Seconds one servo update (and a read-back, for a driver that reads positions) takes on
    the bus: what the failsafe bound leaves for the last, neutral write."""
    rate = getattr(driver, "bus_bytes_per_s", None)
    n = getattr(driver, "bytes_per_update", 0) or 0
    if reads and getattr(driver, "reads_positions", False):
        n += getattr(driver, "bytes_per_read", 0) or 0
    return n / rate if rate and n else 0.0


class LoopStats:
    """Bounded samples of the servo loop (seconds)."""

    def __init__(self, keep: int = 20000):
        self.keep = keep
        self.periods: list[float] = []
        self.writes: list[float] = []
        self.latencies: list[float] = []
        self.overruns = 0
        self.updates = 0
        self.t_first: float | None = None
        self.t_last: float | None = None

    def _add(self, samples: list[float], value: float) -> None:
        samples.append(value)
        if len(samples) > self.keep:
            del samples[: self.keep // 2]

    def summary(self) -> dict:
        def q(samples, p):
            return float(np.percentile(samples, p)) if samples else None

        span = (self.t_last - self.t_first) if self.t_first is not None and self.t_last else 0.0
        return {
            "updates": self.updates,
            "rate_hz": (self.updates - 1) / span if span > 0 else None,
            "period_median_ms": None if not self.periods else q(self.periods, 50) * 1e3,
            "period_p99_ms": None if not self.periods else q(self.periods, 99) * 1e3,
            "write_median_ms": None if not self.writes else q(self.writes, 50) * 1e3,
            "write_p99_ms": None if not self.writes else q(self.writes, 99) * 1e3,
            "latency_median_ms": None if not self.latencies else q(self.latencies, 50) * 1e3,
            "latency_p99_ms": None if not self.latencies else q(self.latencies, 99) * 1e3,
            "latency_samples": len(self.latencies),
            "overruns": self.overruns,
        }


class BoardRuntime:
    """The board core + a servo driver (+ sensors) on the wall clock.

    ``driver``: an unopened :class:`protocols.board.servos.base.ServoDriver`; ``link``: the board
    side of the controller's link (:func:`protocols.links.board_server.listen`, a serial port).
    ``read_every``: read the servos' positions back every that many updates (drivers that
    can; 0 never)."""

    def __init__(self, link, driver, rate_hz: float = 50.0, params=None,
                 signing: codec.Signing | None = None, sensors=None, on_event=None,
                 telemetry_hz: float = 10.0, read_every: int | None = None, board_cls=ServedBoard,
                 **core_kw):

        # the simulated board's servo faults (protocols.board.sensors.simulated: sensor = "servo")
        # act on the driver itself, so a dropout takes the path a real driver's failure takes
        wrap = getattr(sensors, "wrap_driver", None)
        if wrap is not None:
            driver = wrap(driver)
        if not 1.0 <= rate_hz <= 1000.0:

            raise InputError(f"--rate must be 1..1000 Hz, got {rate_hz:g}")
        self.link = link
        self.driver = driver
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        cal = driver.calibration
        if params is None:

            params = load_preset()
        self.sensors = sensors
        self.read_every = (max(1, round(self.rate_hz / 10.0)) if read_every is None else read_every)
        read_hz = (self.rate_hz / self.read_every
                   if self.read_every and driver.reads_positions else 0.0)
        bound = driver.max_rate_hz(read_hz)
        if bound is not None and self.rate_hz > 0.9 * bound:

            raise InputError(
                f"--rate {self.rate_hz:g} Hz is more than {driver.name} carries: "
                f"{driver.bytes_per_update} bytes an update at {driver.bus_bytes_per_s:g} bytes/s "
                f"is at most {bound:.0f} Hz (keep 10 % margin: --rate {0.9 * bound:.0f} or less); "
                "a faster loop would queue updates and delay the failsafe")
        # the watchdog is derived from the failsafe bound, this rate and one update's bus
        # time (the last, neutral write must have ended within the bound); too slow a rate
        # is refused here, naming --rate
        self.write_s = update_bus_time_s(driver, reads=bool(self.read_every))
        check_failsafe_timeout(self.dt, float(params.servo_range_deg),
                               float(params.servo_rate_deg_s), self.write_s, what="--rate")
        self.core = board_cls(link, params=params, dt=self.dt, signing=signing,
                              on_event=on_event, telemetry_hz=telemetry_hz,
                              angle_limits=cal.angle_limits(), piston_limits=cal.piston_limits(),
                              supply_voltage_v=None, sensors=sensors, write_s=self.write_s,
                              calibrated=driver.calibrated, **core_kw)
        self.sink = CalibratedSink(driver)
        self.stats = LoopStats()
        self._stop = threading.Event()
        self._stop_requested = False  # set by a signal handler (request_stop)
        self._threads: list[threading.Thread] = []
        self._pending_in: float | None = None  # arrival of the oldest command not yet written
        self._pending_lock = threading.Lock()
        self.errors: list[str] = []
        self._opened = False

    # --- life cycle ---------------------------------------------------------------------------
    def start(self) -> BoardRuntime:
        """Open the driver, write neutral (flat fins), start both threads: then the board
        answers."""
        self.driver.open()
        self._opened = True
        try:
            self.sink.neutral()
            self.core.note_servo_update(True)  # the driver took its first update
        except Exception as exc:  # noqa: BLE001 - one line, not a traceback

            self.driver.close()
            self._opened = False
            raise InputError(f"the {self.driver.name} servo controller did not take its first "
                             f"update (neutral): {type(exc).__name__}: {exc}") from None
        if self.sensors is not None:
            self.sensors.start()
        self._stop.clear()
        self._threads = [threading.Thread(target=self._servo_loop, name="servo-loop", daemon=True),
                         threading.Thread(target=self._link_loop, name="board-link", daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        """Disarm, let the servo loop slew the fins flat at the servo rate (≤ 0.3 s), then
        stop both loops and write neutral once more."""
        if self._threads:
            with self.core._lock:
                if self.core.armed:
                    self.core.armed = False
                    self.core.failsafe = m.Failsafe.DISARMED
                    self.core.wave, self.core.ray_setpoints, self.core.caudal_deg = \
                        m.FinWaveSet(), None, 0.0
            deadline = time.monotonic() + 0.3
            while time.monotonic() < deadline and self._servo_alive():
                if np.abs(self.core.ray_angles_deg()).max() < 0.5:
                    break
                time.sleep(self.dt)
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        self._threads = []
        if self._opened:
            try:
                self.sink.neutral()  # leave the fins flat
            except Exception as exc:  # noqa: BLE001 - a dead controller: say so, still close
                if len(self.errors) < 100:
                    self.errors.append(f"neutral at stop: {type(exc).__name__}: {exc}")
            finally:
                self.driver.close()
                self._opened = False
        if self.sensors is not None:
            self.sensors.stop()

    def _servo_alive(self) -> bool:
        return bool(self._threads) and self._threads[0].is_alive()

    def serve(self, duration_s: float | None = None) -> None:
        """Block until stopped (or ``duration_s``); the threads must be started."""
        end = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop.is_set() and not self._stop_requested:
            if end is not None and time.monotonic() >= end:
                break
            time.sleep(0.05)  # a signal's handler runs here; the flag ends the loop

    def request_stop(self) -> None:
        """From a signal handler: :meth:`serve` returns, the caller then calls :meth:`stop`.
        A plain flag, no lock: a handler runs in the main thread between two bytecodes, and
        one that set a ``threading.Event`` while that thread held the Event's lock (inside
        ``Event.wait``) deadlocked -- ``board serve`` hung on SIGHUP 1 run in ~10 of a loaded
        test suite, the servos holding their last pose."""
        self._stop_requested = True

    # --- servo thread -------------------------------------------------------------------------
    def _servo_loop(self) -> None:
        core, stats = self.core, self.stats
        next_t = time.monotonic()
        prev = None
        count = 0
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_t:
                time.sleep(next_t - now)
                now = time.monotonic()
            if now - next_t > self.dt:  # a whole period late: skip ahead, never burst
                stats.overruns += 1
                next_t = now
            next_t += self.dt
            try:
                core.watchdog(now)
                with self._pending_lock:
                    pending, self._pending_in = self._pending_in, None
                angles, pistons = core.compute_tick()
                t0 = time.monotonic()
                try:
                    self.sink.write(angles, pistons)
                except Exception:
                    core.note_servo_update(False)  # SQUID_FAULT_SERVO_DRIVER until one succeeds
                    raise
                core.note_servo_update(True)
                t1 = time.monotonic()
                count += 1
                if self.read_every and count % self.read_every == 0:
                    self._read_back()
            except Exception as exc:  # noqa: BLE001 - the loop must not die; the fins: flat
                self._fault(exc)
                continue
            stats.updates += 1
            if stats.t_first is None:
                stats.t_first = t1
            stats.t_last = t1
            stats._add(stats.writes, t1 - t0)
            if prev is not None:
                stats._add(stats.periods, t0 - prev)
            prev = t0
            if pending is not None:
                stats._add(stats.latencies, t1 - pending)

    def _read_back(self) -> None:
        measured = self.driver.read_outputs()
        if measured is None:
            if self.driver.reads_positions:  # it reports a failed read-back: in the next status
                self.core.note_servo_update(False, read_back=True)
            return
        angles, _ = self.driver.calibration.from_outputs(measured)
        with self.core._lock:
            self.core.measured_angles = angles
            self.core.measured_t = time.monotonic()

    def _fault(self, exc: Exception) -> None:
        msg = f"{type(exc).__name__}: {exc}"
        if len(self.errors) < 100:
            self.errors.append(msg)
        self.core._event("error", error=msg)
        # a driver that failed once may have half-written an update: disarm (flat fins on
        # any doubt) and keep trying to write neutral
        with self.core._lock:
            if self.core.armed:
                self.core.armed = False
                self.core.failsafe = m.Failsafe.DISARMED
        time.sleep(min(0.1, self.dt))

    # --- link thread --------------------------------------------------------------------------
    def _link_loop(self) -> None:
        core = self.core
        now = time.monotonic()
        next_telemetry = next_heartbeat = now
        while not self._stop.is_set():
            now = time.monotonic()
            wait = max(0.0, min(next_telemetry, next_heartbeat, now + 0.05) - now)
            try:
                data = self.link.read(wait)
            except Exception as exc:  # noqa: BLE001 - a dead serial port must not kill the loop
                self._link_error(exc)
                continue
            now = time.monotonic()
            if data:
                before = core.commands_received
                core.receive(data, now)
                if core.commands_received != before and core.active:
                    with self._pending_lock:
                        if self._pending_in is None:
                            self._pending_in = now
            try:
                if now >= next_telemetry:
                    core.send_telemetry(now)
                    next_telemetry = max(next_telemetry + core.telemetry_period_s, now)
                if now >= next_heartbeat:
                    core.send_heartbeat()
                    next_heartbeat = max(next_heartbeat + 1.0, now)
            except Exception as exc:  # noqa: BLE001 - the watchdog flattens the fins if it lasts
                self._link_error(exc)

    def _link_error(self, exc: Exception) -> None:
        msg = f"link: {type(exc).__name__}: {exc}"
        if len(self.errors) < 100:
            self.errors.append(msg)
        self.core._event("error", error=msg)
        time.sleep(0.02)
