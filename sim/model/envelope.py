"""The command envelope: every limit on what a vehicle may be told to do, in one place.

A fin command, a run's time step and duration, a sweep's ranges and a lockstep request are
checked here and nowhere else, so the CLI flags, scenario files, sweeps, teleop, the wire
(the board core and its emulator) and the ground station's parameters refuse the same values
with the same words.  The limits come from the parameter set (``[fin]`` and ``[body]``
sections: servo range and rate, |N| max, caudal range, BG range), plus the few that are
mathematics or memory rather than hardware (below).

What is refused (``InputError``): a non-finite value; |N| above ``max_freq_hz``; an amplitude
θmax outside 0 ≤ θmax < 90° (Eq. 3.2 takes asin(sin θmax · taper)); θmax + |θc| beyond the
servo range (the ray would hit its stop); a caudal angle beyond its range; a BG set-point
outside Table 2.1's adjustable 0.2–3 mm; a wave number K·fL outside (0, 4]; a time step or
duration or number of steps that cannot run (a run's state log is allocated up front).

What is legal but odd (a one-line :class:`EnvelopeWarning`): a wave the servos cannot follow
at their rate (peak ray speed 2π|N|θmax above ``servo_rate_deg_s``: the board rate-limits it,
so the fin moves less than commanded).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

from sim.core.errors import InputError, SquidWarning
from sim.model.params import load_preset

# --- limits that are not properties of one vehicle ---------------------------------------
MAX_AMPLITUDE_DEG = 89.0   # Eq. 3.2 takes asin(sin θmax · envelope): θmax < 90°
MAX_WAVE_NUMBER = 4.0      # K·fL; Model-4 runs 1.0
MIN_DT_S = 1e-4            # a model step below 0.1 ms resolves nothing the model has
MAX_DT_S = 0.1             # RK4 on the fastest mode (heave/pitch) needs ≤ 0.1 s
MAX_DURATION_S = 24 * 3600.0
MAX_RUN_STEPS = 2_000_000  # a run's log is preallocated: 2e6 steps × 12 states ≈ 190 MB
# One lockstep request (SQUID_SIM_STEP) may ask the board for at most this many model
# steps: the board computes them between two watchdog checks, so a bounded batch cannot delay
# the failsafe (flat fins ≤ 0.5 s after the last valid command).
MAX_STEPS_PER_REQUEST = 250


class EnvelopeWarning(SquidWarning):
    """A legal command the hardware will not follow exactly (shown once, one line)."""


def _finite(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise InputError(f"{name} must be finite, got {value!r}")
    return value


@dataclass(frozen=True)
class CommandEnvelope:
    """The limits of one vehicle (build with :func:`envelope_for`)."""

    max_freq_hz: float = 5.0
    servo_range_deg: float = 90.0
    servo_rate_deg_s: float = 600.0
    caudal_range_deg: float = 45.0
    bg_min_m: float = 0.0002
    bg_max_m: float = 0.003
    max_amplitude_deg: float = MAX_AMPLITUDE_DEG
    max_wave_number: float = MAX_WAVE_NUMBER

    # --- fin commands -----------------------------------------------------------------
    def wave_problem(self, side: str, freq_hz: float, amplitude_deg: float, center_deg: float,
                     wave_number: float = 1.0) -> str | None:
        """Why this fin wave is refused, or None.  ``side`` names the fin in the message."""
        values = (freq_hz, amplitude_deg, center_deg, wave_number)
        if not all(math.isfinite(v) for v in values):
            return f"{side} fin wave has a non-finite value"
        if abs(freq_hz) > self.max_freq_hz:
            return (f"{side} fin frequency |N| {abs(freq_hz):g} Hz exceeds the limit "
                    f"{self.max_freq_hz:g} Hz")
        if not 0.0 <= amplitude_deg <= self.max_amplitude_deg:
            return (f"{side} fin amplitude {amplitude_deg:g}° outside 0..{self.max_amplitude_deg:g}° "
                    "(Eq. 3.2 takes asin)")
        reach = amplitude_deg + abs(center_deg)
        if reach > self.servo_range_deg + 1e-9:
            return (f"{side} fin amplitude {amplitude_deg:g}° + |centre| {abs(center_deg):g}° = "
                    f"{reach:g}° exceeds the servo range ±{self.servo_range_deg:g}°")
        if not 0.0 < wave_number <= self.max_wave_number:
            return f"{side} fin wave number {wave_number:g} outside (0, {self.max_wave_number:g}]"
        return None

    def caudal_problem(self, caudal_deg: float) -> str | None:
        if not math.isfinite(caudal_deg):
            return "caudal angle must be finite"
        if abs(caudal_deg) > self.caudal_range_deg + 1e-9:
            return f"caudal angle {caudal_deg:g}° exceeds the range ±{self.caudal_range_deg:g}°"
        return None

    def bg_problem(self, bg_m: float | None) -> str | None:
        if bg_m is None:
            return None
        if not math.isfinite(bg_m):
            return "BG must be finite"
        if not self.bg_min_m - 1e-12 <= bg_m <= self.bg_max_m + 1e-12:
            return (f"BG {bg_m * 1000:g} mm outside the adjustable range "
                    f"{self.bg_min_m * 1000:g}–{self.bg_max_m * 1000:g} mm (Table 2.1)")
        return None

    def command_problem(self, command) -> str | None:
        """Why a :class:`sim.core.commands.FinCommand` is refused, or None."""
        for side in ("right", "left"):
            w = getattr(command, side)
            problem = self.wave_problem(side, w.freq_hz, w.amplitude_deg, w.center_deg,
                                        w.wave_number)
            if problem:
                return problem
        return self.caudal_problem(command.caudal_deg) or self.bg_problem(command.bg_m)

    def check_command(self, command, where: str = ""):
        """``command`` if it is inside the envelope, else :class:`InputError` (``where`` is
        prefixed to the message, e.g. a scenario segment's name).  Warns once about a wave
        the servos cannot follow at their rate."""
        problem = self.command_problem(command)
        if problem:
            raise InputError(f"{where}: {problem}" if where else problem)
        for side in ("right", "left"):
            w = getattr(command, side)
            speed = self.peak_ray_speed_deg_s(w.freq_hz, w.amplitude_deg)
            if speed > self.servo_rate_deg_s:
                warnings.warn(EnvelopeWarning(
                    f"{where + ': ' if where else ''}{side} fin N {w.freq_hz:g} Hz at "
                    f"{w.amplitude_deg:g}° needs {speed:.0f}°/s, above the servo rate "
                    f"{self.servo_rate_deg_s:g}°/s: the real fin moves less than the model"),
                    stacklevel=2)
        return command

    @staticmethod
    def peak_ray_speed_deg_s(freq_hz: float, amplitude_deg: float) -> float:
        """The fastest ray's peak angular speed: 2π|N|θmax at mid-fin (Eqs. 3.1, 3.2)."""
        return 2.0 * math.pi * abs(freq_hz) * amplitude_deg

    # --- runs ---------------------------------------------------------------------------
    def check_dt(self, dt_s: float, name: str = "dt") -> float:
        dt_s = _finite(name, dt_s)
        if not MIN_DT_S <= dt_s <= MAX_DT_S:
            raise InputError(f"{name} {dt_s:g} s outside {MIN_DT_S:g}..{MAX_DT_S:g} s")
        return dt_s

    def check_duration(self, duration_s: float, dt_s: float | None = None,
                       name: str = "duration", allow_zero: bool = False) -> float:
        """A run's length: positive (or 0 where allowed), finite, ≤ 24 h, and at the given
        step at most :data:`MAX_RUN_STEPS` steps."""
        duration_s = _finite(name, duration_s)
        if duration_s < 0 or (duration_s == 0 and not allow_zero):
            raise InputError(f"{name} must be {'>= 0' if allow_zero else '> 0'} s, got {duration_s:g}")
        if duration_s > MAX_DURATION_S:
            raise InputError(f"{name} {duration_s:g} s exceeds the limit {MAX_DURATION_S:g} s (24 h)")
        if dt_s is not None:
            steps = duration_s / dt_s
            if steps > MAX_RUN_STEPS:
                raise InputError(
                    f"{name} {duration_s:g} s at dt {dt_s:g} s is {steps:.3g} steps, above the "
                    f"limit {MAX_RUN_STEPS:.0e} (use a larger dt or a shorter run)")
        return duration_s

    def check_steps(self, steps: int, name: str = "steps") -> int:
        if steps < 0 or steps > MAX_RUN_STEPS:
            raise InputError(f"{name} {steps} outside 0..{MAX_RUN_STEPS}")
        return int(steps)

    def to_dict(self) -> dict:
        return {"max_freq_hz": self.max_freq_hz, "servo_range_deg": self.servo_range_deg,
                "servo_rate_deg_s": self.servo_rate_deg_s,
                "caudal_range_deg": self.caudal_range_deg, "bg_min_m": self.bg_min_m,
                "bg_max_m": self.bg_max_m, "max_amplitude_deg": self.max_amplitude_deg,
                "max_wave_number": self.max_wave_number, "min_dt_s": MIN_DT_S,
                "max_dt_s": MAX_DT_S, "max_duration_s": MAX_DURATION_S,
                "max_run_steps": MAX_RUN_STEPS, "max_steps_per_request": MAX_STEPS_PER_REQUEST}


def envelope_for(params=None) -> CommandEnvelope:
    """The envelope of a parameter set (the ``model4`` preset when None)."""
    if params is None:

        params = load_preset()
    return CommandEnvelope(
        max_freq_hz=float(params.max_freq_hz), servo_range_deg=float(params.servo_range_deg),
        servo_rate_deg_s=float(params.servo_rate_deg_s),
        caudal_range_deg=float(params.caudal_range_deg), bg_min_m=float(params.bg_min_m),
        bg_max_m=float(params.bg_max_m))


DEFAULT = CommandEnvelope()  # model4's values, for code that has no parameter set (the codec)
