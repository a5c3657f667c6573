"""``sim``: a servo driver with no hardware, for a dry run on the robot's computer.  It keeps
the last targets (and a bounded history) and, with ``sim:FILE``, appends each update as a
JSON line ``{"t": monotonic s, "outputs": [38 values]}``, so a builder can see what the
servos would have been told.  Its "bus" is free: it never limits the update rate."""

from __future__ import annotations

import collections
import json
import time

import numpy as np

from protocols.board.servos.base import ServoDriver
from protocols.board.servos.calibration import Calibration
from sim.core.errors import InputError


class SimDriver(ServoDriver):
    name = "sim"

    def __init__(self, calibration: Calibration, log_path: str | None = None,
                 history: int = 4096):
        super().__init__(calibration)
        self.units = calibration.units
        self.log_path = log_path
        self._log = None
        self.last = calibration.neutral_outputs().copy()
        self.history: collections.deque = collections.deque(maxlen=history)

    @property
    def bytes_per_update(self) -> int:
        return 0

    @property
    def calibrated(self) -> bool:
        # nothing moves: a dry run's servos are the commanded angle by construction, with no
        # mechanism a calibration could describe (the emulator's servos count so, too)
        return True

    def open(self) -> SimDriver:
        if self.log_path:

            try:
                self._log = open(self.log_path, "a", encoding="utf-8")  # noqa: SIM115
            except OSError as exc:
                raise InputError(f"cannot write the servo log {self.log_path}: {exc.strerror}") from None
        return self

    def write(self, outputs: np.ndarray) -> None:
        t = time.monotonic()
        self.last[:] = outputs
        self.history.append((t, self.last.copy()))
        if self._log is not None:
            self._log.write(json.dumps({"t": t, "outputs": [round(float(x), 2) for x in outputs]}) + "\n")
            self._log.flush()  # a dry run is watched live (tail -f)
        self.writes += 1

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


# --- the registry's contract (protocols.board.servos.registry) --------------------------------------
DRIVER = SimDriver


def spec_options(args: str) -> dict:
    """``sim[:LOG]`` -> SimDriver's keyword arguments."""
    return {"log_path": args or None}
