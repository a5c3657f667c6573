"""Operator controls: key presses -> FinCommand, as on the thesis's real-time simulator (§4.4.5).

The operator changes each fin's frequency, amplitude and centre of oscillation and the caudal
angle during the run, brakes, turns and changes depth; the same controls drive the board.

Terminals send no key-release events.  So:

* most controls are *latching steps*: each press moves a set-point one step (surge frequency,
  turn differential, centre of oscillation, caudal angle, amplitude, BG);
* *turn in place* is a *held* control: it stays on while its key keeps repeating and ends
  ``hold_timeout_s`` after the last repeat.  The timeout is longer than a terminal's
  auto-repeat delay (typically 0.25-0.6 s) so a held key never flickers between on and off —
  the vehicle must not shake between a value and zero.

Braking (SPACE) follows Chapter 3: the waves are reversed at the current frequencies and,
as soon as the velocity they were opposing reaches zero, the fins go flat (N = 0) and the
set-points return to zero.  The class is pure logic: it never reads a clock or a terminal;
callers pass the time and the vehicle state in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.core.commands import FinCommand, FinWave

# Key names the front ends deliver (single characters, or these words for special keys).
KEYS_HELP: tuple[tuple[str, str], ...] = (
    ("w / s", "surge: both fins ±0.25 Hz"),
    ("a / d", "turn left / right: differential ±0.25 Hz"),
    ("z / c", "turn in place left / right (hold)"),
    ("r / f", "rise / dive: centre of oscillation ∓5°"),
    ("t / g", "caudal fin ±5°"),
    ("[ / ]", "amplitude ∓5°"),
    ("b / n", "BG ∓0.5 mm"),
    ("SPACE", "brake (reverse wave, flat at rest)"),
    ("x", "all stop (flat fins)"),
    ("m", "arm / disarm"),
    ("h / j / k", "assist: heading hold / depth hold / station keeping on-off"),
    ("q", "quit"),
)
# With assist on, the same keys move the autopilot's set-points instead of the fins
# (sim.control.autopilot.Autopilot): heading/depth hold: a/d heading ±15°, w/s speed ±0.05 m/s, r/f depth
# ∓0.1 m; station keeping: w/s/a/d move the held point 0.25 m ahead/back/left/right; SPACE is
# the auto-brake (stop at this point) whenever an autopilot is there.
ASSIST_KEYS = {"h": "heading_hold", "j": "depth_hold", "k": "station_keep"}

ALIASES = {"up": "w", "down": "s", "left": "a", "right": "d", " ": "space"}
# every key press() acts on (after ALIASES); a key script naming another is refused.  "arm"
# and "disarm" set what m toggles (a ground station's arm command, a gamepad's buttons)
KNOWN_KEYS = frozenset("wsadzcrftg[]bnxmqhjk") | {"space", "arm", "disarm"}


@dataclass
class ControlSettings:
    freq_step_hz: float = 0.25
    max_freq_hz: float = 2.0
    center_step_deg: float = 5.0
    caudal_step_deg: float = 5.0
    amplitude_step_deg: float = 5.0
    bg_step_m: float = 0.0005
    spin_freq_hz: float = 1.0
    hold_timeout_s: float = 0.6
    servo_range_deg: float = 90.0
    caudal_range_deg: float = 45.0
    bg_range_m: tuple[float, float] = (0.0002, 0.003)  # Table 2.1
    assist: bool = False  # an autopilot is there: h/j/k and SPACE's auto-brake are live
    heading_step_deg: float = 15.0
    speed_step_m_s: float = 0.05
    depth_step_m: float = 0.1
    point_step_m: float = 0.25

    @classmethod
    def for_envelope(cls, envelope, **kw) -> ControlSettings:
        """The operator's limits from the vehicle's command envelope (``sim.model.envelope``):
        servo and caudal range, BG range; the surge limit is the smaller of teleop's 2 Hz
        and the envelope's |N| max."""
        return cls(max_freq_hz=min(cls.max_freq_hz, envelope.max_freq_hz),
                   servo_range_deg=envelope.servo_range_deg,
                   caudal_range_deg=envelope.caudal_range_deg,
                   bg_range_m=(envelope.bg_min_m, envelope.bg_max_m), **kw)


class OperatorControls:
    """The operator's set-points and the FinCommand they make.  Call :meth:`press` for each
    key, :meth:`update` once per physics step with the vehicle's body velocities."""

    def __init__(self, settings: ControlSettings | None = None, amplitude_deg: float = 45.0,
                 bg_m: float = 0.003, armed: bool = False):
        self.settings = settings or ControlSettings()
        self.surge_hz = 0.0
        self.turn_hz = 0.0  # > 0: right fin faster, turns left (r > 0)
        self.center_deg = 0.0
        self.caudal_deg = 0.0
        self.amplitude_deg = amplitude_deg
        self.bg_m = bg_m
        self.armed = armed
        self.spin = 0  # +1 turn in place left, -1 right, 0 none
        self._spin_until = -math.inf
        self.braking = False
        self._brake_wave: tuple[float, float] = (0.0, 0.0)
        self._brake_sign: tuple[float, float] = (0.0, 0.0)
        self._brake_until: float | None = None  # an open-loop brake ends at this time
        self.quit = False
        self.last_key = ""
        # assist (sim.operator.realtime.OperatorSession engages sim.control.autopilot.Autopilot from these):
        self.assist: str | None = None  # the autopilot mode asked for, None: manual
        self.nudges: list[tuple[str, float]] = []  # set-point moves since the last step

    # --- input ---------------------------------------------------------------------------
    def press(self, key: str, now_s: float, surge_speed: float = 0.0,
              yaw_rate: float = 0.0) -> None:
        s = self.settings
        key = ALIASES.get(key, key)
        self.last_key = key
        if key == "q":
            self.quit = True
        elif key in ("m", "arm", "disarm"):
            # m toggles; "arm"/"disarm" (a ground station's arm command) set, so a repeated
            # command never flips the vehicle back
            self.armed = (not self.armed) if key == "m" else key == "arm"
            if not self.armed:
                self._clear_motion()
                self.assist = None
        elif key == "x":
            self._clear_motion()
            self.assist = None
        elif s.assist and key in ASSIST_KEYS:
            mode = ASSIST_KEYS[key]
            self.assist = None if self.assist == mode else mode
            self._clear_motion()  # the autopilot takes over from here (or flat fins)
        elif s.assist and key == "space":
            self.assist = "auto_brake"
            self._clear_motion()
        elif self.assist is not None and self._nudge(key):
            pass
        elif key == "space":
            self._start_brake(surge_speed, yaw_rate)
        elif key in ("w", "s"):
            self.braking = False
            step = s.freq_step_hz if key == "w" else -s.freq_step_hz
            self.surge_hz = _clamp(round(self.surge_hz + step, 9), -s.max_freq_hz, s.max_freq_hz)
        elif key in ("a", "d"):
            self.braking = False
            step = s.freq_step_hz if key == "a" else -s.freq_step_hz
            self.turn_hz = _clamp(round(self.turn_hz + step, 9), -s.max_freq_hz, s.max_freq_hz)
        elif key in ("z", "c"):
            self.braking = False
            self.spin = 1 if key == "z" else -1
            self._spin_until = now_s + s.hold_timeout_s
        elif key in ("r", "f"):
            step = -s.center_step_deg if key == "r" else s.center_step_deg
            limit = s.servo_range_deg - self.amplitude_deg
            self.center_deg = _clamp(self.center_deg + step, -limit, limit)
        elif key in ("t", "g"):
            step = s.caudal_step_deg if key == "t" else -s.caudal_step_deg
            self.caudal_deg = _clamp(self.caudal_deg + step, -s.caudal_range_deg, s.caudal_range_deg)
        elif key in ("[", "]"):
            step = -s.amplitude_step_deg if key == "[" else s.amplitude_step_deg
            limit = min(s.servo_range_deg - abs(self.center_deg), 85.0)
            self.amplitude_deg = _clamp(self.amplitude_deg + step, 0.0, limit)
        elif key in ("b", "n"):
            step = -s.bg_step_m if key == "b" else s.bg_step_m
            self.bg_m = _clamp(round(self.bg_m + step, 9), *s.bg_range_m)

    def _nudge(self, key: str) -> bool:
        """With assist on, a motion key moves a set-point; False if it ends the assist."""
        s = self.settings
        if self.assist == "auto_brake":
            if key in ("w", "s", "a", "d", "z", "c"):
                self.assist = None  # the operator swims on: manual again
            return False
        station = self.assist == "station_keep"
        moves = {"a": ("y" if station else "heading", s.point_step_m if station else s.heading_step_deg),
                 "d": ("y" if station else "heading", -(s.point_step_m if station else s.heading_step_deg)),
                 "w": ("x" if station else "speed", s.point_step_m if station else s.speed_step_m_s),
                 "s": ("x" if station else "speed", -(s.point_step_m if station else s.speed_step_m_s)),
                 "r": ("depth", -s.depth_step_m), "f": ("depth", s.depth_step_m)}
        if key not in moves:
            return False
        self.nudges.append(moves[key])
        return True

    # --- gamepad -------------------------------------------------------------------------
    def axis(self, name: str, value: float) -> None:
        """A stick position in [−1, 1] sets a set-point continuously (no latching needed:
        a stick reports where it is).  ``surge``: +1 full ahead; ``turn``: +1 full left;
        ``depth``: +1 full dive (centre of oscillation up, §4.3.2)."""
        s = self.settings
        value = _clamp(value, -1.0, 1.0)
        if name in ("surge", "turn") and value != 0.0:
            # a stick pushed ends a brake; a stick at rest (a centred stick's jitter inside the
            # dead zone, a pilot's sticks centred after pressing brake) lets it finish
            self.braking = False
        if name == "surge":
            self.surge_hz = round(value * s.max_freq_hz, 6)
        elif name == "turn":
            self.turn_hz = round(value * s.max_freq_hz, 6)
        elif name == "depth":
            limit = s.servo_range_deg - self.amplitude_deg
            self.center_deg = round(value * min(limit, 30.0), 6)
        else:
            raise ValueError(f"unknown axis {name!r}")

    def _clear_motion(self) -> None:
        self.surge_hz = self.turn_hz = 0.0
        self.spin = 0
        self._spin_until = -math.inf
        self.braking = False
        self._brake_until = None

    def neutral(self) -> None:
        """Neutral sticks: no surge, turn or spin, no brake (what a dropped mode leaves)."""
        self._clear_motion()

    def _start_brake(self, surge_speed: float, yaw_rate: float) -> None:
        right, left = self._wave_freqs(now_s=None)
        if right == 0.0 and left == 0.0:
            self._clear_motion()
            return
        # Reverse what each fin is doing; stop when the motion it opposed has died out.
        self._brake_wave = (-right, -left)
        spinning = right * left < 0
        self._brake_sign = (math.copysign(1.0, yaw_rate) if spinning and yaw_rate else 0.0,
                            math.copysign(1.0, surge_speed) if not spinning and surge_speed else 0.0)
        self._brake_until = None
        self.braking = True
        self.surge_hz = self.turn_hz = 0.0
        self.spin = 0

    def start_timed_brake(self, now_s: float, freq_hz: float, duration_s: float) -> None:
        """A brake that cannot see the speed (no estimate): ``freq_hz`` on both fins for
        ``duration_s`` from ``now_s``, then flat fins (``sim.control.modes.OpenLoopBrake``)."""
        self._clear_motion()
        self.assist = None
        if duration_s <= 0.0:
            return
        self._brake_wave = (freq_hz, freq_hz)
        self._brake_sign = (0.0, 0.0)
        self._brake_until = now_s + duration_s
        self.braking = True

    def wave_freqs(self) -> tuple[float, float]:
        """The two fins' N the controls ask for now (before arming)."""
        return self._wave_freqs(None)

    # --- per physics step ---------------------------------------------------------------
    def update(self, now_s: float, surge_speed: float, yaw_rate: float) -> None:
        if self.spin and now_s > self._spin_until:
            self.spin = 0
        if self.braking and self._brake_until is not None:
            if now_s >= self._brake_until:
                self.braking = False  # the predicted stop: flat fins
                self._brake_until = None
        elif self.braking:
            yaw_sign, surge_sign = self._brake_sign
            done_yaw = yaw_sign == 0.0 or yaw_rate * yaw_sign <= 0.0
            done_surge = surge_sign == 0.0 or surge_speed * surge_sign <= 0.0
            if done_yaw and done_surge:
                self.braking = False  # at rest: flat fins (N = 0), as in Chapter 3

    def _wave_freqs(self, now_s: float | None) -> tuple[float, float]:
        s = self.settings
        if self.braking:
            return self._brake_wave
        if self.spin:
            return (self.spin * s.spin_freq_hz, -self.spin * s.spin_freq_hz)
        right = _clamp(self.surge_hz + self.turn_hz / 2, -s.max_freq_hz, s.max_freq_hz)
        left = _clamp(self.surge_hz - self.turn_hz / 2, -s.max_freq_hz, s.max_freq_hz)
        return right, left

    def command(self) -> FinCommand:
        """What the fins should do now; disarmed means flat fins."""
        right, left = self._wave_freqs(None) if self.armed else (0.0, 0.0)
        return FinCommand(
            right=FinWave(right, self.amplitude_deg, self.center_deg),
            left=FinWave(left, self.amplitude_deg, self.center_deg),
            caudal_deg=self.caudal_deg,
            bg_m=self.bg_m,
        )


def _clamp(value: float, lo: float, hi: float) -> float:
    return min(max(value, lo), hi)
