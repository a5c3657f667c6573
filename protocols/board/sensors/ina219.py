"""TI INA219 current/voltage monitor on the servo supply through Adafruit's CircuitPython
driver (``adafruit-circuitpython-ina219``) on Blinka's Linux I²C: ``squidctl[sensors]``.

The driver's 32 V / 2 A calibration (its default) assumes the breakout's 0.1 Ω shunt: current
LSB 0.1 mA, ±3.2 A at the PGA's ±320 mV.  Another shunt (a servo supply draws more than 3 A
when every ray moves) scales the current by 0.1 Ω / ``shunt_ohms``.

Reported as the simulated board reports it (``protocols.board.sensors.simulated``): BATTERY_STATUS
with the supply voltage (bus + shunt voltage: the pack's side of the shunt), the current, the
mAh used since start (integrated here, at each reading) and the % left from ``capacity_mah``
(-1, unknown, when no capacity is given: never a made-up figure).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from sim.core.errors import InputError

ADDRESS = 0x40
DRIVER_SHUNT_OHMS = 0.1  # what the driver's calibration assumes


@dataclass(frozen=True)
class BatteryReading:
    voltage_v: float
    current_a: float
    consumed_mah: float
    remaining_pct: int | None


class INA219Battery:
    def __init__(self, i2c, address: int = ADDRESS, shunt_ohms: float = DRIVER_SHUNT_OHMS,
                 capacity_mah: float | None = None, clock=time.monotonic):
        if not shunt_ohms > 0:
            raise InputError("INA219 shunt must be > 0 Ω")
        self.i2c, self.address = i2c, address
        self.scale = DRIVER_SHUNT_OHMS / shunt_ohms
        self.capacity_mah = capacity_mah
        self.clock = clock
        self._dev = None
        self._consumed_mah = 0.0
        self._last: tuple[float, float] | None = None  # (time, current A)

    def init(self) -> INA219Battery:
        import adafruit_ina219

        try:
            self._dev = adafruit_ina219.INA219(self.i2c, addr=self.address)
        except (RuntimeError, OSError, ValueError) as exc:
            raise InputError(f"no INA219 answers at 0x{self.address:02x}: {exc}") from None
        return self

    def read(self) -> BatteryReading:
        if self._dev is None:
            self.init()
        dev = self._dev
        volts = dev.bus_voltage + dev.shunt_voltage
        amps = dev.current / 1000.0 * self.scale  # the driver gives mA
        now = self.clock()
        if self._last is not None and now > self._last[0]:  # trapezoid between readings
            self._consumed_mah += 0.5 * (amps + self._last[1]) * (now - self._last[0]) / 3.6
        self._last = (now, amps)
        remaining = None
        if self.capacity_mah:
            remaining = int(round(max(0.0, 100.0 * (1.0 - self._consumed_mah / self.capacity_mah))))
        return BatteryReading(volts, amps, self._consumed_mah, remaining)


def battery_status(reading: BatteryReading) -> dict:
    """BATTERY_STATUS's fields as the simulated board packs them."""
    mv = min(max(int(round(reading.voltage_v * 1000)), 0), 65534)
    return {"current_consumed": int(round(reading.consumed_mah)), "energy_consumed": -1,
            "temperature": 0x7FFF, "voltages": [mv] + [0xFFFF] * 9,
            "current_battery": int(round(reading.current_a * 100)), "id": 0,
            "battery_function": 1, "type": 3,
            "battery_remaining": -1 if reading.remaining_pct is None else reading.remaining_pct,
            "time_remaining": 0, "charge_state": 1, "voltages_ext": [0] * 4, "mode": 0,
            "fault_bitmask": 0}
