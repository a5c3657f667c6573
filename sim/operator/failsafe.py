"""ArduSub's vehicle failsafes and pre-arm checks as pure state machines on given times: the
one implementation behind ``mavlink serve`` (``protocols.ground.gcs_bridge``) and teleop.

No clock and no I/O here: every call takes ``now_s`` (any monotonic clock) and what the board
last reported (:class:`Health`), so the timers are tested to the millisecond without waiting.
The pilot-input and GCS-heartbeat failsafes are ``protocols.ground.gcs_core.Failsafes`` (they are
about the ground station's link, which only the bridge has).

Each failsafe has ArduSub's parameter, values and default (ArduSub's ``Parameters.cpp``,
``failsafe.cpp``; the battery ones are ArduPilot's ``AP_BattMonitor`` parameters).  Actions
are ArduSub's ``Failsafe_Action``: 0 none, 1 warn, 2 disarm, 3 surface (the leak failsafe
numbers its own: 0 off, 1 warn, 2 surface).  Where ArduSub's default is a number for its own
hardware it says so and gives Model-4's:

============================  ===========================================  ================
failsafe                      trigger                                      STATUSTEXT
============================  ===========================================  ================
leak (FS_LEAK_ENABLE, 1 warn) the leak detector reports water, at once;    Leak Detected
                              cleared after 2 s dry; repeated every 20 s
battery low (BATT_LOW_VOLT,   voltage below BATT_LOW_VOLT for              Battery 1 is low
BATT_LOW_TIMER 10 s,          BATT_LOW_TIMER seconds without a break
BATT_FS_LOW_ACT 0)
battery critical              below BATT_CRT_VOLT (0 = off, ArduPilot's    Battery 1 is
(BATT_CRT_VOLT, BATT_FS_CRT_  default) for BATT_LOW_TIMER                   critical
ACT 0)
enclosure pressure            above FS_PRESS_MAX (105000 Pa) for 2 s;      Internal pressure
(FS_PRESS_ENABLE 0, warn)     repeated every 30 s                          critical!
enclosure temperature         above FS_TEMP_MAX (62 °C) for 2 s; every     Internal
(FS_TEMP_ENABLE 0, warn)      30 s                                         temperature
                                                                           critical!
crash (FS_CRASH_CHECK 0:      armed, in a stabilised mode, tilt error      Crash detected
off, 1 warn, 2 disarm)        over 30° for 2 s
depth sensor                  a depth sensor that was present goes         Depth sensor
                              silent (the modes that need it drop to        error!
                              MANUAL: ``sim.control.pilot_modes``)
============================  ===========================================  ================

BATT_LOW_VOLT's ArduPilot default, 10.5 V, is 3.5 V a cell of a 3S pack; Model-4's servo
supply is a 2S pack (7.4 V nominal, the board's ``supply_voltage_v``), so the default here is
the same 3.5 V a cell: 7.0 V.  A failsafe acts once per onset (ArduSub: "Failsafe actions are
only executed once when a failsafe is triggered"); it re-acts if it clears and comes back.

"Surface" on a fin robot (docs/mavlink.md, "Failsafes"): :func:`surface_command`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sim.core.commands import FinCommand

# MAV_SEVERITY
SEVERITY_CRITICAL, SEVERITY_WARNING, SEVERITY_INFO = 2, 4, 6

ACTION_NONE, ACTION_WARN, ACTION_DISARM, ACTION_SURFACE = 0, 1, 2, 3
FS_LEAK_DISABLED, FS_LEAK_WARN, FS_LEAK_SURFACE = 0, 1, 2
FS_CRASH_DISABLED, FS_CRASH_WARN, FS_CRASH_DISARM = 0, 1, 2

LEAK_CLEAR_S = 2.0            # ArduSub: "cleared if the leak detector reports no leaks for 2 s"
LEAK_REPEAT_S = 20.0          # failsafe_leak_check: a warning every 20 s
ENCLOSURE_TRIGGER_S = 2.0     # failsafe_internal_*_check: 2 s above the threshold
ENCLOSURE_REPEAT_S = 30.0
CRASH_ANGLE_DEG = 30.0        # CRASH_CHECK_ANGLE_DEVIATION_DEG
CRASH_TRIGGER_S = 2.0         # CRASH_CHECK_TRIGGER_MS
# how old a board's health report may be and still be "now" (it sends them at 2 Hz)
HEALTH_STALE_S = 1.5

# "surface": a climbing wave while the depth says we are under (θc < 0 rises, Fig. 4.7)
SURFACE_FREQ_HZ = 1.0
SURFACE_AMPLITUDE_DEG = 45.0
SURFACE_CENTER_DEG = -30.0    # §4.3.2 drives θc ±30° at 45°: the thesis's climb
SURFACE_DONE_DEPTH_M = 0.3    # shallower than this counts as surfaced


@dataclass(frozen=True)
class Health:
    """What the board last reported of its failsafe inputs; None = not known (no such
    sensor, or its report is older than :data:`HEALTH_STALE_S`)."""

    voltage_v: float | None = None
    current_a: float | None = None
    consumed_mah: float | None = None
    remaining_pct: int | None = None
    leak: bool | None = None
    enclosure_pressure_pa: float | None = None
    enclosure_temperature_c: float | None = None

    @property
    def has_battery(self) -> bool:
        return self.voltage_v is not None


@dataclass
class HealthSettings:
    """The parameters (ArduSub's names in the comments; defaults as the module says)."""

    leak_action: int = FS_LEAK_WARN          # FS_LEAK_ENABLE
    batt_low_volt: float = 7.0               # BATT_LOW_VOLT [V] (2S at 3.5 V a cell)
    batt_low_timer_s: float = 10.0           # BATT_LOW_TIMER [s]
    batt_low_action: int = ACTION_NONE       # BATT_FS_LOW_ACT
    batt_crt_volt: float = 0.0               # BATT_CRT_VOLT [V], 0 = off
    batt_crt_action: int = ACTION_NONE       # BATT_FS_CRT_ACT
    press_action: int = 0                    # FS_PRESS_ENABLE: 0 off, 1 warn
    press_max_pa: float = 105000.0           # FS_PRESS_MAX [Pa]
    temp_action: int = 0                     # FS_TEMP_ENABLE: 0 off, 1 warn
    temp_max_c: float = 62.0                 # FS_TEMP_MAX [degC]
    crash_action: int = FS_CRASH_DISABLED    # FS_CRASH_CHECK


@dataclass(frozen=True)
class FailsafeEvent:
    kind: str          # e.g. 'leak', 'battery_low', 'pilot_lost', 'gcs_regained'
    action: str        # 'none', 'warn', 'neutral', 'disarm', 'stop', 'surface'
    severity: int
    text: str          # STATUSTEXT (<= 50 characters)
    at_s: float


_ACTION_NAMES = {ACTION_NONE: "none", ACTION_WARN: "warn", ACTION_DISARM: "disarm",
                 ACTION_SURFACE: "surface"}


@dataclass
class _Timer:
    """Seconds a condition has held without a break (ArduPilot's 'last good' time)."""

    since: float | None = None

    def update(self, bad: bool, now_s: float) -> float:
        if not bad:
            self.since = None
            return 0.0
        if self.since is None:
            self.since = now_s
        return now_s - self.since


@dataclass
class HealthFailsafes:
    """:meth:`tick` once per loop; returns the events of this tick (each failsafe's onset
    once, its repeats, its clearing)."""

    settings: HealthSettings = field(default_factory=HealthSettings)

    def __post_init__(self):
        self.active: set[str] = set()
        self._timers = {k: _Timer() for k in ("battery_low", "battery_critical", "pressure",
                                              "temperature", "crash")}
        self._last_leak_s: float | None = None
        self._leak_warned_s = -math.inf
        self._enclosure_warned = {"pressure": -math.inf, "temperature": -math.inf}
        self._depth_seen = False

    def tick(self, now_s: float, health: Health, armed: bool, tilt_error_deg: float | None = None,
             stabilised: bool = False, depth_fresh: bool | None = None) -> list[FailsafeEvent]:
        s = self.settings
        out: list[FailsafeEvent] = []
        out += self._leak(now_s, health.leak, armed)
        v = health.voltage_v
        for kind, volt, action, word in (
                ("battery_critical", s.batt_crt_volt, s.batt_crt_action, "critical"),
                ("battery_low", s.batt_low_volt, s.batt_low_action, "low")):
            held = self._timers[kind].update(v is not None and volt > 0 and v < volt, now_s)
            if held >= s.batt_low_timer_s and kind not in self.active:
                if kind == "battery_low" and "battery_critical" in self.active:
                    continue  # the critical one already acted
                self.active.add(kind)
                used = f" used {health.consumed_mah:.0f} mAh" if health.consumed_mah is not None else ""
                out.append(FailsafeEvent(kind, _ACTION_NAMES.get(action, "none"),
                                         SEVERITY_CRITICAL,
                                         f"Battery 1 is {word} {v:.2f}V{used}", now_s))
            elif held == 0.0 and kind in self.active and v is not None:
                self.active.discard(kind)
        for kind, value, limit, enabled, text in (
                ("pressure", health.enclosure_pressure_pa, s.press_max_pa, s.press_action,
                 "Internal pressure critical!"),
                ("temperature", health.enclosure_temperature_c, s.temp_max_c, s.temp_action,
                 "Internal temperature critical!")):
            if not enabled:
                self._timers[kind].update(False, now_s)
                self.active.discard(kind)
                continue
            held = self._timers[kind].update(value is not None and value >= limit, now_s)
            if held >= ENCLOSURE_TRIGGER_S:
                self.active.add(kind)
                if now_s - self._enclosure_warned[kind] >= ENCLOSURE_REPEAT_S:
                    self._enclosure_warned[kind] = now_s
                    out.append(FailsafeEvent(kind, "warn", SEVERITY_WARNING, text, now_s))
            elif held == 0.0:
                self.active.discard(kind)
                self._enclosure_warned[kind] = -math.inf
        out += self._crash(now_s, armed, tilt_error_deg, stabilised)
        if depth_fresh is not None:
            if depth_fresh:
                self._depth_seen = True
                self.active.discard("depth")
            elif self._depth_seen and "depth" not in self.active:
                self.active.add("depth")
                out.append(FailsafeEvent("depth", "none", SEVERITY_CRITICAL,
                                         "Depth sensor error!", now_s))
        return out

    def held_since_s(self, kind: str) -> float | None:
        """When ``kind``'s condition began to hold (this object's clock), or None while it
        does not: a timed failsafe acts its timer's seconds after this, not after the fault
        that caused it (the crash check's tilt crosses 30° only once the estimate follows)."""
        timer = self._timers.get(kind)
        return None if timer is None else timer.since

    def _leak(self, now_s: float, leak: bool | None, armed: bool) -> list[FailsafeEvent]:
        s = self.settings
        if s.leak_action == FS_LEAK_DISABLED:
            self.active.discard("leak")
            return []
        if leak:
            self._last_leak_s = now_s
        elif "leak" in self.active and (self._last_leak_s is None
                                        or now_s - self._last_leak_s >= LEAK_CLEAR_S):
            self.active.discard("leak")
            self._leak_warned_s = -math.inf
            return [FailsafeEvent("leak_cleared", "none", SEVERITY_INFO, "Leak cleared", now_s)]
        if not leak:
            return []
        out = []
        onset = "leak" not in self.active
        if onset or now_s - self._leak_warned_s >= LEAK_REPEAT_S:
            self._leak_warned_s = now_s
            action = "surface" if onset and s.leak_action == FS_LEAK_SURFACE and armed else (
                "warn" if onset else "none")
            out.append(FailsafeEvent("leak", action, SEVERITY_CRITICAL, "Leak Detected", now_s))
        self.active.add("leak")
        return out

    def _crash(self, now_s: float, armed: bool, tilt: float | None, stabilised: bool):
        s = self.settings
        bad = (armed and s.crash_action != FS_CRASH_DISABLED and stabilised and tilt is not None
               and tilt > CRASH_ANGLE_DEG)
        held = self._timers["crash"].update(bad, now_s)
        if not bad:
            self.active.discard("crash")
            return []
        if held < CRASH_TRIGGER_S or "crash" in self.active:
            return []
        self.active.add("crash")
        return [FailsafeEvent("crash", "disarm" if s.crash_action == FS_CRASH_DISARM else "warn",
                              SEVERITY_WARNING, "Crash detected", now_s)]


def tilt_error_deg(roll_rad: float, pitch_rad: float) -> float:
    """The stabilised modes hold roll and pitch level (``sim.control.pilot_modes``): the attitude
    error the crash check watches is the tilt from level, the angle between the body's z axis
    and the vertical (the heading set-point moves with the stick, so yaw is left out)."""
    c = math.cos(roll_rad) * math.cos(pitch_rad)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def surface_command(depth_m: float | None) -> FinCommand | None:
    """The "surface" action on Model-4: a climbing wave (both fins 1 Hz, 45°, θc = −30°: the
    thesis's vertical manoeuvre upwards, §4.3.2, Fig. 4.7) while the measured depth is deeper
    than :data:`SURFACE_DONE_DEPTH_M`; None (flat fins and disarm) once surfaced, or at once
    when no depth is measured -- a climb that cannot see the surface would run on into it or
    the tank's wall, and the flat robot then rises on its own positive buoyancy (docs/mavlink.md
    says why)."""
    if depth_m is None or not math.isfinite(depth_m) or depth_m <= SURFACE_DONE_DEPTH_M:
        return None
    return FinCommand.both(SURFACE_FREQ_HZ, SURFACE_AMPLITUDE_DEG, SURFACE_CENTER_DEG)


# --- pre-arm checks (ArduSub's AP_Arming_Sub + AP_Arming) -------------------------------------
# ARMING_CHECK bits (ArduPilot's AP_Arming::Check): 1 = all; a check runs if bit 0 or its own
# bit is set; 0 skips them all
ARMING_CHECK_ALL = 1
ARMING_CHECK_INS = 1 << 3        # inertial sensors: the IMU the mode needs
ARMING_CHECK_BATTERY = 1 << 8
ARMING_CHECK_SYSTEM = 1 << 12    # the board answering and fresh, no leak, servo driver
#                                  healthy, servo calibration loaded
ARMING_CHECK_PARAMETERS = 1 << 4  # the mode's sensors


@dataclass(frozen=True)
class ArmingInputs:
    """What the pre-arm checks look at."""

    board_fresh: bool                 # the board answered within its stale limit
    board_problem: str | None = None  # why not (the board's or the link's own words)
    health: Health = Health()
    mode_problem: str | None = None   # the selected mode's missing sensor (sim.control.modes)
    batt_low_volt: float = 7.0
    # the board's servos (SQUID_FAULT_SERVO_DRIVER, SQUID_BOARD_INFO flag 64): True healthy /
    # loaded, False not, None not known -- refused like False, never taken as healthy.  The
    # defaults are the in-process model's: no servos, so no driver to fail and nothing to
    # calibrate; a board client passes what its board says
    servo_driver_healthy: bool | None = True
    calibration_loaded: bool | None = True


def prearm_failure(inputs: ArmingInputs, arming_check: int = ARMING_CHECK_ALL) -> str | None:
    """The first failing check as ArduPilot words it ("PreArm: ..."), or None to arm.
    In order: the board answering and fresh, no leak, the servo driver healthy, a servo
    calibration loaded (ARMING_CHECK_SYSTEM), the battery above ``batt_low_volt``
    (ARMING_CHECK_BATTERY), the selected mode's sensors.  ``arming_check``: ARMING_CHECK; a
    cleared bit skips that check (0 skips all: ArduPilot's "Arming checks disabled")."""

    def on(bit: int) -> bool:
        return bool(arming_check & ARMING_CHECK_ALL or arming_check & bit)

    h = inputs.health
    if on(ARMING_CHECK_SYSTEM):
        if not inputs.board_fresh:
            return f"PreArm: Board not answering: {inputs.board_problem or 'no status'}"
        if h.leak:
            return "PreArm: Leak Detected"
        if not inputs.servo_driver_healthy:  # <= 50 characters: one STATUSTEXT frame
            return ("PreArm: Servo driver health unknown" if inputs.servo_driver_healthy is None
                    else "PreArm: Servo driver unhealthy")
        if not inputs.calibration_loaded:
            return ("PreArm: Servo calibration unknown" if inputs.calibration_loaded is None
                    else "PreArm: Servo calibration not loaded")
    if on(ARMING_CHECK_BATTERY) and h.voltage_v is not None and inputs.batt_low_volt > 0 \
            and h.voltage_v < inputs.batt_low_volt:
        # <= 50 characters: one STATUSTEXT frame
        return f"PreArm: Battery 1 {h.voltage_v:.2f}V below arming {inputs.batt_low_volt:.2f}V"
    if on(ARMING_CHECK_PARAMETERS | ARMING_CHECK_INS) and inputs.mode_problem:
        return f"PreArm: {inputs.mode_problem}"
    return None
