"""What every servo driver is: 38 calibrated outputs in (µs or position ticks, in
:data:`protocols.board.servos.calibration.OUTPUT_NAMES` order), one bus update out.

A driver never converts angles (the calibration does, :class:`CalibratedSink`) and never
decides anything about safety (the board core does); it moves bytes to the hardware as fast
as the bus allows and says how many bytes one update costs (``bytes_per_update``), the figure
that bounds its update rate.  Its errors surface as exceptions from ``write`` (OSError from
the bus or port, a Dynamixel's failed Sync Write) and as ``None`` from ``read_outputs``; the
board runtime turns both into SQUID_FAULT_SERVO_DRIVER (``BoardCore.note_servo_update``).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from protocols.board.servos.calibration import Calibration


class ServoDriver:
    """Base class.  ``open()`` before the first ``write``; ``close()`` leaves the servos
    where they are (the board wrote neutral, the flat fin, before closing)."""

    name = "driver"
    units = "us"  # what write() takes: "us" pulse widths or "position" ticks
    reads_positions = False  # read_outputs() reports the servos' true positions

    def __init__(self, calibration: Calibration):
        self.calibration = calibration
        self.writes = 0
        self.bytes_written = 0

    @property
    def bytes_per_update(self) -> int:
        """Bytes on the bus for one update of all 38 outputs."""
        raise NotImplementedError

    @property
    def bus_bytes_per_s(self) -> float | None:
        """The bus's payload capacity (bytes/s), for the update-rate bound; None unknown."""
        return None

    def max_rate_hz(self, read_hz: float = 0.0) -> float | None:
        """The most updates a second the bus carries (None: no bus limit).  A board asking
        for more would queue updates in the serial buffer and fall ever further behind --
        the fins' failsafe with them -- so ``board serve`` refuses such a ``--rate``."""
        if not self.bus_bytes_per_s or not self.bytes_per_update:
            return None
        return self.bus_bytes_per_s / self.bytes_per_update

    @property
    def calibrated(self) -> bool:
        """Whether the servos behind this driver run on a loaded calibration
        (:attr:`Calibration.loaded`): what the board reports as SQUID_BOARD_INFO flag 64."""
        return self.calibration.loaded

    def open(self) -> ServoDriver:
        return self

    def write(self, outputs: np.ndarray) -> None:
        raise NotImplementedError

    def read_outputs(self) -> np.ndarray | None:
        """The servos' present positions in output units, where the hardware reports them
        (Dynamixel); None where it cannot (PWM servos are open loop)."""
        return None

    def close(self) -> None:
        pass

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()


class CalibratedSink:
    """The board core's servo sink on a driver: angles and piston volumes through the
    calibration (clipped to each output's hard min/max) to the driver.  Thread-safe; records
    when the last write finished (``last_write_t``) and how long writes take."""

    def __init__(self, driver: ServoDriver):
        self.driver = driver
        self.calibration = driver.calibration
        self._out = np.empty(len(self.calibration.outputs))
        self._lock = threading.Lock()
        self.last_write_t = 0.0
        self.last_outputs = self.calibration.neutral_outputs().copy()

    def write(self, angles_deg, pistons_ml) -> None:
        with self._lock:
            out = self.calibration.to_outputs(angles_deg, pistons_ml, out=self._out)
            self.driver.write(out)
            self.last_outputs[:] = out
            self.last_write_t = time.monotonic()

    def neutral(self) -> None:
        """Every output to its neutral: the flat fin, caudal straight, pistons at 0 mL."""
        with self._lock:
            out = self.calibration.neutral_outputs()
            self.driver.write(out)
            self.last_outputs[:] = out
            self.last_write_t = time.monotonic()

    def close(self) -> None:
        self.driver.close()
