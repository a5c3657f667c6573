"""Bench tools for a builder: ``board servo-test`` (each servo swept slowly, one at a time)
and ``board calibrate`` (one servo at a time to neutral, direction and stops, written to the
calibration file: :class:`CalibrationSession` moves the servo, :class:`CalibrationDialog`
is the key-by-key dialogue, so the CLI only reads lines and prints).  Both write through
:class:`protocols.board.servos.base.CalibratedSink`, so nothing goes beyond the calibration's hard
min/max, and both end with every servo at neutral, on an exception too (Ctrl-C, or a signal
turned into one by :func:`protocols.client.shutdown.interrupt`).  No board core here: no
controller, no fin wave -- one servo moves, the rest hold neutral.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocols.board.servos.base import CalibratedSink, ServoDriver
from protocols.board.servos.calibration import (
    HARDWARE_RANGE,
    N_ANGLE_OUTPUTS,
    N_OUTPUTS,
    N_RAYS_PER_FIN,
    OUTPUT_NAMES,
    Calibration,
)
from sim.core.errors import InputError

SAFE_AMPLITUDE_DEG = 30.0   # servo-test never sweeps wider
SAFE_SPEED_DEG_S = 90.0     # nor faster (peak of the sine: 2π·A/period)


def select_outputs(ray: str | None) -> list[int]:
    """``None``/``all``: every output; ``right.r3``/``caudal.upper``…: that one; ``3`` or
    ``r3``: ray 3 of both fins; ``right``/``left``/``caudal``/``ballast``: that group."""
    if ray is None or ray == "all":
        return list(range(N_OUTPUTS))
    if ray in OUTPUT_NAMES:
        return [OUTPUT_NAMES.index(ray)]
    text = ray[1:] if ray.startswith("r") else ray
    if text.isdigit() and 1 <= int(text) <= N_RAYS_PER_FIN:
        k = int(text) - 1
        return [k, N_RAYS_PER_FIN + k]
    groups = {"right": range(0, 17), "left": range(17, 34), "caudal": range(34, 36),
              "ballast": range(36, 38)}
    if ray in groups:
        return list(groups[ray])
    raise InputError(f"--ray {ray!r}: give all, 1..17 (both fins), right.rN, left.rN, "
                     "caudal.upper/lower, ballast.fore/aft, or right/left/caudal/ballast")


@dataclass
class SweepResult:
    name: str
    channel: int
    neutral: float
    lowest: float      # lowest output sent (µs or ticks)
    highest: float
    updates: int


def servo_test(driver: ServoDriver, outputs: list[int], amplitude_deg: float = 15.0,
               period_s: float = 2.0, cycles: int = 1, rate_hz: float = 50.0,
               on_output=None, sleep=time.sleep) -> list[SweepResult]:
    """Sweep each output in turn (a sine of ``amplitude_deg`` — mL for a piston — for
    ``cycles`` periods) with every other output at neutral; neutral again at the end.
    ``driver`` must be open.  ``on_output(index)`` is called as each output starts."""
    if not 0 < amplitude_deg <= SAFE_AMPLITUDE_DEG:
        raise InputError(f"--amplitude must be in (0, {SAFE_AMPLITUDE_DEG:g}]°: servo-test is "
                         "the first thing run on a new build, never a wide sweep")
    if not (math.isfinite(period_s) and period_s > 0):
        raise InputError("--period must be a positive number of seconds")
    speed = 2 * math.pi * amplitude_deg / period_s
    if speed > SAFE_SPEED_DEG_S:
        raise InputError(f"--amplitude {amplitude_deg:g}° at --period {period_s:g} s peaks at "
                         f"{speed:.0f}°/s; servo-test stays at or below {SAFE_SPEED_DEG_S:g}°/s "
                         "(lengthen --period)")
    if not 1 <= cycles <= 100:
        raise InputError("--cycles must be 1..100")
    cal = driver.calibration
    sink = CalibratedSink(driver)
    angles = np.zeros(N_ANGLE_OUTPUTS)
    pistons = np.zeros(N_OUTPUTS - N_ANGLE_OUTPUTS)
    dt = 1.0 / rate_hz
    steps = max(1, int(round(cycles * period_s / dt)))
    results = []
    try:
        sink.neutral()
        for i in outputs:
            if on_output is not None:
                on_output(i)
            lo = hi = float(cal.neutral_outputs()[i])
            t0 = time.monotonic()
            for k in range(steps + 1):
                value = amplitude_deg * math.sin(2 * math.pi * k * dt / period_s)
                if i < N_ANGLE_OUTPUTS:
                    angles[i] = value
                else:
                    pistons[i - N_ANGLE_OUTPUTS] = value
                sink.write(angles, pistons)
                out = float(sink.last_outputs[i])
                lo, hi = min(lo, out), max(hi, out)
                wait = t0 + (k + 1) * dt - time.monotonic()
                if wait > 0:
                    sleep(wait)
            angles[:] = 0.0
            pistons[:] = 0.0
            sink.neutral()
            results.append(SweepResult(OUTPUT_NAMES[i], int(cal.channels[i]),
                                       float(cal.neutral[i]), lo, hi, steps + 1))
    finally:
        sink.neutral()
    return results


class CalibrationSession:
    """One output at a time: move it, set its neutral, direction and stops.

    ``position`` is the output value (µs or ticks) the selected servo is held at; every
    other servo holds its neutral.  Steps are refused beyond ``guard`` (the absolute range a
    servo signal may take: 500–2500 µs, 0–4095 ticks)."""

    def __init__(self, driver: ServoDriver, calibration: Calibration):
        self.driver = driver
        self.cal = calibration
        self.sink = CalibratedSink(driver)
        self.index = 0
        self.guard = HARDWARE_RANGE[calibration.units]  # the one range a calibration may use
        self.position = float(calibration.neutral[0])
        self.sink.neutral()

    @property
    def name(self) -> str:
        return OUTPUT_NAMES[self.index]

    @property
    def output(self):
        return self.cal.outputs[self.index]

    def _write(self) -> None:
        out = self.cal.neutral_outputs().copy()
        out[self.index] = self.position
        self.driver.write(out)

    def select(self, index: int) -> None:
        if not 0 <= index < N_OUTPUTS:
            raise InputError(f"output {index} outside 0..{N_OUTPUTS - 1}")
        self.sink.neutral()
        self.index = index
        self.position = float(self.cal.neutral[index])
        self._write()

    def nudge(self, delta: float) -> None:
        new = self.position + delta
        if not self.guard[0] <= new <= self.guard[1]:
            raise InputError(f"{new:g} is beyond what a servo signal may be "
                             f"({self.guard[0]:g}..{self.guard[1]:g})")
        self.position = new
        self._write()

    def set_neutral(self) -> None:
        o = self.output
        lo, hi = min(o.min, self.position), max(o.max, self.position)
        self.cal = self.cal.with_output(self.index, neutral=self.position, min=lo, max=hi)

    def set_stop(self, which: str) -> None:
        o = self.output
        if which == "min":
            if self.position > o.neutral:
                raise InputError("min must be at or below the neutral")
            self.cal = self.cal.with_output(self.index, min=self.position)
        else:
            if self.position < o.neutral:
                raise InputError("max must be at or above the neutral")
            self.cal = self.cal.with_output(self.index, max=self.position)

    def flip(self) -> None:
        self.cal = self.cal.with_output(self.index, direction=-self.output.direction)

    def show_positive(self, degrees: float = 10.0) -> float:
        """Move to +``degrees`` (through the calibration, so direction shows): the builder
        checks the ray turns the way a positive angle means (docs/hardware.md)."""
        o = self.output
        self.position = float(np.clip(o.neutral + o.direction * o.per_unit * degrees, o.min, o.max))
        self._write()
        return self.position

    def finish(self) -> Calibration:
        self.sink.neutral()
        return self.cal


# what `board calibrate` takes, one a line: small/large steps, neutral here, +10° test,
# reverse, the stops here, the next/previous output, write the file, leave
CALIBRATION_KEYS = ("+", "-", "++", "--", "n", "t", "r", "min", "max", "next", "prev", "save",
                    "quit")
KEY_PROMPT = "[" + " ".join(CALIBRATION_KEYS) + "]"
STEPS = {"us": (5.0, 25.0), "position": (5.0, 50.0)}  # small, large: µs or ticks


class CalibrationDialog:
    """``board calibrate`` without the terminal: the outputs of ``order`` one at a time, one
    key (:data:`CALIBRATION_KEYS`) at a time, the file written to ``out`` on ``save``.

    ``driver`` must be open; the dialog puts every servo at neutral when it ends (``quit``,
    the end of input, an exception) and leaves closing the driver to whoever opened it."""

    def __init__(self, driver: ServoDriver, order: Sequence[int], out: Path | str):
        if not order:
            raise InputError("no output to calibrate")
        self.session = CalibrationSession(driver, driver.calibration)
        self.order = list(order)
        self.k = 0  # where in ``order`` the selected output is
        self.out = Path(out)
        self.saved = False
        self.done = False
        self.small, self.large = STEPS[self.session.cal.units]
        self.session.select(self.order[0])

    def press(self, key: str) -> str | None:
        """Act on one key; a line to show the builder, or None.  A refused step (beyond what a
        servo signal may be, a stop on the wrong side of neutral) raises InputError and the
        dialogue goes on."""
        session = self.session
        if key in ("+", "-", "++", "--"):
            step = self.large if len(key) == 2 else self.small
            session.nudge(step if key[0] == "+" else -step)
        elif key == "n":
            session.set_neutral()
        elif key == "t":
            session.show_positive()
        elif key == "r":
            session.flip()
        elif key in ("min", "max"):
            session.set_stop(key)
        elif key in ("next", "prev"):
            last = len(self.order) - 1
            self.k = min(last, self.k + 1) if key == "next" else max(0, self.k - 1)
            said = None
            if key == "next" and self.k == last and session.index == self.order[self.k]:
                said = "last output; 'save' to write the file"
            session.select(self.order[self.k])
            return said
        elif key == "save":
            session.finish().save(self.out)
            self.saved = True
            return f"written {self.out}"
        elif key == "quit":
            self.done = True
        else:
            return f"unknown key {key!r}"
        return None

    def run(self, read_key: Callable[[], str], show: Callable[[CalibrationSession], None],
            say: Callable[[str, bool], None]) -> bool:
        """Until ``quit`` or the end of input (``read_key`` raising EOFError): ``show(session)``
        before each key, ``say(text, refused)`` after one that has something to say.  Every
        servo at neutral at the end, however it ends.  True when the file was written."""
        try:
            while not self.done:
                show(self.session)
                try:
                    key = read_key()
                except EOFError:
                    key = "quit"
                try:
                    said = self.press(key)
                except InputError as exc:
                    say(str(exc), True)
                else:
                    if said:
                        say(said, False)
        finally:
            self.session.finish()
        return self.saved
