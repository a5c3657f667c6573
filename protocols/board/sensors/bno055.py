"""Bosch BNO055 absolute orientation (9-DOF fusion, NDOF mode) through Adafruit's
CircuitPython driver (``adafruit-circuitpython-bno055``) on Blinka's Linux I²C:
``squidctl[sensors]``.

The driver gives Euler angles (heading, roll, pitch; degrees, 1/16° a count) and the
gyroscope (rad/s).  Converted to MAVLink's ATTITUDE (FRD body, NED world, radians): yaw =
heading wrapped to ±π (the BNO055's heading is clockwise from magnetic north, as NED's yaw),
roll = roll, pitch = pitch, rates = gyro x, y, z.  That holds for the chip mounted with its
axes as the BNO055 datasheet's default P1 placement and x forward; docs/hardware.md says
how to check the signs on the robot (nose down: pitch < 0 in MAVLink).

The chip's die temperature (the driver's ``temperature``: register TEMP 0x34, a signed byte,
1 °C a count in the power-on unit selection) is the enclosure temperature ArduSub watches
(``FS_TEMP_MAX``): the BNO055 sits inside the hull with the electronics that warm it.
"""

from __future__ import annotations

import math

from sim.core.errors import InputError


class BNO055:
    def __init__(self, i2c, address: int = 0x28):
        self.i2c = i2c
        self.address = address
        self._dev = None

    def init(self) -> BNO055:
        import adafruit_bno055

        try:
            self._dev = adafruit_bno055.BNO055_I2C(self.i2c, address=self.address)
        except (RuntimeError, OSError, ValueError) as exc:
            raise InputError(f"no BNO055 answers at 0x{self.address:02x}: {exc}") from None
        return self

    def read(self):
        """(roll, pitch, yaw, rollspeed, pitchspeed, yawspeed) in rad and rad/s, or None while
        the chip has no fused orientation yet."""
        heading, roll, pitch = self._dev.euler
        gx, gy, gz = self._dev.gyro
        if None in (heading, roll, pitch, gx, gy, gz):
            return None
        yaw = math.radians(heading)
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        return (math.radians(roll), math.radians(pitch), yaw, gx, gy, gz)

    def temperature_c(self) -> float:
        """The die temperature in °C (whole degrees: the chip's resolution)."""
        return float(self._dev.temperature)

    @property
    def calibration_status(self):
        return self._dev.calibration_status
