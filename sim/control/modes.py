"""The assisted modes and what each needs to know: one class per mode, as ArduSub's
``Mode`` classes answer ``requires_GPS()`` and ``has_manual_throttle()`` (ArduSub/mode.h).

A mode names the sources its loops close on -- the attitude (an IMU), the depth (a pressure
sensor), a surge-speed estimate (the model-aided filter of ``sim.model.estimation`` needs the attitude;
a DVL measures it), a position (a fix: a USBL or the tank's tracker) -- and the largest σ it
accepts for each.  :meth:`AssistMode.problem` says, in one line, why a mode cannot run on an
estimate ("ALT_HOLD needs depth: this board measures none"); an operator's engage is refused
with that line, and a mode already engaged whose source goes stale drops to MANUAL with
neutral sticks and says why (:meth:`AssistMode.problem` is asked every control step).

The mode registry :data:`MODES` is the one list of the autopilot's modes (``sim.control.autopilot``
engages them by name); ArduSub's flight modes map onto them in ``sim.control.pilot_modes``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.core.errors import InputError
from sim.core.states import IPSI, IU, IX, IY, IZ
from sim.model.estimation import Estimate, Quality
from sim.model.onedof import TRANSLATIONAL, OneDofModel, equilibrium_velocity

# the largest σ a loop accepts (beyond it the loop would act on noise or a guess)
SPEED_SIGMA_MAX_M_S = 0.1
POSITION_SIGMA_MAX_M = 0.3
DEPTH_SIGMA_MAX_M = 0.05
HEADING_SIGMA_MAX_RAD = math.radians(5.0)


@dataclass(frozen=True)
class AssistMode:
    """One assisted mode: its name (the autopilot's), its label and what it needs."""

    name: str
    label: str
    requires_attitude: bool = True
    requires_depth: bool = False
    requires_speed: bool = False
    requires_position: bool = False

    def problem(self, estimate: Estimate, label: str | None = None,
                board: str = "this board") -> str | None:
        """Why this mode cannot run on ``estimate`` (None: it can)."""
        label = label or self.label
        if self.requires_attitude and not (estimate.fresh("attitude")
                                           and estimate.sigma[IPSI] <= HEADING_SIGMA_MAX_RAD):
            return f"{label} needs attitude: " + _why(estimate, "attitude", "IMU", board)
        if self.requires_depth and not (estimate.fresh("depth")
                                        and estimate.sigma[IZ] <= DEPTH_SIGMA_MAX_M):
            return f"{label} needs depth: " + _why(estimate, "depth", "depth sensor", board)
        if self.requires_speed and not (estimate.quality[IU] != Quality.UNKNOWN
                                        and estimate.sigma[IU] <= SPEED_SIGMA_MAX_M_S):
            return (f"{label} needs a speed estimate: {board} " +
                    ("measures no attitude to run the model on" if not estimate.fresh("attitude")
                     else f"gives σ {estimate.sigma[IU]:.2f} m/s (> {SPEED_SIGMA_MAX_M_S:g})"))
        if self.requires_position:
            sigma = max(estimate.sigma[IX], estimate.sigma[IY])
            if not estimate.fresh("position"):
                return f"{label} needs a position: " + _why(estimate, "position",
                                                             "position source", board)
            if sigma > POSITION_SIGMA_MAX_M:
                return f"{label} needs a position: σ {sigma:.2f} m (> {POSITION_SIGMA_MAX_M:g})"
        return None


def _why(estimate: Estimate, source: str, what: str, board: str) -> str:
    age = estimate.ages_s.get(source)
    return (f"{board} measures none (no {what})" if age is None
            else f"the {what} is silent ({age:.1f} s)")


MODES: dict[str, AssistMode] = {m.name: m for m in (
    AssistMode("stabilize", "STABILIZE", requires_speed=True),
    AssistMode("heading_hold", "heading hold", requires_depth=True, requires_speed=True),
    AssistMode("depth_hold", "depth hold", requires_depth=True, requires_speed=True),
    AssistMode("speed_hold", "speed hold", requires_depth=True, requires_speed=True),
    AssistMode("auto_brake", "auto-brake", requires_depth=True, requires_speed=True),
    AssistMode("station_keep", "station keeping", requires_depth=True, requires_speed=True,
               requires_position=True),
    AssistMode("waypoints", "waypoints", requires_depth=True, requires_speed=True,
               requires_position=True),
)}


def mode_problem(name: str, estimate: Estimate, label: str | None = None,
                 board: str = "this board") -> str | None:
    """:meth:`AssistMode.problem` of the mode called ``name``."""
    return MODES[name].problem(estimate, label, board)


@dataclass(frozen=True)
class OpenLoopBrake:
    """SPACE without a speed estimate: the reversed wave at the brake limit for the min-time
    duration predicted from the last command's steady speed (Chapter 3's 1-DOF model), then
    flat fins.  Too long if the vehicle had not reached that speed (it backs a little), never
    unbounded."""

    freq_hz: float
    amplitude_deg: float
    duration_s: float
    from_speed_m_s: float

    @classmethod
    def plan(cls, predictor, mean_freq_hz: float, amplitude_deg: float, params,
             chart) -> OpenLoopBrake:
        """``predictor``: the autopilot's :class:`sim.control.autopilot.BrakePredictor`; the last
        command's mean N and θmax give the speed it would have reached."""

        n = abs(float(mean_freq_hz))
        speed = 0.0
        if n > 0.0 and amplitude_deg > 0.0:
            try:
                model = OneDofModel.build(TRANSLATIONAL, params, chart, amplitude_deg)
                speed = max(equilibrium_velocity(model, n), 0.0)
            except InputError:  # no equilibrium on this chart: the table's top speed
                speed = float(predictor.speeds[-1])
        duration = predictor.time(speed) if speed > 0 else 0.0
        # reverse what the fins were doing: a vehicle swimming backwards brakes forwards
        freq = -math.copysign(predictor.limit_hz, mean_freq_hz) if n else 0.0
        return cls(freq, predictor.amplitude_deg, float(duration), float(speed))
