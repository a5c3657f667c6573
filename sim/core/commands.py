"""The fin command: one description of what the fins should do, for every target.

The same :class:`FinCommand` drives the in-process simulator, the board emulator and the real
servo board (docs/design.md, "The data's path").  Per fin: the signed wave
frequency N (Hz; > 0 pushes forward, < 0 reverses the wave, 0 is a flat fin), the ray
amplitude θmax and the centre of oscillation θc (degrees, Eq. 4.20), and the wave number
K·fL (Eq. 3.1).  Plus the caudal fin angle (Eq. 4.19's ``ang``) and, optionally, a BG
set-point for the movable weight (Table 2.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from sim.core.errors import InputError

# Model-4's side fin: 17 servo-driven rays (§2.3.2, Table 2.1; Eq. 3.2's i = 1..17).  The
# one place for the number: the ray kinematics (sim.model.kinematics), the parameter preset, the
# wire's servo layout (protocols.wire.messages) and the calibration's outputs take it from here.
RAYS_PER_FIN = 17

# a command's columns in files (run CSV, teleop log, flight log), file units (degrees), in the
# order of the kernels' command layout (sim.model.sixdof's C_NR ... C_BG); the side fins' six first
COMMAND_COLUMNS = ("right_freq_hz", "right_amplitude_deg", "right_center_deg",
                   "left_freq_hz", "left_amplitude_deg", "left_center_deg",
                   "caudal_deg", "bg_m")
FIN_COMMAND_COLUMNS = COMMAND_COLUMNS[:6]


@dataclass(frozen=True)
class FinWave:
    """The travelling wave on one fin (Eq. 4.20)."""

    freq_hz: float = 0.0
    amplitude_deg: float = 45.0
    center_deg: float = 0.0
    wave_number: float = 1.0  # K·fL

    def __post_init__(self):
        for name in ("freq_hz", "amplitude_deg", "center_deg", "wave_number"):
            if not math.isfinite(getattr(self, name)):
                raise InputError(f"fin wave {name} must be finite, got {getattr(self, name)!r}")

    def with_freq(self, freq_hz: float) -> FinWave:
        return replace(self, freq_hz=freq_hz)

    @property
    def flat(self) -> bool:
        return self.freq_hz == 0.0


@dataclass(frozen=True)
class FinCommand:
    """Both side fins, the caudal fin and the ballast: what a vehicle is told to do."""

    right: FinWave = field(default_factory=FinWave)
    left: FinWave = field(default_factory=FinWave)
    caudal_deg: float = 0.0
    bg_m: float | None = None  # None: keep the vehicle's BG

    @classmethod
    def both(cls, freq_hz: float, amplitude_deg: float = 45.0, center_deg: float = 0.0,
             **kw) -> FinCommand:
        wave = FinWave(freq_hz, amplitude_deg, center_deg)
        return cls(right=wave, left=wave, **kw)

    @classmethod
    def differential(cls, right_hz: float, left_hz: float, amplitude_deg: float = 45.0,
                     center_deg: float = 0.0, **kw) -> FinCommand:
        return cls(right=FinWave(right_hz, amplitude_deg, center_deg),
                   left=FinWave(left_hz, amplitude_deg, center_deg), **kw)

    def with_freqs(self, right_hz: float, left_hz: float) -> FinCommand:
        return replace(self, right=self.right.with_freq(right_hz), left=self.left.with_freq(left_hz))

    def flat(self) -> FinCommand:
        """All stop: both fins flat (N = 0), other settings kept."""
        return self.with_freqs(0.0, 0.0)

    def mirrored(self) -> FinCommand:
        """Left and right swapped (the mirror image about the xz-plane)."""
        return replace(self, right=self.left, left=self.right)
