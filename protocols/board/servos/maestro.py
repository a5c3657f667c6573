"""Pololu Maestro servo controllers over USB serial (pyserial): ``squidctl[maestro]``.

The Maestro's serial protocol (Pololu, "Maestro Servo Controller User's Guide", sec. 5.e
"Serial Servo Commands"):

* targets are in quarter-microseconds, 14 bits sent as two 7-bit bytes (low, high);
* **Set Multiple Targets** (Mini Maestro 12/18/24): compact protocol
  ``0x9F, count, first channel, low, high, low, high, …`` -- one command updates a run of
  consecutive channels of one board;
* the Pololu protocol addresses one of several boards daisy-chained on one line:
  ``0xAA, device number, 0x1F (the command with its top bit cleared), …``.

38 outputs need two Mini Maestro 24s: either one per port (``maestro:/dev/ttyACM0,/dev/ttyACM1``,
compact protocol) or daisy-chained on one port (``maestro:/dev/ttyACM0``: channels 0-23 on
device 12, 24-47 on device 13, Pololu protocol).  A calibration channel ``c`` is channel
``c mod 24`` of board ``c // 24``.  No Python package for the Maestro is maintained on PyPI
(the ones there are single-file scripts without Set Multiple Targets), so the few bytes are
built here, on pyserial.
"""

from __future__ import annotations

import numpy as np

from protocols.board.servos.base import ServoDriver
from protocols.board.servos.calibration import Calibration
from protocols.board.servos.registry import SpecError, ports_and_baud
from protocols.links.transport import _open_error
from sim.core.errors import InputError

SET_MULTIPLE_TARGETS = 0x9F
POLOLU_START = 0xAA
DEFAULT_DEVICE_NUMBERS = (12, 13)
CHANNELS_PER_BOARD = 24          # Mini Maestro 24
MAX_TARGET_QUARTER_US = 0x3FFF   # 14 bits


def multiple_targets(first_channel: int, quarter_us, device: int | None = None) -> bytes:
    """One Set Multiple Targets command (compact, or Pololu protocol with ``device``)."""
    body = bytearray([len(quarter_us), first_channel])
    for q in quarter_us:
        q = int(q)
        body += bytes([q & 0x7F, (q >> 7) & 0x7F])
    head = bytes([SET_MULTIPLE_TARGETS]) if device is None else bytes(
        [POLOLU_START, device & 0x7F, SET_MULTIPLE_TARGETS & 0x7F])
    return head + bytes(body)


class MaestroDriver(ServoDriver):
    """Pololu Mini Maestro boards; ``ports``: one path (boards daisy-chained) or one per board."""

    name = "maestro"
    units = "us"

    def __init__(self, calibration: Calibration, ports: list[str], baud: int = 115200,
                 devices: tuple[int, ...] = DEFAULT_DEVICE_NUMBERS,
                 channels_per_board: int = CHANNELS_PER_BOARD):
        super().__init__(calibration)
        if calibration.units != "us":
            raise InputError("the Maestro takes pulse widths: use a calibration with units = \"us\"")
        self.ports_names = list(ports)
        self.baud = int(baud)
        self.channels_per_board = channels_per_board
        boards = sorted({int(c) // channels_per_board for c in calibration.channels})
        n_boards = boards[-1] + 1
        self.daisy_chain = len(self.ports_names) == 1 and n_boards > 1
        if not self.daisy_chain and len(self.ports_names) < n_boards:
            raise InputError(f"the calibration uses {n_boards} Maestro boards "
                             f"({channels_per_board} channels each) but {len(self.ports_names)} "
                             "port(s) were given")
        if self.daisy_chain and n_boards > len(devices):
            raise InputError(f"{n_boards} daisy-chained Maestros need {n_boards} device numbers")
        # the commands of one update: (port index, device or None, first channel, outputs idx)
        self._plan: list[tuple[int, int | None, int, np.ndarray]] = []
        for board in boards:
            idx = np.flatnonzero(calibration.channels // channels_per_board == board)
            idx = idx[np.argsort(calibration.channels[idx])]
            local = calibration.channels[idx] % channels_per_board
            starts = [0] + [k for k in range(1, len(local)) if local[k] != local[k - 1] + 1]
            for a, b in zip(starts, starts[1:] + [len(local)], strict=True):
                port = 0 if self.daisy_chain else board
                device = devices[board] if self.daisy_chain else None
                self._plan.append((port, device, int(local[a]), idx[a:b]))
        self._ports = []

    @property
    def bytes_per_update(self) -> int:
        head = 3 if self.daisy_chain else 1
        return sum(head + 2 + 2 * len(idx) for _, _, _, idx in self._plan)

    @property
    def bus_bytes_per_s(self) -> float:
        return self.baud / 10.0  # 8N1: ten bit times per byte

    def open(self) -> MaestroDriver:
        import serial

        for name in self.ports_names:
            try:
                self._ports.append(serial.Serial(name, self.baud, timeout=0, write_timeout=0.5,
                                                 exclusive=True))
            except (serial.SerialException, OSError, ValueError) as exc:
                self.close()
                raise _open_error(name, exc) from None
        return self

    def encode(self, outputs: np.ndarray) -> list[bytes]:
        """The bytes of one update, per port."""
        q = np.clip(np.rint(np.asarray(outputs) * 4.0), 0, MAX_TARGET_QUARTER_US).astype(int)
        per_port = [bytearray() for _ in range(max(1, len(self.ports_names)))]
        for port, device, first, idx in self._plan:
            per_port[port] += multiple_targets(first, q[idx], device)
        return [bytes(b) for b in per_port]

    def write(self, outputs: np.ndarray) -> None:
        for port, data in zip(self._ports, self.encode(outputs), strict=False):
            if data:
                port.write(data)
                self.bytes_written += len(data)
        self.writes += 1

    def close(self) -> None:
        for port in self._ports:
            try:
                port.close()
            except OSError:
                pass
        self._ports = []


# --- the registry's contract (protocols.board.servos.registry) --------------------------------------
DRIVER = MaestroDriver


def spec_options(args: str) -> dict:
    """``maestro:PORT[,PORT2][@BAUD]`` -> MaestroDriver's keyword arguments."""
    ports, baud = ports_and_baud(args, 115200)
    if not ports:
        raise SpecError("no port")
    return {"ports": ports, "baud": baud}
