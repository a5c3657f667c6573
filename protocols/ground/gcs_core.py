"""The pure core of the MAVLink ground-station face: pilot input -> FinCommand, failsafes.

No sockets and no clock live here: every function takes the time it needs as an argument, so
the behaviour is tested to the millisecond without waiting (tests/mavlink/test_core.py).
The I/O loop is :mod:`protocols.ground.gcs_bridge`.

Pilot input follows ArduSub's MANUAL_CONTROL conventions (docs/mavlink.md):

* ``x`` (forward, ±1000) -> both fins' frequency N = x/1000 · PILOT_MAX_HZ (signed: < 0
  reverses the waves and backs up);
* ``r`` (yaw, ±1000, > 0 turns right/clockwise seen from above, as in NED) -> a frequency
  difference: right fin N − y, left fin N + y with y = r/1000 · PILOT_YAW_HZ.  With x = 0 this
  is the thesis's turn in place (opposite waves, §3.3.1); with x > 0 a differential turn.
  The model's r > 0 turns *left* (docs/design.md), so a pilot's right turn speeds the left fin;
* ``z`` (0..1000, 500 neutral) -> the centre of oscillation of both fins:
  θc = (500 − z)/500 · PILOT_CTR_DEG.  Below 500 goes deeper: θc > 0 descends (Fig. 4.7);
* ``y`` (lateral) has no actuator on Model-4 (the fins make no side force of their own) and
  is ignored;
* buttons (edge-triggered, bit numbers configurable): brake (the Chapter 3 stop of
  :mod:`sim.operator.controls`: reverse the waves until the motion dies, then flat), all stop,
  disarm, arm.  After a brake or a stop the sticks must come back to neutral before they
  drive again, so a held stick does not restart the vehicle by surprise.

RC_CHANNELS_OVERRIDE is the same input in ArduSub's channel layout (3 throttle = z,
4 yaw = r, 5 forward = x, 6 lateral = y; 1100..1900 µs), which is what MAVProxy's ``rc``
command sends.  The mapping reuses :class:`sim.operator.controls.OperatorControls` (its frequency
limits and its brake), so a gamepad and the terminal operator drive the fins the same way.

Failsafes are ArduSub's (FS_PILOT_INPUT, FS_GCS_ENABLE): :class:`Failsafes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.core.commands import FinCommand
from sim.operator.controls import ControlSettings, OperatorControls

# ArduSub's RC input range (RC_MIN/RC_MAX defaults 1100/1900, trim 1500)
RC_TRIM_US = 1500
RC_HALF_RANGE_US = 400
RC_CHANNEL_X, RC_CHANNEL_Y, RC_CHANNEL_Z, RC_CHANNEL_R = 5, 6, 3, 4  # ArduSub's RCMAP defaults


@dataclass
class PilotSettings:
    """How stick deflection becomes a fin wave (the PILOT_* parameters)."""

    max_freq_hz: float = ControlSettings.max_freq_hz      # full x: 2 Hz, teleop's limit
    yaw_freq_hz: float = ControlSettings.spin_freq_hz     # full r: ±1 Hz opposite waves
    amplitude_deg: float = 45.0                           # the thesis's θmax (§4.3, §4.4)
    max_center_deg: float = 30.0                          # §4.3.2 drives θc ±30° at 45°
    servo_range_deg: float = 90.0
    brake_button: int = 0
    stop_button: int = 1
    disarm_button: int = 6     # ArduSub's default joystick layout: back = disarm,
    arm_button: int = 7        # start = arm
    neutral_band: int = 50     # |x|, |r| below this count as "centred" for re-engaging


@dataclass(frozen=True)
class PilotInput:
    """One MANUAL_CONTROL sample in ArduSub's units."""

    x: int = 0
    y: int = 0
    z: int = 500
    r: int = 0
    buttons: int = 0


INVALID_AXIS = 0x7FFF  # MAVLink: INT16_MAX marks an axis the sender does not drive


def input_from_manual_control(x: int, y: int, z: int, r: int, buttons: int) -> PilotInput:
    """Clamp a MANUAL_CONTROL message into ArduSub's ranges (out-of-range values are clipped,
    not refused: a joystick calibrated a little wide must still drive).  An axis marked
    invalid (INT16_MAX, the message's "not driven") is neutral -- clipped, it would be full
    ahead on x."""

    def axis(value: int, neutral: int, lo: int) -> int:
        return neutral if value == INVALID_AXIS else _clip(value, lo, 1000)

    return PilotInput(axis(x, 0, -1000), axis(y, 0, -1000), axis(z, 500, 0), axis(r, 0, -1000),
                      int(buttons) & 0xFFFF)


def input_from_rc_override(channels: list[int], previous: PilotInput) -> PilotInput:
    """RC_CHANNELS_OVERRIDE (chan1_raw..chan8_raw, µs) in ArduSub's channel map.  0 releases
    a channel (back to neutral) and UINT16_MAX leaves it unchanged, as the message defines."""

    def stick(channel: int, old: int, neutral: int, scale: float, lo: int, hi: int) -> int:
        raw = channels[channel - 1] if channel - 1 < len(channels) else 0xFFFF
        if raw == 0xFFFF:
            return old
        if raw == 0:
            return neutral
        return _clip(int(round(neutral + (raw - RC_TRIM_US) * scale)), lo, hi)

    p = previous
    return PilotInput(
        x=stick(RC_CHANNEL_X, p.x, 0, 1000 / RC_HALF_RANGE_US, -1000, 1000),
        y=stick(RC_CHANNEL_Y, p.y, 0, 1000 / RC_HALF_RANGE_US, -1000, 1000),
        z=stick(RC_CHANNEL_Z, p.z, 500, 500 / RC_HALF_RANGE_US, 0, 1000),
        r=stick(RC_CHANNEL_R, p.r, 0, 1000 / RC_HALF_RANGE_US, -1000, 1000),
        buttons=p.buttons)


class PilotButtons:
    """ArduSub's gamepad buttons, edge-triggered, and the brake/stop latch: after a brake or a
    stop the sticks drive again only once surge and yaw are centred.  The one rule for
    ``mavlink serve`` (:class:`PilotMapper`) and ``teleop --pilot``
    (``protocols.ground.pilot_input``)."""

    def __init__(self, settings: PilotSettings):
        self.settings = settings
        self.held = 0           # the buttons down in the last sample
        self.latched = False

    def pressed(self, sample: PilotInput) -> list[str]:
        """The keys this sample's newly pressed buttons mean, in the order they act:
        'space' (brake), 'x' (stop), 'disarm', 'arm'.  Brake and stop latch the sticks."""
        s = self.settings
        pressed = sample.buttons & ~self.held
        self.held = sample.buttons
        keys = [key for key, button in (("space", s.brake_button), ("x", s.stop_button),
                                        ("disarm", s.disarm_button), ("arm", s.arm_button))
                if pressed & (1 << button)]
        if "space" in keys or "x" in keys:
            self.latched = True
        return keys

    def sticks_drive(self, sample: PilotInput, still_braking: bool = False) -> bool:
        """Whether the sticks may drive now (a latch is released by centred sticks once the
        brake, if any, has finished)."""
        s = self.settings
        centred = abs(sample.x) < s.neutral_band and abs(sample.r) < s.neutral_band
        if self.latched and centred and not still_braking:
            self.latched = False
        return not self.latched


class PilotMapper:
    """Pilot input -> FinCommand.  Call :meth:`input` per MANUAL_CONTROL (or RC override),
    :meth:`tick` once per loop with the vehicle's surge speed u and yaw rate r (model frame),
    and read :meth:`command`.  :meth:`input` returns the button actions to perform
    ('arm', 'disarm') -- arming is the vehicle's business, not the mapper's."""

    def __init__(self, settings: PilotSettings | None = None):
        self.settings = settings or PilotSettings()
        s = self.settings
        self.controls = OperatorControls(
            ControlSettings(max_freq_hz=s.max_freq_hz, spin_freq_hz=s.yaw_freq_hz,
                            servo_range_deg=s.servo_range_deg),
            amplitude_deg=s.amplitude_deg, armed=True)
        self.controls.bg_m = None  # keep the vehicle's BG: sticks do not move the weight
        self.last = PilotInput()
        self.buttons = PilotButtons(self.settings)

    def _sync_settings(self) -> None:
        s, c = self.settings, self.controls.settings
        c.max_freq_hz, c.spin_freq_hz, c.servo_range_deg = s.max_freq_hz, s.yaw_freq_hz, s.servo_range_deg
        self.controls.amplitude_deg = s.amplitude_deg

    def input(self, sample: PilotInput, now_s: float, surge_speed: float = 0.0,
              yaw_rate: float = 0.0) -> list[str]:
        s = self.settings
        self._sync_settings()
        actions: list[str] = []   # arming is the vehicle's: returned, not done here
        c = self.controls
        for key in self.buttons.pressed(sample):
            if key == "space":
                c.press("space", now_s, surge_speed=surge_speed, yaw_rate=yaw_rate)
            elif key == "x":
                c.press("x", now_s)
            else:
                actions.append(key)
        self.last = sample
        if self.buttons.sticks_drive(sample, still_braking=c.braking):
            c.braking = False
            c.surge_hz = sample.x / 1000.0 * s.max_freq_hz
            # turn_hz > 0 turns the model left (right fin faster); a pilot's r > 0 turns right
            c.turn_hz = -2.0 * sample.r / 1000.0 * s.yaw_freq_hz
        limit = max(s.servo_range_deg - s.amplitude_deg, 0.0)
        c.center_deg = _clip_f((500 - sample.z) / 500.0 * s.max_center_deg, -limit, limit)
        return actions

    def neutral(self) -> None:
        """Sticks centred, throttle at 500 (what ArduSub's set_neutral_controls does)."""
        self.input(PilotInput(buttons=self.buttons.held), 0.0)

    def tick(self, now_s: float, surge_speed: float, yaw_rate: float) -> None:
        self.controls.update(now_s, surge_speed, yaw_rate)

    def command(self) -> FinCommand:
        return self.controls.command()


# --- failsafes ------------------------------------------------------------------------------
FS_PILOT_DISABLED, FS_PILOT_NEUTRAL, FS_PILOT_DISARM = 0, 1, 2
FS_GCS_DISABLED, FS_GCS_STOP = 0, 1

# MAV_SEVERITY
SEVERITY_CRITICAL, SEVERITY_WARNING, SEVERITY_INFO = 2, 4, 6


@dataclass(frozen=True)
class FailsafeEvent:
    kind: str          # 'pilot_lost', 'pilot_regained', 'gcs_lost', 'gcs_regained'
    action: str        # 'neutral', 'disarm', 'stop' or 'none'
    severity: int
    text: str          # STATUSTEXT (<= 50 characters)
    at_s: float


class Failsafes:
    """ArduSub's pilot-input and GCS-heartbeat failsafes as a state machine on given times.

    * Pilot input (FS_PILOT_INPUT, FS_PILOT_TIMEOUT): while armed, no MANUAL_CONTROL / RC
      override for ``pilot_timeout_s`` -> 'neutral' (centred sticks: flat-centred fins at
      N = 0) or also 'disarm'.  The timer restarts when the vehicle arms, so arming without a
      joystick gives the pilot the full timeout.  Announced once per loss.
    * GCS heartbeat (FS_GCS_ENABLE, FS_GCS_TIMEOUT): once a ground station's HEARTBEAT has
      been seen, none for ``gcs_timeout_s`` -> 'stop' (all stop: flat fins, disarmed).
      Never fires before the first heartbeat, as ArduSub.
    """

    def __init__(self, pilot_action: int = FS_PILOT_NEUTRAL, pilot_timeout_s: float = 3.0,
                 gcs_action: int = FS_GCS_STOP, gcs_timeout_s: float = 5.0):
        self.pilot_action = pilot_action
        self.pilot_timeout_s = pilot_timeout_s
        self.gcs_action = gcs_action
        self.gcs_timeout_s = gcs_timeout_s
        self.last_pilot_s: float | None = None
        self.last_gcs_s: float | None = None
        self.pilot_lost = False
        self.gcs_lost = False
        self._was_armed = False

    def pilot_input(self, now_s: float) -> list[FailsafeEvent]:
        self.last_pilot_s = now_s
        if self.pilot_lost:
            self.pilot_lost = False
            return [FailsafeEvent("pilot_regained", "none", SEVERITY_INFO,
                                  "Manual control regained", now_s)]
        return []

    def gcs_heartbeat(self, now_s: float) -> list[FailsafeEvent]:
        self.last_gcs_s = now_s
        if self.gcs_lost:
            self.gcs_lost = False
            return [FailsafeEvent("gcs_regained", "none", SEVERITY_INFO,
                                  "GCS heartbeat regained", now_s)]
        return []

    def tick(self, now_s: float, armed: bool) -> list[FailsafeEvent]:
        events: list[FailsafeEvent] = []
        if armed and not self._was_armed:
            self.last_pilot_s = now_s  # a fresh arm gives the pilot the whole timeout
            self.pilot_lost = False
        self._was_armed = armed
        if (armed and self.pilot_action != FS_PILOT_DISABLED and not self.pilot_lost
                and self.last_pilot_s is not None
                and now_s - self.last_pilot_s >= self.pilot_timeout_s):
            self.pilot_lost = True
            disarm = self.pilot_action == FS_PILOT_DISARM
            events.append(FailsafeEvent(
                "pilot_lost", "disarm" if disarm else "neutral", SEVERITY_CRITICAL,
                "Failsafe: lost manual control, " + ("disarming" if disarm else "fins neutral"),
                now_s))
        if (self.gcs_action != FS_GCS_DISABLED and not self.gcs_lost and self.last_gcs_s is not None
                and now_s - self.last_gcs_s >= self.gcs_timeout_s):
            self.gcs_lost = True
            events.append(FailsafeEvent("gcs_lost", "stop", SEVERITY_CRITICAL,
                                        "Failsafe: GCS heartbeat lost, all stop", now_s))
        return events

    @property
    def active(self) -> bool:
        return self.pilot_lost or self.gcs_lost


def _clip(value, lo: int, hi: int) -> int:
    return int(min(max(int(value), lo), hi))


def _clip_f(value: float, lo: float, hi: float) -> float:
    return min(max(value, lo), hi) if math.isfinite(value) else 0.0
