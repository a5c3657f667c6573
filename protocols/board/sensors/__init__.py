"""Optional sensors of ``board serve`` (``--sensors depth=ms5837:1,imu=bno055:1``): a depth /
pressure sensor (MS5837: Bar30, or Bar02 with ``ms5837:1:02BA``) and an IMU (BNO055); and the
failsafe inputs ArduSub watches (``sim.operator.failsafe``): the servo supply's battery through an
INA219 (``battery=ina219:1[:0x40]``) and a leak detector on a GPIO
(``leak=gpio:17[:high|low]``), reported as the simulated board reports them: BATTERY_STATUS
and NAMED_VALUE_INT "LEAK" (1 wet); with a BNO055, the enclosure's temperature (its die
temperature) as SCALED_PRESSURE2 (ArduSub's internal barometer message) with press_abs NaN,
"no enclosure barometer" -- the client reads NaN as unknown, never as a pressure.
:meth:`SensorSet.failsafe_inputs` gives the board's own status the battery voltage and the
leak (SQUID_BOARD_STATUS supply_voltage, SQUID_FAULT_LEAK), fresh or not at all.

A poll thread reads them at ``rate_hz`` (10 Hz, the telemetry rate) and keeps the latest
reading with its time; :meth:`SensorSet.telemetry` turns a reading younger than
``max_age_s`` into telemetry -- ATTITUDE from the IMU, SCALED_PRESSURE (absolute pressure,
pressure above the surface's, water temperature) from the depth sensor -- and a stale one
into nothing: the board never passes an old measurement off as current.  Without sensors
the board sends neither, and SQUID_BOARD_INFO's flags say which it has (4 depth, 8 IMU).
"""

from __future__ import annotations

import math
import threading
import time

from protocols.board.sensors.bno055 import BNO055
from protocols.board.sensors.ina219 import INA219Battery, battery_status
from protocols.board.sensors.leak import LeakDetector
from protocols.board.sensors.ms5837 import MS5837
from protocols.wire import codec
from protocols.wire import messages as m
from sim.core.errors import InputError

MSG_SCALED_PRESSURE = 29
MSG_SCALED_PRESSURE2 = 137
MSG_BATTERY_STATUS = 147
MSG_NAMED_VALUE_INT = 252


class SensorSet:
    def __init__(self, depth=None, imu=None, rate_hz: float = 10.0, max_age_s: float = 0.5,
                 battery=None, leak=None):
        self.depth, self.imu = depth, imu
        self.battery, self.leak = battery, leak  # ina219.INA219Battery, leak.LeakDetector
        self._battery = None    # (t, BatteryReading)
        self._leak = None       # (t, bool)
        self.period = 1.0 / rate_hz
        self.max_age_s = max_age_s
        self._lock = threading.Lock()
        self._pressure = None   # (t, Reading, depth_m)
        self._attitude = None   # (t, tuple)
        self._enclosure = None  # (t, °C): the IMU's die temperature
        self.errors = 0
        self._stop = threading.Event()
        self._thread = None

    @property
    def flags(self) -> int:
        return (4 if self.depth is not None else 0) | (8 if self.imu is not None else 0)

    def start(self) -> None:
        if self.depth is not None and self.depth.prom is None:
            self.depth.init()
        if self.imu is not None and self.imu._dev is None:
            self.imu.init()
        for part in (self.battery, self.leak):
            if part is not None and part._dev is None:
                part.init()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sensors", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2)
        if self.leak is not None:
            self.leak.close()  # the GPIO back to the system

    def poll(self) -> None:
        """One reading of each sensor (the thread's step; tests call it directly)."""
        if self.depth is not None:
            try:
                r = self.depth.read()
                with self._lock:
                    self._pressure = (time.monotonic(), r, self.depth.depth_m(r))
            except OSError:
                self.errors += 1
        if self.imu is not None:
            try:
                a = self.imu.read()
                if a is not None:
                    with self._lock:
                        self._attitude = (time.monotonic(), a)
                temperature = self.imu.temperature_c()
                with self._lock:
                    self._enclosure = (time.monotonic(), temperature)
            except OSError:
                self.errors += 1
        for name in ("battery", "leak"):
            part = getattr(self, name)
            if part is None:
                continue
            try:
                value = part.read()
            except OSError:
                self.errors += 1
                continue
            with self._lock:
                setattr(self, "_" + name, (time.monotonic(), value))

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            self.poll()
            self._stop.wait(max(0.0, self.period - (time.monotonic() - t0)))

    def latest(self):
        """(pressure entry or None, attitude entry or None), each only if fresh."""
        now = time.monotonic()
        with self._lock:
            p, a = self._pressure, self._attitude
        p = p if p is not None and now - p[0] <= self.max_age_s else None
        a = a if a is not None and now - a[0] <= self.max_age_s else None
        return p, a

    def _fresh(self, entry, now: float):
        return entry[1] if entry is not None and now - entry[0] <= self.max_age_s else None

    def failsafe_inputs(self) -> dict:
        """For the board's status (``BoardCore.failsafe_inputs``): ``voltage_v`` where a
        battery monitor is fitted, ``leak`` where a detector is -- each None while its
        reading is older than ``max_age_s`` (not known, never the last value as now)."""
        now = time.monotonic()
        with self._lock:
            battery, leak = self._battery, self._leak
        out = {}
        if self.battery is not None:
            reading = self._fresh(battery, now)
            out["voltage_v"] = None if reading is None else reading.voltage_v
        if self.leak is not None:
            out["leak"] = self._fresh(leak, now)
        return out

    def telemetry(self, ms: int) -> list:
        out = []
        p, a = self.latest()
        now = time.monotonic()
        with self._lock:
            battery, leak, enclosure = self._battery, self._leak, self._enclosure
        if battery is not None and now - battery[0] <= self.max_age_s:

            out.append(codec.raw(MSG_BATTERY_STATUS, battery_status(battery[1])))
        if leak is not None and now - leak[0] <= self.max_age_s:  # stale: nothing, not "dry"
            out.append(codec.raw(MSG_NAMED_VALUE_INT, {"time_boot_ms": ms, "value": int(leak[1]),
                                                      "name": b"LEAK"}))
        temperature = self._fresh(enclosure, now)
        if temperature is not None:  # no enclosure barometer: pressure NaN, "unknown"
            out.append(codec.raw(MSG_SCALED_PRESSURE2, {
                "time_boot_ms": ms, "press_abs": math.nan, "press_diff": math.nan,
                "temperature": int(round(temperature * 100)), "temperature_press_diff": 0}))
        if a is not None:
            out.append(m.Attitude(ms, *a[1]))
        if p is not None:
            reading = p[1]  # (p[2]: depth in m, for a client that wants it computed here)
            surface = self.depth.surface_mbar or reading.pressure_mbar
            out.append(codec.raw(MSG_SCALED_PRESSURE, {
                "time_boot_ms": ms, "press_abs": reading.pressure_mbar,   # hPa = mbar
                "press_diff": reading.pressure_mbar - surface,
                "temperature": int(round(reading.temperature_c * 100)),   # cdegC
                "temperature_press_diff": 0}))
        return out


def open_sensors(text: str) -> SensorSet:
    """``depth=ms5837:BUS[:30BA|02BA],imu=bno055:BUS[:ADDR],battery=ina219:BUS[:ADDR],
    leak=gpio:PIN[:high|low]`` -> an unstarted SensorSet."""
    depth = imu = battery = leak = None
    for item in text.split(","):
        role, _, spec = item.partition("=")
        kind, _, rest = spec.partition(":")
        bus_text, _, opt = rest.partition(":")
        if not bus_text.isdigit():
            raise InputError(f"--sensors {item!r}: ROLE=KIND:BUS, e.g. depth=ms5837:1 or imu=bno055:1")
        bus = int(bus_text)
        if role == "leak" and kind == "gpio":
            if opt.lower() not in ("", "high", "low"):
                raise InputError(f"--sensors {item!r}: the leak detector's level is high or low")

            leak = LeakDetector(bus, active_high=opt.lower() != "low")
            continue
        if role == "battery" and kind == "ina219":
            try:
                import adafruit_ina219  # noqa: F401
                from adafruit_extended_bus import ExtendedI2C
            except ImportError:
                raise InputError("the INA219 needs the extra: pip install 'squidctl[sensors]'") from None

            try:
                i2c = ExtendedI2C(bus)
            except (ValueError, OSError) as exc:
                raise InputError(f"cannot open I²C bus {bus}: {exc}") from None
            battery = INA219Battery(i2c, int(opt, 0) if opt else 0x40)
            continue
        if role == "depth" and kind == "ms5837":
            try:
                from smbus2 import SMBus
            except ImportError:
                raise InputError("the MS5837 needs the extra: pip install 'squidctl[sensors]'") from None

            try:
                handle = SMBus(bus)
            except OSError as exc:
                raise InputError(f"cannot open I²C bus {bus} (/dev/i2c-{bus}): {exc.strerror}") from None
            depth = MS5837(handle, model=(opt or "30BA").upper())
        elif role == "imu" and kind == "bno055":
            try:
                from adafruit_extended_bus import ExtendedI2C
            except ImportError:
                raise InputError("the BNO055 needs the extra: pip install 'squidctl[sensors]'") from None

            try:
                i2c = ExtendedI2C(bus)
            except (ValueError, OSError) as exc:
                raise InputError(f"cannot open I²C bus {bus}: {exc}") from None
            imu = BNO055(i2c, int(opt, 0) if opt else 0x28)
        else:
            raise InputError(f"--sensors {item!r}: known sensors are depth=ms5837:BUS, "
                             "imu=bno055:BUS, battery=ina219:BUS and leak=gpio:PIN")
    return SensorSet(depth, imu, battery=battery, leak=leak)
