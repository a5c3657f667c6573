"""The far side of each servo bus, at the lowest layer its library exposes -- what the tests
and benchmarks/board_drivers.py drive the real drivers against:

* :class:`MaestroPty`: a pseudo-terminal whose far side decodes the Pololu Maestro serial
  protocol (compact and Pololu-protocol Set Target / Set Multiple Targets), per device and
  channel, in quarter-µs, stamped;
* :class:`DynamixelPty`: a pseudo-terminal speaking Dynamixel Protocol 2.0 as a chain of
  servos: instruction packets CRC-16-checked (its own CRC, not the SDK's), byte stuffing
  removed, WRITE / SYNC_WRITE / SYNC_READ / PING answered with status packets, present
  position = the last goal position;
* :class:`FakeI2CBus`: a busio-style I²C bus object for Adafruit's driver, with PCA9685
  register files (auto-increment) at given addresses, recording every write stamped.

Each can pace itself to its bus (``bytes_per_s``; I²C: clocks at ``i2c_hz``), so the update
rate measured through it is the one the real bus would allow.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

# --- pacing ---------------------------------------------------------------------------------


class Pace:
    """Owes bus time and sleeps it off in >= 0.5 ms pieces (sleep granularity)."""

    def __init__(self, bytes_per_s: float | None):
        self.bytes_per_s = bytes_per_s
        self._owed = 0.0
        self._t = time.perf_counter()

    def bytes(self, n: int) -> None:
        self.seconds(0.0 if not self.bytes_per_s else n / self.bytes_per_s)

    def seconds(self, s: float) -> None:
        if s <= 0:
            return
        now = time.perf_counter()
        # time that passed since the last transfer is time the bus was idle, not owed
        self._owed = max(0.0, self._owed - (now - self._t)) + s
        self._t = now
        if self._owed >= 0.0005:
            time.sleep(self._owed)
            self._t = time.perf_counter()
            self._owed = 0.0


class _PtyFar:
    def __init__(self):
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self.master)
        self.path = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.lock = threading.Lock()
        self.bytes_in = 0

    def start(self):
        self._thread.start()
        return self

    def _run(self):
        buf = bytearray()
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self.master, 256)  # small reads: fine-grained pacing
            except OSError:
                time.sleep(0.005)
                continue
            self.bytes_in += len(data)
            buf += data
            self.consume(buf, time.monotonic())

    def consume(self, buf: bytearray, t: float) -> None:
        raise NotImplementedError

    def close(self):
        self._stop.set()
        self._thread.join(2)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


# --- Pololu Maestro -------------------------------------------------------------------------
class MaestroPty(_PtyFar):
    """Decodes 0x84 (Set Target) and 0x9F (Set Multiple Targets), compact or behind
    0xAA + device number.  ``targets[(device, channel)]`` = quarter-µs; ``log`` = (t, device,
    first channel, [quarter-µs…]) per command.  Compact commands are device None."""

    def __init__(self, bytes_per_s: float | None = None):
        super().__init__()
        self.targets: dict[tuple[int | None, int], int] = {}
        self.log: list[tuple[float, int | None, int, list[int]]] = []
        self.errors: list[str] = []
        self.pace = Pace(bytes_per_s)

    def consume(self, buf, t):
        while buf:
            device, i = None, 0
            if buf[0] == 0xAA:
                if len(buf) < 3:
                    return
                device, cmd, i = buf[1], buf[2] | 0x80, 2
            else:
                cmd = buf[0]
            if cmd == 0x84:
                need = i + 4
                if len(buf) < need:
                    return
                ch, lo, hi = buf[i + 1], buf[i + 2], buf[i + 3]
                values, first = [lo | hi << 7], ch
            elif cmd == 0x9F:
                if len(buf) < i + 3:
                    return
                count, first = buf[i + 1], buf[i + 2]
                need = i + 3 + 2 * count
                if len(buf) < need:
                    return
                body = buf[i + 3:need]
                if any(b & 0x80 for b in body):
                    self.errors.append("data byte with its top bit set")
                values = [body[2 * k] | body[2 * k + 1] << 7 for k in range(count)]
            else:
                self.errors.append(f"unknown command byte 0x{buf[0]:02x}")
                del buf[:1]
                continue
            self.pace.bytes(need)
            with self.lock:
                for k, v in enumerate(values):
                    self.targets[(device, first + k)] = v
                self.log.append((time.monotonic(), device, first, values))
            del buf[:need]

    def pulse_us(self, device, channel) -> float:
        with self.lock:
            return self.targets[(device, channel)] / 4.0


# --- Dynamixel Protocol 2.0 -----------------------------------------------------------------
def dxl_crc16(data) -> int:
    """CRC-16 of Protocol 2.0 (polynomial 0x8005, init 0, not reflected: CRC-16/UMTS)."""
    crc = 0
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def _stuff(body: bytes) -> bytes:
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and out[-3:-1] == b"\xff\xff":
            out.append(0xFD)
    return bytes(out)


def _unstuff(body: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and out[-3:-1] == b"\xff\xff" and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1  # the stuffed 0xFD
        i += 1
    return bytes(out)


def status_packet(dxl_id: int, params: bytes = b"", error: int = 0) -> bytes:
    body = _stuff(bytes([0x55, error]) + params)
    head = b"\xff\xff\xfd\x00" + bytes([dxl_id]) + (len(body) + 2).to_bytes(2, "little")
    pkt = head + body
    return pkt + dxl_crc16(pkt).to_bytes(2, "little")


class DynamixelPty(_PtyFar):
    """Servos ``ids`` on one bus.  ``goal[id]``/``present[id]`` in ticks, ``torque[id]``;
    ``log`` = (t, instruction, {id: goal}) for every SYNC_WRITE; ``crc_errors`` counted."""

    GOAL, PRESENT, TORQUE = 116, 132, 64

    def __init__(self, ids, bytes_per_s: float | None = None, return_delay_s: float = 0.0):
        super().__init__()
        self.ids = set(ids)
        self.goal = {i: 2048 for i in ids}
        self.present = dict(self.goal)
        self.torque = {i: 0 for i in ids}
        self.log: list[tuple[float, int, dict]] = []
        self.crc_errors = 0
        self.sync_reads = 0
        self.pace = Pace(bytes_per_s)
        self.return_delay_s = return_delay_s

    def _reply(self, data: bytes) -> None:
        self.pace.bytes(len(data))
        os.write(self.master, data)

    def consume(self, buf, t):
        while True:
            start = buf.find(b"\xff\xff\xfd\x00")
            if start < 0:
                del buf[:max(0, len(buf) - 3)]
                return
            del buf[:start]
            if len(buf) < 7:
                return
            length = int.from_bytes(buf[5:7], "little")
            total = 7 + length
            if len(buf) < total:
                return
            pkt = bytes(buf[:total])
            del buf[:total]
            if dxl_crc16(pkt[:-2]) != int.from_bytes(pkt[-2:], "little"):
                self.crc_errors += 1
                continue
            self.pace.bytes(total)
            dxl_id, inst = pkt[4], pkt[7]
            params = _unstuff(pkt[8:-2])
            self._handle(dxl_id, inst, params)

    def _handle(self, dxl_id, inst, p):
        if inst == 0x01:  # PING
            if dxl_id in self.ids:
                self._reply(status_packet(dxl_id, bytes([0x06, 0x04, 0x2A])))  # XM430 model 1030
        elif inst == 0x03:  # WRITE addr(2) data…
            addr = int.from_bytes(p[:2], "little")
            data = p[2:]
            if dxl_id in self.ids:
                self._write(dxl_id, addr, data)
                self._reply(status_packet(dxl_id))
        elif inst == 0x83:  # SYNC_WRITE addr(2) len(2) [id data…]…
            addr, n = int.from_bytes(p[:2], "little"), int.from_bytes(p[2:4], "little")
            goals = {}
            for k in range(4, len(p), 1 + n):
                sid, data = p[k], p[k + 1:k + 1 + n]
                if sid in self.ids:
                    self._write(sid, addr, data)
                    if addr == self.GOAL:
                        goals[sid] = int.from_bytes(data, "little", signed=True)
            with self.lock:
                self.log.append((time.monotonic(), inst, goals))
        elif inst == 0x82:  # SYNC_READ addr(2) len(2) id…
            addr, n = int.from_bytes(p[:2], "little"), int.from_bytes(p[2:4], "little")
            self.sync_reads += 1
            out = bytearray()
            for sid in p[4:]:
                if sid not in self.ids:
                    continue
                if addr == self.PRESENT and n == 4:
                    value = self.present[sid].to_bytes(4, "little", signed=True)
                else:
                    value = bytes(n)
                if self.return_delay_s:
                    self.pace.seconds(self.return_delay_s)
                out += status_packet(sid, value)
            self._reply(bytes(out))

    def _write(self, sid, addr, data):
        with self.lock:
            if addr == self.GOAL and len(data) == 4:
                self.goal[sid] = int.from_bytes(data, "little", signed=True)
                self.present[sid] = self.goal[sid]  # an ideal servo: there at once
            elif addr == self.TORQUE and len(data) == 1:
                self.torque[sid] = data[0]


# --- PCA9685 on I²C -------------------------------------------------------------------------
class FakeI2CBus:
    """What busio.I2C offers Adafruit's drivers (try_lock, unlock, writeto, readfrom_into,
    writeto_then_readfrom, scan), over PCA9685 register files at ``addresses``.  ``writes``:
    (t, address, first register, bytes) per transaction.  ``i2c_hz``: pace at that clock
    (nine clocks a byte, two for start/stop, the address byte included)."""

    def __init__(self, addresses=(0x40, 0x41, 0x42), i2c_hz: float | None = None):
        self.regs = {a: bytearray(256) for a in addresses}
        for r in self.regs.values():
            r[0x00] = 0x11   # MODE1 at power-on: SLEEP | ALLCALL
            r[0xFE] = 0x1E   # PRE_SCALE at power-on (200 Hz)
        self.writes: list[tuple[float, int, int, bytes]] = []
        self._lock = threading.Lock()
        self._locked = False
        self.i2c_hz = i2c_hz
        self.clocks = 0
        self.pace = Pace(None)

    def _bus_time(self, n_bytes: int) -> None:
        clocks = 9 * (n_bytes + 1) + 2
        self.clocks += clocks
        if self.i2c_hz:
            self.pace.seconds(clocks / self.i2c_hz)

    def try_lock(self) -> bool:
        with self._lock:
            if self._locked:
                return False
            self._locked = True
            return True

    def unlock(self) -> None:
        with self._lock:
            self._locked = False

    def scan(self):
        return sorted(self.regs)

    def _dev(self, address):
        if address not in self.regs:
            raise OSError(121, "Remote I/O error")  # no ACK: what Linux reports
        return self.regs[address]

    def writeto(self, address, buffer, *, start=0, end=None):
        regs = self._dev(address)
        data = bytes(buffer[start:len(buffer) if end is None else end])
        self._bus_time(len(data))
        if not data:
            return
        reg = data[0]
        for k, b in enumerate(data[1:]):
            regs[(reg + k) & 0xFF] = b  # auto-increment (MODE1 AI)
        self.writes.append((time.monotonic(), address, reg, data[1:]))

    def readfrom_into(self, address, buffer, *, start=0, end=None):
        self._dev(address)
        end = len(buffer) if end is None else end
        self._bus_time(end - start)
        for k in range(start, end):
            buffer[k] = 0

    def writeto_then_readfrom(self, address, buffer_out, buffer_in, *, out_start=0, out_end=None,
                              in_start=0, in_end=None):
        regs = self._dev(address)
        out = bytes(buffer_out[out_start:len(buffer_out) if out_end is None else out_end])
        in_end = len(buffer_in) if in_end is None else in_end
        self._bus_time(len(out) + in_end - in_start)
        reg = out[0]
        for k in range(in_end - in_start):
            buffer_in[in_start + k] = regs[(reg + k) & 0xFF]

    # --- decoding the chip's registers back -------------------------------------------------
    def prescale(self, address) -> int:
        return self.regs[address][0xFE]

    def frequency_hz(self, address, oscillator_hz=25_000_000) -> float:
        return oscillator_hz / (4096 * (self.prescale(address) + 1))

    def on_off(self, address, channel) -> tuple[int, int]:
        r = self.regs[address]
        base = 0x06 + 4 * channel
        return (r[base] | r[base + 1] << 8, r[base + 2] | r[base + 3] << 8)

    def pulse_us(self, address, channel, oscillator_hz=25_000_000) -> float:
        on, off = self.on_off(address, channel)
        period_us = 1e6 / self.frequency_hz(address, oscillator_hz)
        return ((off - on) % 4096) * period_us / 4096.0


# --- MS5837 on SMBus ------------------------------------------------------------------------
class FakeMS5837Bus:
    """What ``smbus2.SMBus`` offers (write_byte, read_word_data, read_i2c_block_data) with an
    MS5837 at 0x76: its PROM (word 0's CRC-4 filled in) and the D1/D2 it will convert to."""

    def __init__(self, prom, d1, d2, address=0x76):
        from protocols.board.sensors.ms5837 import crc4

        prom = list(prom)
        prom[0] = (prom[0] & 0x0FFF) | crc4(prom) << 12
        self.prom, self.d1, self.d2, self.address = prom, d1, d2, address
        self._adc = 0
        self.commands: list[int] = []

    def _check(self, address):
        if address != self.address:
            raise OSError(121, "Remote I/O error")

    def write_byte(self, address, value):
        self._check(address)
        self.commands.append(value)
        if 0x40 <= value <= 0x4A:
            self._adc = self.d1
        elif 0x50 <= value <= 0x5A:
            self._adc = self.d2

    def read_word_data(self, address, register):
        self._check(address)
        w = self.prom[(register - 0xA0) // 2]
        return ((w & 0xFF) << 8) | (w >> 8)  # SMBus: low byte first

    def read_i2c_block_data(self, address, register, length):
        self._check(address)
        v, self._adc = self._adc, 0
        return [(v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF][:length]


class FakeBNO055Bus(FakeI2CBus):
    """A BNO055 at 0x28 (chip id 0xA0) behind the busio-style bus; ``set_euler`` and
    ``set_gyro`` put raw counts where Adafruit's driver reads them."""

    def __init__(self, address=0x28):
        super().__init__((address,))
        self.address = address
        self.regs[address][:] = bytes(256)
        self.regs[address][0x00] = 0xA0

    def set_euler(self, heading_deg, roll_deg, pitch_deg):
        import struct

        self.regs[self.address][0x1A:0x20] = struct.pack(
            "<hhh", round(heading_deg * 16), round(roll_deg * 16), round(pitch_deg * 16))

    def set_gyro(self, x, y, z):  # rad/s; the chip counts 1/16 °/s
        import math
        import struct

        self.regs[self.address][0x14:0x1A] = struct.pack(
            "<hhh", *[round(math.degrees(v) * 16) for v in (x, y, z)])


# --- INA219 on busio's I2C ------------------------------------------------------------------
class FakeINA219Bus(FakeI2CBus):
    """An INA219 at 0x40 behind the busio-style bus: 16-bit big-endian registers behind a
    pointer (datasheet §8.5), the current register computed as the chip does (shunt voltage ×
    calibration / 4096) from what :meth:`set_supply` puts on the shunt."""

    def __init__(self, address=0x40):
        super().__init__((address,))
        self.address = address
        self.words = {0x00: 0x399F, 0x01: 0, 0x02: 0, 0x03: 0, 0x04: 0, 0x05: 0}
        self.pointer = 0
        self.shunt_ohms = 0.1

    def set_supply(self, volts: float, amps: float, shunt_ohms: float = 0.1):
        """The pack at ``volts`` (its side of the shunt) driving ``amps`` through the shunt."""
        shunt_v = amps * shunt_ohms
        self.words[0x01] = round(shunt_v / 10e-6) & 0xFFFF                 # 10 µV LSB, signed
        self.words[0x02] = (round((volts - shunt_v) / 0.004) << 3) | 0x2   # 4 mV LSB, CNVR

    def _current_word(self) -> int:
        shunt = self.words[0x01] - (1 << 16) if self.words[0x01] & 0x8000 else self.words[0x01]
        return int(shunt * self.words[0x05] / 4096) & 0xFFFF

    def writeto(self, address, buffer, *, start=0, end=None):
        self._dev(address)
        data = bytes(buffer[start:len(buffer) if end is None else end])
        self._bus_time(len(data))
        if not data:
            return
        self.pointer = data[0]
        if len(data) >= 3:
            self.words[self.pointer] = data[1] << 8 | data[2]
        self.writes.append((time.monotonic(), address, data[0], data[1:]))

    def _word(self) -> int:
        return self._current_word() if self.pointer == 0x04 else self.words.get(self.pointer, 0)

    def readfrom_into(self, address, buffer, *, start=0, end=None):
        self._dev(address)
        end = len(buffer) if end is None else end
        w = self._word()
        for k, b in enumerate((w >> 8, w & 0xFF)):
            if start + k < end:
                buffer[start + k] = b

    def writeto_then_readfrom(self, address, buffer_out, buffer_in, *, out_start=0, out_end=None,
                              in_start=0, in_end=None):
        self.writeto(address, buffer_out, start=out_start, end=out_end)
        self.readfrom_into(address, buffer_in, start=in_start, end=in_end)
