"""ArduSub's flight modes on Model-4: what a ground station's mode and sticks mean to the
autopilot (``sim.control.autopilot``), with no wire code (``protocols.ground.gcs_bridge`` decodes MAVLink and
calls this).

ArduSub's custom modes and the meaning of the pilot's sticks in each (ArduSub's own
documentation: "Flight Modes"; MANUAL_CONTROL x forward, y right, z throttle, r yaw right,
here normalised to −1..1 with throttle 0 at its centre and + up):

============  ====  ==========================================================================
mode          num   the fins do
============  ====  ==========================================================================
MANUAL        19    what the sticks say, open loop (the bridge's own mapping; :meth:`command`
                    returns None)
STABILIZE     0     roll and pitch held level; yaw stick turns the heading set-point, forward
                    stick sets the speed, throttle is a heave force (no depth hold)
ALT_HOLD      2     as STABILIZE, but throttle moves the depth set-point (centred: holds depth)
POSHOLD       16    x, y and ψ held (station keeping); forward/lateral sticks move the held
                    point, yaw stick the heading, throttle the depth
GUIDED        4     goes to the point of SET_POSITION_TARGET_LOCAL_NED (:meth:`go_to`) along a
                    line of sight and holds it there; sticks ignored, as ArduSub does
============  ====  ==========================================================================

Other ArduSub modes (ACRO 1, AUTO 3, CIRCLE 7, SURFACE 9) are refused with a reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.control.autopilot import Autopilot
from sim.control.modes import mode_problem
from sim.core.commands import FinCommand
from sim.model import sixdof

ARDUSUB_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "GUIDED": 4, "POSHOLD": 16, "MANUAL": 19}
# what each ArduSub mode needs of the estimate: the assisted mode of sim.control.modes whose loops it
# runs (GUIDED's waypoints and POSHOLD's station keeping need a position; ALT_HOLD the depth)
MODE_NEEDS = {"STABILIZE": "stabilize", "ALT_HOLD": "depth_hold", "POSHOLD": "station_keep",
              "GUIDED": "waypoints"}
ARDUSUB_MODE_NAMES = {number: name for name, number in ARDUSUB_MODES.items()}
REFUSED = {1: "ACRO", 3: "AUTO", 7: "CIRCLE", 9: "SURFACE"}


@dataclass(frozen=True)
class Sticks:
    """The pilot's input, each −1..1: forward, lateral (+ right), throttle (+ up, 0 centred),
    yaw (+ right turn)."""

    forward: float = 0.0
    lateral: float = 0.0
    throttle: float = 0.0
    yaw: float = 0.0

    def clipped(self) -> Sticks:
        return Sticks(*(max(-1.0, min(1.0, float(v))) if math.isfinite(v) else 0.0
                        for v in (self.forward, self.lateral, self.throttle, self.yaw)))


@dataclass(frozen=True)
class StickScale:
    """What full stick means in each mode."""

    speed_m_s: float = 0.2  # forward stick → surge speed set-point
    yaw_rate_deg_s: float = 15.0  # yaw stick → heading set-point rate
    depth_rate_m_s: float = 0.04  # throttle → depth set-point rate (ALT_HOLD, POSHOLD)
    heave_n: float = 1.0  # throttle → heave force (STABILIZE)
    position_rate_m_s: float = 0.05  # POSHOLD: sticks move the held point
    deadband: float = 0.05  # |stick| below this is centred


class ArduSubModes:
    """The mode state of one vehicle: :meth:`set_mode`, :meth:`sticks`, :meth:`go_to`,
    :meth:`command` (every model step or bridge tick)."""

    def __init__(self, autopilot: Autopilot | None = None, scale: StickScale | None = None):
        self.autopilot = autopilot or Autopilot()
        self.scale = scale or StickScale()
        self.mode = "MANUAL"
        self.input = Sticks()
        self._last_time: float | None = None
        self.dropped: str | None = None  # why the last mode fell back to MANUAL (read once)

    @property
    def custom_mode(self) -> int:
        return ARDUSUB_MODES[self.mode]

    def problem(self, name: str, estimate) -> str | None:
        """Why ArduSub mode ``name`` cannot run on ``estimate`` (``sim.control.modes``), or None."""

        needs = MODE_NEEDS.get(name)
        return None if needs is None or estimate is None else mode_problem(needs, estimate, name)

    def set_mode(self, custom_mode: int, state, time_s: float, estimate=None) -> str | None:
        """Switch to ArduSub custom mode ``custom_mode`` at ``state``; None when accepted, else
        why not (one line for a STATUSTEXT).  ``estimate`` (``sim.model.estimation.Estimate``): a
        mode whose sources it lacks is refused ("ALT_HOLD needs depth: ...")."""
        name = ARDUSUB_MODE_NAMES.get(int(custom_mode))
        if name is None:  # short: a STATUSTEXT carries 50 characters in one frame
            what = REFUSED.get(int(custom_mode), f"mode {custom_mode}")
            return f"{what} is not available on Model-4"
        problem = self.problem(name, estimate)
        if problem is not None:
            return problem
        pilot = self.autopilot
        self.mode = name
        self._last_time = time_s
        if name == "MANUAL":
            pilot.disengage()
        elif name in ("STABILIZE", "ALT_HOLD"):
            pilot.engage("depth_hold", state, time_s)
        else:  # POSHOLD, GUIDED: hold the point where the mode engaged
            pilot.engage("station_keep", state, time_s)
        pilot.heave_by_hand(None)
        return None

    def sticks(self, sticks: Sticks) -> None:
        """The pilot's latest input (held until the next)."""
        self.input = sticks.clipped()

    def go_to(self, north_m: float, east_m: float, down_m: float, state, time_s: float
              ) -> str | None:
        """GUIDED's target (SET_POSITION_TARGET_LOCAL_NED; NED → the model's x, −y, −z)."""
        if self.mode != "GUIDED":
            return "a position target needs GUIDED mode"
        if not all(math.isfinite(v) for v in (north_m, east_m, down_m)):
            return "position target must be finite"
        self.autopilot.engage("waypoints", state, time_s,
                              waypoints=[(float(north_m), -float(east_m), -float(down_m))],
                              speed_m_s=self.scale.speed_m_s)
        return None

    def command(self, time_s: float, state, estimate=None) -> FinCommand | None:
        """The fin command for this step; None in MANUAL (the bridge maps the sticks).  With
        ``estimate``: a mode whose source went stale drops to MANUAL (:attr:`dropped` says
        why) and returns None."""
        if self.mode == "MANUAL":
            return None
        problem = self.problem(self.mode, estimate)
        if problem is not None:
            self.dropped = f"MANUAL: {problem}"
            self.mode = "MANUAL"
            self.autopilot.disengage()
            self.input = Sticks()
            return None
        pilot = self.autopilot
        state = np.asarray(state, dtype=float)
        dt = 0.0 if self._last_time is None else max(time_s - self._last_time, 0.0)
        self._last_time = time_s
        s = self.input
        k = self.scale

        def live(value):
            return 0.0 if abs(value) < k.deadband else value

        if self.mode in ("STABILIZE", "ALT_HOLD", "POSHOLD"):
            # yaw right: ψ decreases (z up, ψ to the left)
            pilot.turn_heading(-live(s.yaw) * math.radians(k.yaw_rate_deg_s) * dt)
        if self.mode in ("STABILIZE", "ALT_HOLD"):
            pilot.set_speed(live(s.forward) * k.speed_m_s)
        if self.mode == "ALT_HOLD" or self.mode == "POSHOLD":
            pilot.change_depth(-live(s.throttle) * k.depth_rate_m_s * dt, lo=-10.0)
        if self.mode == "STABILIZE":
            pilot.heave_by_hand(live(s.throttle) * k.heave_n, -float(state[sixdof.IZ]))
        if self.mode == "POSHOLD" and (live(s.forward) or live(s.lateral)):
            psi = float(state[sixdof.IPSI])
            # forward along the heading; lateral + right, i.e. −y in the body frame
            fx = live(s.forward) * k.position_rate_m_s * dt
            fy = -live(s.lateral) * k.position_rate_m_s * dt
            pilot.move_point(fx, fy, psi)
        return pilot.update(time_s, state)
