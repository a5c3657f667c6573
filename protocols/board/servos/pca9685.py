"""PCA9685 16-channel PWM boards on Linux I²C through Adafruit's CircuitPython driver
(``adafruit-circuitpython-pca9685``; the bus from Blinka's ``adafruit_extended_bus.ExtendedI2C``
by bus number): ``squidctl[pca9685]``.

``pca9685:1:0x40,0x41,0x42`` is /dev/i2c-1 with three boards (48 channels; calibration
channel ``c`` is channel ``c mod 16`` of the board at the ``c // 16``-th address).  The frame
is 50 Hz (PRE_SCALE = round(25 MHz / (4096 · 50)) − 1 = 121, i.e. 50.03 Hz on the internal
oscillator); a pulse of ``p`` µs is LEDn_OFF = round(p / period · 4096) counts after
LEDn_ON = 0, 4.9 µs a count.  Adafruit's driver writes one channel per I²C transaction
(address, register, four bytes); only channels whose count changed are written, so a fin
holding still costs no bus time.
"""

from __future__ import annotations

import numpy as np

from protocols.board.servos.base import ServoDriver
from protocols.board.servos.calibration import Calibration
from protocols.board.servos.registry import SpecError
from sim.core.errors import InputError

CHANNELS_PER_BOARD = 16
PWM_FREQUENCY_HZ = 50.0
I2C_FREQUENCY_HZ = 400_000
BYTES_PER_CHANNEL_WRITE = 6  # address byte, LED0_ON_L + 4*n register byte, ON_L ON_H OFF_L OFF_H


class PCA9685Driver(ServoDriver):
    """Up to N PCA9685 boards on one bus.  ``i2c``: a busio-compatible I²C object (Blinka's,
    or a test's fake bus); None opens ``/dev/i2c-<bus>`` through ``adafruit_extended_bus``."""

    name = "pca9685"
    units = "us"

    def __init__(self, calibration: Calibration, bus: int = 1,
                 addresses: tuple[int, ...] = (0x40, 0x41, 0x42), i2c=None,
                 frequency_hz: float = PWM_FREQUENCY_HZ, i2c_frequency_hz: int = I2C_FREQUENCY_HZ):
        super().__init__(calibration)
        if calibration.units != "us":
            raise InputError("the PCA9685 takes pulse widths: use a calibration with units = \"us\"")
        self.bus = bus
        self.addresses = tuple(addresses)
        self.frequency_hz = frequency_hz
        self.i2c_frequency_hz = i2c_frequency_hz
        boards = calibration.channels // CHANNELS_PER_BOARD
        if boards.max() >= len(self.addresses):
            raise InputError(f"the calibration uses channel {int(calibration.channels.max())}: "
                             f"{int(boards.max()) + 1} PCA9685 boards, {len(self.addresses)} "
                             "address(es) given")
        self._board = boards
        self._local = calibration.channels % CHANNELS_PER_BOARD
        self._i2c = i2c
        self._pcas = []
        self._channels = []
        self._last = np.full(len(calibration.outputs), -1, dtype=int)
        self.period_us = 1e6 / frequency_hz
        self.channel_writes = 0

    @property
    def bytes_per_update(self) -> int:
        """All 38 channels changed (the worst case; unchanged channels are not written)."""
        return BYTES_PER_CHANNEL_WRITE * len(self.calibration.outputs)

    @property
    def bus_bytes_per_s(self) -> float:
        # nine clocks a byte (eight bits and the acknowledge), plus start and stop per
        # transaction: 56 clocks per 6-byte channel write
        return self.i2c_frequency_hz / (56.0 / BYTES_PER_CHANNEL_WRITE)

    def open(self) -> PCA9685Driver:
        from adafruit_pca9685 import PCA9685

        if self._i2c is None:
            try:
                from adafruit_extended_bus import ExtendedI2C
            except ImportError:
                raise InputError("the PCA9685 driver needs the extra: pip install "
                                 "'squidctl[pca9685]'") from None
            try:
                self._i2c = ExtendedI2C(self.bus, frequency=self.i2c_frequency_hz)
            except (ValueError, OSError) as exc:
                raise InputError(f"cannot open I²C bus {self.bus}: {exc}") from None
        for addr in self.addresses:
            try:
                pca = PCA9685(self._i2c, address=addr)
                pca.frequency = self.frequency_hz
            except (ValueError, OSError) as exc:
                raise InputError(f"no PCA9685 answers at 0x{addr:02x} on I²C bus {self.bus}: "
                                 f"{exc}") from None
            self._pcas.append(pca)
        # the frame the chip really runs (PRE_SCALE is an integer): pulses against it
        self.period_us = 1e6 / self._pcas[0].frequency
        self._channels = [self._pcas[b].channels[int(c)]
                          for b, c in zip(self._board, self._local, strict=True)]
        return self

    def counts(self, outputs: np.ndarray) -> np.ndarray:
        """LEDn_OFF counts (LEDn_ON = 0) for pulse widths in µs."""
        return np.clip(np.rint(np.asarray(outputs) / self.period_us * 4096.0), 1, 4095).astype(int)

    def write(self, outputs: np.ndarray) -> None:
        counts = self.counts(outputs)
        changed = np.flatnonzero(counts != self._last)
        for i in changed:
            # duty_cycle is 16 bit; Adafruit's driver keeps its top 12 bits as LEDn_OFF
            self._channels[i].duty_cycle = int(counts[i]) << 4
        self._last[changed] = counts[changed]
        self.channel_writes += len(changed)
        self.bytes_written += BYTES_PER_CHANNEL_WRITE * len(changed)
        self.writes += 1

    def close(self) -> None:
        self._pcas = []
        self._channels = []


# --- the registry's contract (protocols.board.servos.registry) --------------------------------------
DRIVER = PCA9685Driver


def spec_options(args: str) -> dict:
    """``pca9685:BUS[:ADDR,…]`` -> PCA9685Driver's keyword arguments."""
    bus, _, addrs = args.partition(":")
    if not bus.isdigit():
        raise SpecError("the I²C bus is a number (/dev/i2c-N)")
    try:
        addresses = tuple(int(a, 0) for a in (addrs or "0x40,0x41,0x42").split(","))
    except ValueError:
        raise SpecError("addresses like 0x40,0x41,0x42") from None
    if any(not 0x40 <= a <= 0x7F for a in addresses) or len(set(addresses)) != len(addresses):
        raise SpecError("PCA9685 addresses are distinct, 0x40..0x7f")
    return {"bus": int(bus), "addresses": addresses}
