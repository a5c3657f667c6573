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
