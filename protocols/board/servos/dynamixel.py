"""ROBOTIS Dynamixel servos (Protocol 2.0, X series control table) through ROBOTIS's
``dynamixel-sdk``: ``squidctl[dynamixel]``.

``dynamixel:/dev/ttyUSB0@1000000``: one RS-485/TTL bus at 1 Mbps; calibration channel ``c``
is the servo with ID ``c + 1``.  One update is one **Sync Write** of Goal Position (address
116, 4 bytes) to all 38 servos (14 + 5·38 = 204 bytes); the present positions come back
with one **Sync Read** of Present Position (address 132, 4 bytes; 14 + 38 bytes out, 38
status packets of 15 bytes back), so the board reports the angles the servos really are at.
Positions are ticks, 4096 a turn (calibration ``units = "position"``: neutral 2048,
4096/360 ticks a degree).  Torque is enabled on each servo when the driver opens.
"""

from __future__ import annotations

import numpy as np

from protocols.board.servos.base import ServoDriver
from protocols.board.servos.calibration import Calibration
from protocols.board.servos.registry import SpecError, ports_and_baud
from protocols.links.transport import _open_error
from sim.core.errors import InputError

ADDR_TORQUE_ENABLE = 64
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_POSITION = 132
POSITION_BYTES = 4
SYNC_WRITE_OVERHEAD = 14   # FF FF FD 00 ID LEN(2) INST ADDR(2) DLEN(2) CRC(2)
STATUS_OVERHEAD = 11       # FF FF FD 00 ID LEN(2) 0x55 ERR CRC(2)


class DynamixelDriver(ServoDriver):
    name = "dynamixel"
    units = "position"
    reads_positions = True

    def __init__(self, calibration: Calibration, port: str, baud: int = 1_000_000,
                 protocol: float = 2.0):
        super().__init__(calibration)
        if calibration.units != "position":
            raise InputError("Dynamixel servos take positions: use a calibration with "
                             "units = \"position\" (squidctl board calibrate --servos dynamixel:…)")
        self.port_name = port
        self.baud = int(baud)
        self.protocol = protocol
        self.ids = [int(c) + 1 for c in calibration.channels]
        if max(self.ids) > 252:
            raise InputError("Dynamixel IDs go up to 252: calibration channels 0..251")
        self._port = self._packet = self._write = self._read = None
        self.read_failures = 0

    @property
    def bytes_per_update(self) -> int:
        return SYNC_WRITE_OVERHEAD + (1 + POSITION_BYTES) * len(self.ids)

    @property
    def bytes_per_read(self) -> int:
        n = len(self.ids)
        return SYNC_WRITE_OVERHEAD + n + n * (STATUS_OVERHEAD + POSITION_BYTES)

    @property
    def bus_bytes_per_s(self) -> float:
        return self.baud / 10.0

    def max_rate_hz(self, read_hz: float = 0.0) -> float:
        """Sync Writes a second that fit beside ``read_hz`` Sync Reads."""
        return (self.bus_bytes_per_s - read_hz * self.bytes_per_read) / self.bytes_per_update

    def open(self) -> DynamixelDriver:
        try:
            import dynamixel_sdk as dxl
        except ImportError:
            raise InputError("the Dynamixel driver needs the extra: pip install "
                             "'squidctl[dynamixel]'") from None
        self._dxl = dxl
        port = dxl.PortHandler(self.port_name)
        try:
            opened = port.openPort() and port.setBaudRate(self.baud)
        except Exception as exc:  # noqa: BLE001 - pyserial's errors, one line

            raise _open_error(self.port_name, exc) from None
        if not opened:
            raise InputError(f"cannot open {self.port_name} at {self.baud} baud")
        self._port = port
        self._packet = dxl.PacketHandler(self.protocol)
        for dxl_id in self.ids:
            result, error = self._packet.write1ByteTxRx(port, dxl_id, ADDR_TORQUE_ENABLE, 1)
            if result != dxl.COMM_SUCCESS or error:
                self.close()
                raise InputError(f"Dynamixel ID {dxl_id} on {self.port_name} did not enable "
                                 f"its torque: {self._packet.getTxRxResult(result) if result else self._packet.getRxPacketError(error)}")
        self._write = dxl.GroupSyncWrite(port, self._packet, ADDR_GOAL_POSITION, POSITION_BYTES)
        self._read = dxl.GroupSyncRead(port, self._packet, ADDR_PRESENT_POSITION, POSITION_BYTES)
        for dxl_id in self.ids:
            self._write.addParam(dxl_id, bytes(POSITION_BYTES))
            self._read.addParam(dxl_id)
        return self

    def write(self, outputs: np.ndarray) -> None:
        ticks = np.rint(np.asarray(outputs)).astype(np.int64)
        for dxl_id, t in zip(self.ids, ticks, strict=True):
            self._write.changeParam(dxl_id, int(t).to_bytes(4, "little", signed=True))
        result = self._write.txPacket()
        if result != self._dxl.COMM_SUCCESS:
            raise OSError(f"Dynamixel sync write failed: {self._packet.getTxRxResult(result)}")
        self.bytes_written += self.bytes_per_update
        self.writes += 1

    def read_outputs(self) -> np.ndarray | None:
        """Present positions (ticks) of all servos; None when the Sync Read failed."""
        result = self._read.txRxPacket()
        if result != self._dxl.COMM_SUCCESS:
            self.read_failures += 1
            return None
        out = np.empty(len(self.ids))
        for k, dxl_id in enumerate(self.ids):
            if not self._read.isAvailable(dxl_id, ADDR_PRESENT_POSITION, POSITION_BYTES):
                self.read_failures += 1
                return None
            raw = self._read.getData(dxl_id, ADDR_PRESENT_POSITION, POSITION_BYTES)
            out[k] = raw - (1 << 32) if raw >= 1 << 31 else raw
        return out

    def close(self) -> None:
        if self._port is not None:
            try:
                self._port.closePort()
            except Exception:  # noqa: BLE001 - closing
                pass
            self._port = None


# --- the registry's contract (protocols.board.servos.registry) --------------------------------------
DRIVER = DynamixelDriver


def spec_options(args: str) -> dict:
    """``dynamixel:PORT[@BAUD]`` -> DynamixelDriver's keyword arguments."""
    ports, baud = ports_and_baud(args, 1_000_000)
    if len(ports) != 1:
        raise SpecError("one Dynamixel bus (dynamixel:PORT@BAUD)")
    return {"port": ports[0], "baud": baud}
