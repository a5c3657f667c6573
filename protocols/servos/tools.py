"""Bench tools for a builder: ``board servo-test`` (each servo swept slowly, one at a time)
and ``board calibrate`` (one servo at a time to neutral, direction and stops, written to the
calibration file).  Both write through :class:`protocols.servos.base.CalibratedSink`, so
nothing goes beyond the calibration's hard min/max, and both end with every servo at neutral.
No board core here: no controller, no fin wave -- one servo moves, the rest hold neutral.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from sim.errors import InputError

from .base import CalibratedSink, ServoDriver
from .calibration import (
    HARDWARE_RANGE,
    N_ANGLE_OUTPUTS,
    N_OUTPUTS,
    N_RAYS_PER_FIN,
    OUTPUT_NAMES,
    Calibration,
)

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
