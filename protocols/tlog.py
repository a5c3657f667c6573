"""A MAVLink telemetry log (``.tlog``) as pymavlink's mavutil and MAVProxy write it: every
frame prefixed by its time, 8 bytes big-endian, microseconds since 1970 (``mavutil``'s
``mavlogfile`` reads exactly this; MAVExplorer, ``mavlogdump.py`` and UAV Log Viewer open it).

Written as the project writes every result file: to ``PATH.partial``, flushed every second,
renamed to ``PATH`` when the run ends (an interrupted run leaves the ``.partial``); a path that
is not a regular file (``/dev/null``, a FIFO) is written through.  A tlog has no end line of its
own, so only the rename says it is complete.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

from sim.errors import InputError


class TlogWriter:
    def __init__(self, path: str | Path, flush_s: float = 1.0, clock=time.time):
        self.path = Path(path)
        self.through = self.path.exists() and not self.path.is_file()
        self.partial = self.path if self.through else self.path.with_name(self.path.name + ".partial")
        try:
            self._file = open(self.partial, "wb")
        except OSError as exc:
            raise InputError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._clock = clock
        self._flush_s = flush_s
        self._last_flush = time.monotonic()
        self.frames = 0

    def write(self, frame: bytes) -> None:
        """One frame as sent or received, stamped now."""
        if self._file is None:
            return
        self._file.write(struct.pack(">Q", int(self._clock() * 1e6)) + bytes(frame))
        self.frames += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_s:
            self._file.flush()
            self._last_flush = now

    def close(self) -> None:
        """End the log: flushed, closed and renamed to its name."""
        if self._file is None:
            return
        self._file.close()
        self._file = None
        if not self.through:
            os.replace(self.partial, self.path)


class FrameSplitter:
    """A MAVLink 2 byte stream in the chunks a link reads -> its whole frames, for a log of a
    link whose frames are decoded elsewhere (``protocols.vehicle.BoardVehicle``'s reader).
    A frame is kept only when its CRC checks against the dialect (``protocols.codec``), so
    line noise never reaches the log as a frame; bytes between frames are dropped."""

    def __init__(self):
        from . import codec

        self._codec = codec
        self._specs = codec.specs()
        self._buf = bytearray()

    def feed(self, data) -> list[bytes]:
        c = self._codec
        buf = self._buf
        buf += data
        out: list[bytes] = []
        pos = 0
        while True:
            i = buf.find(c.STX, pos)
            if i < 0:
                pos = len(buf)
                break
            if len(buf) - i < c.HEADER_LEN + 2:
                pos = i
                break
            plen, incompat = buf[i + 1], buf[i + 2]
            spec = self._specs.get(buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16))
            total = c.HEADER_LEN + plen + 2 + (c.SIGNATURE_LEN if incompat & c.INCOMPAT_SIGNED else 0)
            if spec is None or plen == 0 or plen > spec.length or incompat & ~c.INCOMPAT_SIGNED:
                pos = i + 1
                continue
            if len(buf) - i < total:
                pos = i
                break
            end = i + c.HEADER_LEN + plen
            crc = c._mcrf4xx(spec.crc_extra, c._mcrf4xx(bytes(buf[i + 1:end]), 0xFFFF))
            if crc != buf[end] | (buf[end + 1] << 8):
                pos = i + 1
                continue
            out.append(bytes(buf[i:i + total]))
            pos = i + total
        del buf[:pos]
        if len(buf) > 1 << 16:
            del buf[:-512]
        return out
