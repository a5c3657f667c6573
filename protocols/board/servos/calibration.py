"""Servo calibration: which driver channel moves which ray, caudal servo or ballast piston,
and how a commanded angle (or piston volume) becomes a pulse width or a position.

The board drives 38 outputs, in this order (:data:`OUTPUT_NAMES`):

====== ============================== ==========================
index  name                           unit of the set-point
====== ============================== ==========================
0-16   ``right.r1`` … ``right.r17``   deg (root to tip, thesis Fig. 2.5's r1…r17)
17-33  ``left.r1`` … ``left.r17``     deg
34, 35 ``caudal.upper``, ``caudal.lower`` deg (> 0 turns left)
36, 37 ``ballast.fore``, ``ballast.aft``  mL (+ = water out)
====== ============================== ==========================

Each output has ``channel`` (the driver's channel: Maestro/PCA9685 channel number counted
across boards, Dynamixel ID − 1), ``direction`` (+1 or −1: which way the servo turns for a
positive angle), ``neutral`` (the pulse in µs, or the position in ticks, of 0°/0 mL),
``per_unit`` (µs or ticks per degree or per mL) and hard ``min``/``max`` (µs or ticks: the
mechanical stops; the board never commands beyond them).  ``min``/``max`` must lie inside what
the hardware takes (:data:`HARDWARE_RANGE`: 500..2500 µs for a hobby servo, 0..4095 ticks for a
Dynamixel), so no file can make the board command a pulse a servo cannot follow.

    output = clip(neutral + direction · per_unit · value, min, max)

The default (no file): output i on channel i, direction +1, neutral 1500 µs, 10 µs per
degree (or per mL), min 600 µs / max 2400 µs (±90°) -- for Dynamixel (``units =
"position"``) neutral 2048 ticks, 4096/360 ticks per degree, 1024..3072 (±90°).

File format (TOML; ``squidctl board calibrate`` writes it; any output left out keeps its
default)::

    units = "us"                 # "us" (pulse width) or "position" (Dynamixel ticks)
    [servo."right.r1"]
    channel = 0
    direction = 1
    neutral = 1512.0
    per_unit = 10.0
    min = 650.0
    max = 2350.0
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sim.core.commands import RAYS_PER_FIN
from sim.core.errors import InputError
from sim.core.resultfile import write_atomic

N_RAYS_PER_FIN = RAYS_PER_FIN  # Model-4's (sim.core.commands: one place)
N_ANGLE_OUTPUTS = 2 * N_RAYS_PER_FIN + 2   # rays + caudal: the board's servo angles
N_OUTPUTS = N_ANGLE_OUTPUTS + 2            # + two ballast pistons
OUTPUT_NAMES = tuple([f"right.r{i}" for i in range(1, N_RAYS_PER_FIN + 1)]
                     + [f"left.r{i}" for i in range(1, N_RAYS_PER_FIN + 1)]
                     + ["caudal.upper", "caudal.lower", "ballast.fore", "ballast.aft"])
UNITS = ("us", "position")
# What the hardware can take, whatever a file says: a hobby servo's pulse (about 500-2500 µs;
# beyond it a servo strains against its own stop or ignores the pulse) and a Dynamixel X's
# goal position in position mode (0..4095 ticks, one turn).
HARDWARE_RANGE = {"us": (500.0, 2500.0), "position": (0.0, 4095.0)}
HARDWARE_WORDS = {"us": "the hobby-servo pulse range 500..2500 µs",
                  "position": "a Dynamixel's position range 0..4095 ticks"}
DEFAULTS = {  # units -> (neutral, per_unit, min, max)
    "us": (1500.0, 10.0, 600.0, 2400.0),
    "position": (2048.0, 4096.0 / 360.0, 1024.0, 3072.0),
}


@dataclass(frozen=True)
class OutputCal:
    """One output's calibration (units of the driver: µs or ticks)."""

    channel: int
    direction: int = 1
    neutral: float = 1500.0
    per_unit: float = 10.0
    min: float = 600.0
    max: float = 2400.0

    def problem(self) -> str | None:
        if not isinstance(self.channel, int) or not 0 <= self.channel <= 252:
            return f"channel must be an integer 0..252, got {self.channel!r}"
        if self.direction not in (1, -1):
            return f"direction must be 1 or -1, got {self.direction!r}"
        values = (self.neutral, self.per_unit, self.min, self.max)
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
            return "neutral, per_unit, min and max must be finite numbers"
        if self.per_unit <= 0:
            return f"per_unit must be > 0, got {self.per_unit:g}"
        if not self.min <= self.neutral <= self.max:
            return f"neutral {self.neutral:g} outside min..max {self.min:g}..{self.max:g}"
        return None


class Calibration:
    """The 38 outputs' calibration; vectorised conversions for the servo loop."""

    def __init__(self, outputs: list[OutputCal], units: str = "us", source: str = "default"):
        if units not in UNITS:
            raise InputError(f"calibration units must be one of {', '.join(UNITS)}, got {units!r}")
        if len(outputs) != N_OUTPUTS:
            raise InputError(f"a calibration has {N_OUTPUTS} outputs, got {len(outputs)}")
        low, high = HARDWARE_RANGE[units]
        for name, out in zip(OUTPUT_NAMES, outputs, strict=True):
            problem = out.problem()
            if problem is None and not (low <= out.min and out.max <= high):
                problem = (f"min..max {out.min:g}..{out.max:g} is outside "
                           f"{HARDWARE_WORDS[units]}")
            if problem:
                raise InputError(f"calibration {source}: {name}: {problem}")
        channels = [o.channel for o in outputs]
        if len(set(channels)) != len(channels):
            dup = next(c for c in channels if channels.count(c) > 1)
            names = [n for n, o in zip(OUTPUT_NAMES, outputs, strict=True) if o.channel == dup]
            raise InputError(f"calibration {source}: channel {dup} is used by {' and '.join(names)}")
        self.outputs = list(outputs)
        self.units = units
        self.source = source
        self.channels = np.array(channels, dtype=int)
        self.direction = np.array([o.direction for o in outputs], dtype=float)
        self.neutral = np.array([o.neutral for o in outputs], dtype=float)
        self.per_unit = np.array([o.per_unit for o in outputs], dtype=float)
        self.min = np.array([o.min for o in outputs], dtype=float)
        self.max = np.array([o.max for o in outputs], dtype=float)
        self._gain = self.direction * self.per_unit
        self._values = np.empty(N_OUTPUTS)

    @property
    def loaded(self) -> bool:
        """Whether this is a calibration of the robot's servos (a file, ``board calibrate``'s
        output) rather than the built-in default map, which knows nothing of where each
        ray is flat or where its stops are (SQUID_BOARD_INFO flag 64; ArduSub's pre-arm
        "calibration loaded")."""
        return self.source != "default"

    # --- construction ------------------------------------------------------------------------
    @classmethod
    def default(cls, units: str = "us") -> Calibration:
        if units not in UNITS:
            raise InputError(f"calibration units must be one of {', '.join(UNITS)}, got {units!r}")
        neutral, per_unit, lo, hi = DEFAULTS[units]
        return cls([OutputCal(i, 1, neutral, per_unit, lo, hi) for i in range(N_OUTPUTS)], units)

    @classmethod
    def load(cls, path: str | Path, units: str | None = None) -> Calibration:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise InputError(f"cannot read calibration {p}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise InputError(f"calibration {p} is not a UTF-8 text (TOML) file") from None
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"calibration {p} is not valid TOML: {exc}") from None
        except RecursionError:
            raise InputError(f"calibration {p} is not valid TOML: arrays or tables nested "
                             "too deeply") from None
        file_units = data.get("units", units or "us")
        if units is not None and file_units != units:
            raise InputError(f"calibration {p} is in {file_units!r}, the driver needs {units!r}")
        unknown = set(data) - {"units", "servo"}
        if unknown:
            raise InputError(f"calibration {p}: unknown keys {', '.join(sorted(unknown))}")
        base = cls.default(file_units).outputs
        servos = data.get("servo", {})
        if not isinstance(servos, dict):
            raise InputError(f"calibration {p}: [servo.NAME] tables expected")
        bad = set(servos) - set(OUTPUT_NAMES)
        if bad:
            raise InputError(f"calibration {p}: unknown output {sorted(bad)[0]!r} "
                             f"(outputs: right.r1..r17, left.r1..r17, caudal.upper/lower, "
                             f"ballast.fore/aft)")
        fields = {"channel", "direction", "neutral", "per_unit", "min", "max"}
        outputs = []
        for name, default in zip(OUTPUT_NAMES, base, strict=True):
            entry = servos.get(name, {})
            extra = set(entry) - fields
            if extra:
                raise InputError(f"calibration {p}: {name}: unknown keys {', '.join(sorted(extra))}")
            outputs.append(replace(default, **entry))
        return cls(outputs, file_units, source=str(p))

    def to_toml(self) -> dict:
        return {"units": self.units,
                "servo": {name: {"channel": o.channel, "direction": o.direction,
                                 "neutral": float(o.neutral), "per_unit": float(o.per_unit),
                                 "min": float(o.min), "max": float(o.max)}
                          for name, o in zip(OUTPUT_NAMES, self.outputs, strict=True)}}

    def save(self, path: str | Path) -> None:
        """Write the file whole (sim.core.resultfile.write_atomic: never half a calibration)."""
        import tomli_w

        write_atomic(path, tomli_w.dumps(self.to_toml()))

    def with_output(self, index: int, **changes) -> Calibration:
        outputs = list(self.outputs)
        outputs[index] = replace(outputs[index], **changes)
        return Calibration(outputs, self.units, self.source)

    # --- conversions -------------------------------------------------------------------------
    def to_outputs(self, angles_deg, pistons_ml, out: np.ndarray | None = None) -> np.ndarray:
        """The 38 driver values (µs or ticks) for 36 angles and 2 piston volumes, clipped to
        each output's hard min/max."""
        values = self._values
        values[:N_ANGLE_OUTPUTS] = angles_deg
        values[N_ANGLE_OUTPUTS:] = pistons_ml
        out = np.empty(N_OUTPUTS) if out is None else out
        np.multiply(values, self._gain, out=out)
        out += self.neutral
        np.clip(out, self.min, self.max, out=out)
        return out

    def from_outputs(self, outputs) -> tuple[np.ndarray, np.ndarray]:
        """Angles (36, deg) and piston volumes (2, mL) from driver values (a servo's present
        position back to what it means)."""
        values = (np.asarray(outputs, dtype=float) - self.neutral) / self._gain
        return values[:N_ANGLE_OUTPUTS], values[N_ANGLE_OUTPUTS:]

    def value_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Per output, the lowest and highest set-point (deg or mL) inside min..max."""
        a = (self.min - self.neutral) / self._gain
        b = (self.max - self.neutral) / self._gain
        return np.minimum(a, b), np.maximum(a, b)

    def angle_limits(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.value_limits()
        return lo[:N_ANGLE_OUTPUTS], hi[:N_ANGLE_OUTPUTS]

    def piston_limits(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.value_limits()
        return lo[N_ANGLE_OUTPUTS:], hi[N_ANGLE_OUTPUTS:]

    def neutral_outputs(self) -> np.ndarray:
        return np.clip(self.neutral, self.min, self.max)


def index_of(name: str) -> int:
    """The output index of ``right.r3``, ``left.r17``, ``caudal.upper`` … (one line on a typo)."""
    try:
        return OUTPUT_NAMES.index(name)
    except ValueError:
        raise InputError(f"unknown output {name!r}: right.r1..right.r17, left.r1..left.r17, "
                         "caudal.upper, caudal.lower, ballast.fore, ballast.aft") from None


def load_calibration(units: str, path=None) -> Calibration:
    """The calibration for a driver taking ``units`` (its registry entry's): the file at
    ``path``, or the documented default where there is none."""
    if path is None:
        return Calibration.default(units)
    return Calibration.load(path, units=units)
