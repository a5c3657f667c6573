"""Assisted control of Model-4: hold loops, auto-brake, station keeping, waypoint following.

One :class:`Autopilot` holds every axis at once, the way ArduSub's modes do: each mode
names which set-points it takes, the other axes are held where they were when it engaged.

* heading (N), depth (Z), surge speed (X), roll and pitch (K, M; attitude stabilisation with
  BG at its stiffest) — PID loops on a reference trajectory with the model's feed-forward;
* station keeping: x, y in the earth frame (PID, the integral takes up the current) and ψ;
* auto-brake: the thesis's reversed wave chosen by the min-time strategy (``sim.runs.braking``),
  started where its predicted stopping distance meets the commanded point, then holding it;
* waypoints: line-of-sight guidance (``sim.control.guidance``) feeding the heading loop.

Every loop's output is a force or moment; :class:`sim.control.allocation.FinAllocator` turns the
wrench into a fin command.  The demand is the actuators' share (on top of the flat-fin
hydrodynamics), so each axis's plant is the flat-fin vehicle:

    m_i ẍ_i + d_i ẋ_i = τ_i,

with m_i the mass or inertia with its added part (Table 4.1) and d_i the slope of the flat-fin
model's damping at the operating point (:func:`linearise`, finite differences of the model's
own derivative).  Each loop is placed at

    m s³ + (d + K_d) s² + K_p s + K_i = m (s² + 2ζω s + ω²)(s + ω_i),   ω_i = κ ω

so K_d = m(2ζω + ω_i) − d, K_p = m(ω² + 2ζω ω_i), K_i = m ω² ω_i; ω, ζ and κ come from the
parameter set's ``[control]`` table (:class:`sim.model.params.ControlGains`).  The references are
rate- and acceleration-limited (no overshoot of the reference itself), and the feed-forward
m·a_ref + (the model's flat-fin force at the reference velocity) leaves the PID only the error.
The integrators stop while their axis is saturated (anti-windup).

A controller sees the vehicle's own state only, never the water's velocity: in a current the
station-keeping integral is the current's drag, and from it the loop estimates the water
speed it hands to the allocator (the fin charts depend on the speed through the water).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from sim.control.allocation import AllocationLimits, FinAllocator, actuator_wrench, within
from sim.control.guidance import SHARP_TURN_RAD, LineOfSight, corner_speed
from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError
from sim.model import sixdof
from sim.model.charts import load_chart
from sim.model.onedof import STRATEGIES, TRANSLATIONAL, OneDofModel, rk4_step
from sim.model.params import ControlGains, VehicleParams, load_preset

AXIS_SURGE, AXIS_SWAY, AXIS_HEAVE, AXIS_ROLL, AXIS_PITCH, AXIS_YAW = range(6)

WEATHERVANE_MIN_N = 0.01  # station keeping turns into the current once its drag is this
CENTRIPETAL_BUDGET_N = 1.0  # waypoint turns: (M + Mx)·u·r the fins are asked for at most
MAX_CURRENT_M_S = 0.15  # station keeping's integral is clamped to this current's drag
SCHEDULE_STEP_M_S = 0.02  # the loops are placed again when the speed moves this far
CORNER_DECEL_M_S2 = 0.02  # waypoints: the position hold at a corner starts this far ahead
CORNER_STOP_M_S = 0.005  # ... and the turn in place when the speed is below this
CORNER_ALIGNED_RAD = math.radians(2.0)  # ... and the next leg when the heading is this close

MODES = ("heading_hold", "depth_hold", "speed_hold", "station_keep", "auto_brake", "waypoints",
         "stabilize")


def wrap_angle(a: float) -> float:
    """An angle in (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


def depth_rate(state) -> float:
    """The depth's rate of change (m/s, + down): −ż of Eq. 4.2 (z up) from u, v, w, φ, θ."""
    u, v, w = float(state[sixdof.IU]), float(state[sixdof.IV]), float(state[sixdof.IW])
    phi, theta = float(state[sixdof.IPHI]), float(state[sixdof.ITHETA])
    return -(-u * math.sin(theta) + v * math.sin(phi) * math.cos(theta)
             + w * math.cos(phi) * math.cos(theta))


# --- plant and gains -------------------------------------------------------------------------
@dataclass(frozen=True)
class AxisPlant:
    """One axis of the flat-fin model about an operating point: m ẍ + d ẋ (+ k x) = τ."""

    inertia: float  # kg or kg·m²
    damping: float  # N/(m/s) or N·m/(rad/s)
    stiffness: float = 0.0  # N·m/rad (BG restoring, roll and pitch)


def linearise(p: np.ndarray, bg_m: float, speed_m_s: float = 0.0) -> list[AxisPlant]:
    """The six axes' plants from the model: the flat-fin derivative's slopes at straight,
    level motion at ``speed_m_s`` (central differences of the compiled kernel)."""
    masses = [p[sixdof.P_MASS_X], p[sixdof.P_MASS_Y], p[sixdof.P_MASS_Z],
              p[sixdof.P_INERTIA_X], p[sixdof.P_INERTIA_Y], p[sixdof.P_INERTIA_Z]]
    command = np.zeros(sixdof.N_COMMAND)
    command[sixdof.C_BG] = bg_m
    base = np.zeros(sixdof.N_STATE)
    base[sixdof.IU] = speed_m_s
    plants = []
    for axis in range(6):
        index = sixdof.IU + axis
        h = 1e-7  # small: the quadratic drags give h·C of error at 0 (|x| is not smooth)
        plus, minus = base.copy(), base.copy()
        plus[index] += h
        minus[index] -= h
        slope = (sixdof.derivative(plus, command, p)[index]
                 - sixdof.derivative(minus, command, p)[index]) / (2 * h)
        stiffness = 0.0
        if axis in (AXIS_ROLL, AXIS_PITCH):
            angle = sixdof.IPHI if axis == AXIS_ROLL else sixdof.ITHETA
            plus, minus = base.copy(), base.copy()
            plus[angle] += 1e-4
            minus[angle] -= 1e-4
            stiffness = -masses[axis] * (sixdof.derivative(plus, command, p)[index]
                                         - sixdof.derivative(minus, command, p)[index]) / 2e-4
        plants.append(AxisPlant(float(masses[axis]), float(max(-masses[axis] * slope, 0.0)),
                                float(max(stiffness, 0.0))))
    return plants


@dataclass
class PID:
    """K_p e + K_i ∫e + K_d ė with conditional integration (anti-windup)."""

    kp: float
    ki: float
    kd: float
    integral: float = 0.0

    @classmethod
    def placed(cls, plant: AxisPlant, bandwidth: float, damping: float,
               integral_ratio: float) -> PID:
        """Pole placement on m s² + d s + k (see the module docstring)."""
        m, d, k = plant.inertia, plant.damping, plant.stiffness
        wi = integral_ratio * bandwidth
        kd = max(m * (2 * damping * bandwidth + wi) - d, 0.0)
        kp = max(m * (bandwidth ** 2 + 2 * damping * bandwidth * wi) - k, 0.0)
        ki = m * bandwidth ** 2 * wi
        return cls(kp, ki, kd)

    @classmethod
    def placed_rate(cls, plant: AxisPlant, bandwidth: float, damping: float) -> PID:
        """PI on a rate (m v̇ + d v = τ): m s² + (d + K_p) s + K_i = m (s² + 2ζω s + ω²)."""
        m, d = plant.inertia, plant.damping
        return cls(max(2 * damping * bandwidth * m - d, 0.0), m * bandwidth ** 2, 0.0)

    def output(self, error: float, error_rate: float, dt: float, hold: bool = False,
               integral_limit: float = math.inf) -> float:
        """``hold``: do not integrate (the axis is saturated); ``integral_limit``: clamp the
        integral's share of the output to ± that (N or N·m) instead."""
        if not hold:
            self.integral += error * dt
            if self.ki > 0 and math.isfinite(integral_limit):
                bound = integral_limit / self.ki
                self.integral = max(-bound, min(bound, self.integral))
        return self.kp * error + self.ki * self.integral + self.kd * error_rate

    def to_dict(self) -> dict:
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd}


# --- reference generators --------------------------------------------------------------------
@dataclass
class Reference:
    """A rate- and acceleration-limited path from the present value to a target: the
    velocity it asks for never exceeds what it can brake from before the target
    (v ≤ √(2 a_max |e|)), so the reference does not overshoot."""

    value: float
    rate_max: float
    accel_max: float
    bandwidth: float
    velocity: float = 0.0
    acceleration: float = 0.0
    angular: bool = False

    def step(self, target: float, dt: float) -> None:
        error = wrap_angle(target - self.value) if self.angular else target - self.value
        wanted = math.copysign(min(self.rate_max, math.sqrt(2 * self.accel_max * abs(error)),
                                   self.bandwidth * abs(error)), error)
        change = max(-self.accel_max * dt, min(self.accel_max * dt, wanted - self.velocity))
        self.acceleration = change / dt
        self.velocity += change
        self.value += self.velocity * dt
        if self.angular:
            self.value = wrap_angle(self.value)


# --- the autopilot ---------------------------------------------------------------------------
@dataclass
class Setpoints:
    """What the active mode holds; None: hold the value found when the mode engaged."""

    heading_rad: float | None = None
    depth_m: float | None = None
    speed_m_s: float | None = None
    position_xy: tuple[float, float] | None = None
    stop_at_m: float | None = None
    waypoints: list[tuple[float, float, float]] | None = None
    weathervane: bool = False  # station keeping: turn the heading into the current


@dataclass
class BrakeReport:
    """What an auto-brake did: where and when it braked and stopped, what was predicted."""

    target_xy: tuple[float, float]
    start_time_s: float | None = None
    start_speed_m_s: float | None = None
    predicted_time_s: float | None = None
    predicted_distance_m: float | None = None
    stop_time_s: float | None = None
    stop_xy: tuple[float, float] | None = None
    too_close: bool = False

    @property
    def brake_duration_s(self) -> float | None:
        if self.stop_time_s is None or self.start_time_s is None:
            return None
        return self.stop_time_s - self.start_time_s

    @property
    def stop_error_m(self) -> float | None:
        if self.stop_xy is None:
            return None
        return math.hypot(self.stop_xy[0] - self.target_xy[0], self.stop_xy[1] - self.target_xy[1])


class BrakePredictor:
    """The min-time strategy's stopping distance and time from a speed (1-DOF model of
    Chapter 3, ``sim.runs.braking``), tabulated once over speeds and interpolated."""

    def __init__(self, params: VehicleParams, chart, limit_hz: float, amplitude_deg: float,
                 dt: float = 0.001, top_speed_m_s: float = 0.6):
        self.model = OneDofModel.build(TRANSLATIONAL, params, chart, amplitude_deg)
        self.strategy = STRATEGIES["min-time"]
        self.limit_hz = limit_hz
        self.amplitude_deg = amplitude_deg
        speeds = np.linspace(0.0, top_speed_m_s, 121)
        # the strategy's choice at each tabulated speed (it maximises the deceleration
        # numerically, sim.runs.braking._min_time), interpolated in between
        self.speeds = speeds
        self.freqs = np.array([self.strategy.frequency(self.model, float(v), limit_hz)
                               if v > 0 else -limit_hz for v in speeds])
        distances, times = [0.0], [0.0]
        for v in speeds[1:]:
            d, t = self._simulate(float(v), dt)
            distances.append(d)
            times.append(t)
        self.distances = np.array(distances)
        self.times = np.array(times)

    def _simulate(self, v0: float, dt: float) -> tuple[float, float]:
        x, v, t = 0.0, v0, 0.0
        while v > 0.0 and t < 60.0:
            n = self.frequency(v)
            x_new, v_new = rk4_step(self.model, x, v, n, n, dt)
            if v_new <= 0.0:  # the stop inside this step, linearly
                share = v / (v - v_new)
                return x + (x_new - x) * share, t + dt * share
            x, v, t = x_new, v_new, t + dt
        return x, t

    def frequency(self, speed: float) -> float:
        return float(np.interp(speed, self.speeds, self.freqs))

    def distance(self, speed: float) -> float:
        return float(np.interp(speed, self.speeds, self.distances))

    def time(self, speed: float) -> float:
        return float(np.interp(speed, self.speeds, self.times))


class Autopilot:
    """The assisted-control loops over one vehicle model.

    >>> pilot = Autopilot()
    >>> pilot.engage("heading_hold", state, heading_rad=math.pi / 2, speed_m_s=0.2)
    >>> command = pilot.update(t, state)          # every simulation step

    ``update`` recomputes the command every ``control_period_s`` (and the auto-brake's
    trigger every call) and otherwise returns the last one."""

    def __init__(self, params: VehicleParams | None = None, chart="ch4",
                 gains: ControlGains | None = None, param_vector: np.ndarray | None = None,
                 limits: AllocationLimits | None = None):
        self.params = load_preset() if params is None else params
        self.chart = load_chart(chart) if isinstance(chart, str) else chart
        self.gains = gains or ControlGains()
        # the controller's own model: nominal numbers, never the simulator's water
        self.p = (sixdof.pack_params(self.params, self.chart) if param_vector is None
                  else np.array(param_vector, dtype=float))
        self.p[sixdof.P_CURRENT_ON:] = 0.0
        self.bg_m = float(self.params.bg_m)
        if limits is None:
            # a ray moves at up to |θc'| + |θmax'| + 2π|N|θmax: the wave keeps to the servo
            # rate less what the output's slews may add (:meth:`_slew`)
            env = AllocationLimits.from_params(self.params)
            g = self.gains
            limits = dataclasses.replace(env, servo_rate_deg_s=max(
                env.servo_rate_deg_s - g.fin_amplitude_slew_deg_s - g.fin_center_slew_deg_s,
                0.5 * env.servo_rate_deg_s))
        self.allocator = FinAllocator(self.p, limits, bg_m=self.bg_m)
        self._brake_predictor: BrakePredictor | None = None
        self.mode: str | None = None
        self.setpoints = Setpoints()
        self.command = FinCommand()
        self.last_allocation = None
        self.brake: BrakeReport | None = None
        self.manual_heave_n: float | None = None  # STABILIZE: the pilot's heave, no depth loop
        self._slewing = False  # True once self.command is what the fins were last sent
        self._next_update = -math.inf
        self._last_time: float | None = None

    # --- gains -------------------------------------------------------------------------------
    def design(self, speed_m_s: float) -> dict[str, PID]:
        """The loops' PIDs placed on the model linearised at ``speed_m_s``."""
        g = self.gains
        plants = linearise(self.p, self.bg_m, speed_m_s)
        ratio = g.integral_ratio
        return {
            "surge": PID.placed_rate(plants[AXIS_SURGE], g.speed_bandwidth_rad_s, 1.0),
            "heading": PID.placed(plants[AXIS_YAW], g.heading_bandwidth_rad_s, g.heading_damping,
                                  ratio),
            "depth": PID.placed(plants[AXIS_HEAVE], g.depth_bandwidth_rad_s, g.depth_damping,
                                ratio),
            "roll": PID.placed(plants[AXIS_ROLL], g.attitude_bandwidth_rad_s, g.attitude_damping,
                               ratio),
            "pitch": PID.placed(plants[AXIS_PITCH], g.attitude_bandwidth_rad_s,
                                g.attitude_damping, ratio),
            "x": PID.placed(AxisPlant(plants[AXIS_SURGE].inertia, 0.0), g.position_bandwidth_rad_s,
                            g.position_damping, ratio),
            "y": PID.placed(AxisPlant(plants[AXIS_SWAY].inertia, 0.0), g.position_bandwidth_rad_s,
                            g.position_damping, ratio),
            "_plants": plants,
            "_speed": float(speed_m_s),
        }

    def gain_table(self, speed_m_s: float) -> dict:
        """The placed gains and the plants they came from (for docs and ``--format json``)."""
        design = self.design(speed_m_s)
        plants = design.pop("_plants")
        design.pop("_speed")
        return {"speed_m_s": speed_m_s,
                "plants": [{"axis": axis, "inertia": pl.inertia, "damping": pl.damping,
                            "stiffness": pl.stiffness}
                           for axis, pl in zip(("surge", "sway", "heave", "roll", "pitch", "yaw"),
                                               plants, strict=True)],
                "loops": {name: pid.to_dict() for name, pid in design.items()}}

    @property
    def brake_predictor(self) -> BrakePredictor:
        if self._brake_predictor is None:
            self._brake_predictor = BrakePredictor(self.params, self.chart,
                                                   self.gains.brake_freq_hz,
                                                   self.gains.brake_amplitude_deg)
        return self._brake_predictor

    def warm_up(self) -> Autopilot:
        """Compile and tabulate what the first engage and auto-brake would (about 1.8 s), so a
        real-time session does not stall its physics when the operator first asks for them;
        leaves the autopilot disengaged."""
        _ = self.brake_predictor
        state = np.zeros(sixdof.N_STATE)
        state[sixdof.IU] = 0.2
        self.engage("heading_hold", state, 0.0, speed_m_s=0.2)
        self.update(0.0, state)
        self.mode = None
        return self

    # --- the set-points' interface (what a pilot's keys and sticks may change) -------------
    def disengage(self) -> None:
        """Manual: the autopilot sets no fin (its last command is kept only as a record)."""
        self.mode = None
        self.manual_heave_n = None

    def turn_heading(self, delta_rad: float) -> None:
        """Move the held heading by ``delta_rad`` (+ left: ψ grows, z up)."""
        self.heading_target = wrap_angle(self.heading_target + delta_rad)

    def set_speed(self, speed_m_s: float, lo: float = -math.inf, hi: float = math.inf,
                  cruise: bool = True) -> None:
        """Hold ``speed_m_s`` (clamped to [lo, hi]); ``cruise``: the waypoints' cruise speed
        follows it (a pilot's stick), else only the speed loop's set-point moves (a key's
        nudge while heading hold runs)."""
        self.speed_target = min(max(float(speed_m_s), lo), hi)
        if cruise:
            self.cruise_speed = self.speed_target

    def change_depth(self, delta_m: float, lo: float = 0.0) -> None:
        """Move the held depth by ``delta_m`` (+ deeper), never above ``lo``."""
        self.depth_target = max(self.depth_target + delta_m, lo)

    def move_point(self, ahead_m: float, left_m: float, heading_rad: float) -> None:
        """Move the held point (station keeping) along the body's axes at ``heading_rad``."""
        x, y = self.position_target
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        self.position_target = (x + ahead_m * c - left_m * s, y + ahead_m * s + left_m * c)

    def heave_by_hand(self, force_n: float | None, depth_m: float | None = None) -> None:
        """STABILIZE: the pilot's heave force instead of the depth loop (None: the loop);
        ``depth_m``: the depth the loop would take over at (where the vehicle is)."""
        self.manual_heave_n = force_n
        if depth_m is not None:
            self.depth_target = depth_m

    # --- modes -------------------------------------------------------------------------------
    def engage(self, mode: str, state, time_s: float = 0.0, **setpoints) -> None:
        """Switch to ``mode`` at ``state``; set-points not given hold what the state has."""

        if mode not in MODES:
            raise InputError(f"unknown control mode {mode!r} (known: {', '.join(MODES)})")
        state = np.asarray(state, dtype=float)
        # from one assisted mode to another the fins go on from the running command (slewed);
        # from disengaged the autopilot does not know what the fins do, so its first command
        # is sent as it is
        self._slewing = self._slewing and self.mode is not None
        self.mode = mode
        sp = Setpoints(**setpoints)
        psi = float(state[sixdof.IPSI])
        here = (float(state[sixdof.IX]), float(state[sixdof.IY]))
        self.heading_target = psi if sp.heading_rad is None else sp.heading_rad
        self.depth_target = -float(state[sixdof.IZ]) if sp.depth_m is None else sp.depth_m
        cruise = float(state[sixdof.IU])
        self.speed_target = cruise if sp.speed_m_s is None else sp.speed_m_s
        self.position_target = here if sp.position_xy is None else sp.position_xy
        self.cruise_speed = self.speed_target
        self.setpoints = sp
        operating_speed = 0.0 if mode == "station_keep" else max(self.speed_target, cruise, 0.0)
        self.pid = self.design(operating_speed)
        g = self.gains
        # the heading reference, like the depth's below, starts still at the heading of
        # engagement: started with the yaw rate r it coasted r²/(2·accel_max) past (19° from
        # 15°/s) before it turned back, and the vehicle with it
        self.heading_ref = Reference(psi, math.radians(g.heading_rate_max_deg_s),
                                     math.radians(g.heading_accel_max_deg_s2),
                                     g.heading_bandwidth_rad_s, 0.0, angular=True)
        # the reference starts at rest at the depth of engagement: "hold here", as the
        # operator means it.  It used to start with the body heave speed −w, which on the way
        # down nose-up is not the depth rate (ż of Eq. 4.2 adds −u sin θ: 0.048 against
        # 0.008 m/s in issue 23's dive), and the reference then coasted on down for
        # w²/(2 a_max) = 0.57 m before it turned -- the vehicle followed it.  Even the true
        # rate would carry it v²/(2 a_max) past (10 cm at 0.02 m/s); stopping is the loop's
        # work, at the fins' heave rather than the reference's gentle a_max.
        self.depth_ref = Reference(-float(state[sixdof.IZ]), g.depth_rate_max_m_s,
                                   g.depth_accel_max_m_s2, g.depth_bandwidth_rad_s, 0.0)
        self.speed_ref = Reference(cruise, math.inf, g.speed_accel_max_m_s2,
                                   g.speed_bandwidth_rad_s)
        self.station = mode == "station_keep"
        self.weathervane = bool(sp.weathervane)
        self.brake = None
        self.guidance = None
        self._corner = None
        if mode == "auto_brake":
            distance = 0.0 if sp.stop_at_m is None else float(sp.stop_at_m)
            target = (here[0] + distance * math.cos(psi), here[1] + distance * math.sin(psi))
            self.brake = BrakeReport(target)
            self.position_target = target
            self._brake_phase = "approach"
            self.brake_heading = psi
        if mode == "waypoints":

            if not sp.waypoints:
                raise InputError("waypoints mode needs at least one waypoint [x, y, z]")
            self.guidance = LineOfSight([tuple(w) for w in sp.waypoints], here,
                                        g.los_lookahead_m, g.waypoint_acceptance_m)
        self._next_update = -math.inf
        self._last_time = time_s

    # --- the loop ------------------------------------------------------------------------------
    def update(self, time_s: float, state) -> FinCommand:
        """The command for ``state`` at ``time_s`` (call every simulation step)."""
        if self.mode is None:
            return self.command
        state = np.asarray(state, dtype=float)
        if self.brake is not None and self._brake_phase != "hold":
            braking = self._auto_brake(time_s, state)
            if braking is not None:
                self.command = braking
                return braking
        if time_s + 1e-12 < self._next_update:
            return self.command
        dt = self.gains.control_period_s
        self._next_update = time_s + dt
        self.command = self._control(state, dt)
        return self.command

    def _auto_brake(self, time_s: float, state) -> FinCommand | None:
        report = self.brake
        u = float(state[sixdof.IU])
        predictor = self.brake_predictor
        if self._brake_phase == "approach":
            heading = (math.cos(self.brake_heading), math.sin(self.brake_heading))
            ahead = ((report.target_xy[0] - state[sixdof.IX]) * heading[0]
                     + (report.target_xy[1] - state[sixdof.IY]) * heading[1])
            stopping = predictor.distance(max(u, 0.0))
            if u <= 0.0 or ahead <= stopping:
                self._brake_phase = "brake"
                report.start_time_s = time_s
                report.start_speed_m_s = u
                report.predicted_time_s = predictor.time(max(u, 0.0))
                report.predicted_distance_m = stopping
                report.too_close = u > 0.0 and ahead < stopping - u * self.gains.control_period_s
                # the stop is interpolated from this step on; a brake that starts at u <= 0
                # (at rest, backing, a board whose state is unknown and so zero) is already
                # stopped here and goes straight to the hold (it used to find no last step:
                # AttributeError, teleop's SPACE ended the session)
                self._brake_last = (time_s, u, float(state[sixdof.IX]), float(state[sixdof.IY]))
            else:
                return None  # keep swimming: the loops hold speed and heading
        if self._brake_phase == "brake":
            if not u > 0.0:  # stopped (or a speed that is no number: nothing to brake from)
                # the stop lies between the last step and this one: linearly in u
                t0, u0, x0, y0 = self._brake_last
                share = u0 / (u0 - u) if u0 > u else 1.0
                if not 0.0 <= share <= 1.0:
                    share = 1.0
                report.stop_time_s = t0 + (time_s - t0) * share
                report.stop_xy = (x0 + (float(state[sixdof.IX]) - x0) * share,
                                  y0 + (float(state[sixdof.IY]) - y0) * share)
                self._brake_phase = "hold"
                self.station = True  # then hold the commanded point
                self.heading_target = self.brake_heading
                self.pid = self.design(0.0)
                self._next_update = -math.inf
                return None
            self._brake_last = (time_s, u, float(state[sixdof.IX]), float(state[sixdof.IY]))
            n = predictor.frequency(u)
            return FinCommand.both(n, predictor.amplitude_deg, bg_m=self.bg_m)
        return None

    def _control(self, state, dt: float) -> FinCommand:
        g = self.gains
        pid = self.pid
        u, v = state[sixdof.IU], state[sixdof.IV]
        phi, theta, psi = state[sixdof.IPHI], state[sixdof.ITHETA], state[sixdof.IPSI]
        p_rate, q_rate, r_rate = state[sixdof.IP], state[sixdof.IQ], state[sixdof.IR]
        saturated = set() if self.last_allocation is None else self._saturated_axes()
        demand = np.zeros(6)
        depth_target = self.depth_target
        if self.guidance is not None:
            depth_target = self._guide(state, dt, depth_target)
            pid = self.pid
        elif not self.station:
            pid = self._schedule(max(self.speed_ref.value, 0.0))
        # heading (yaw moment)
        self.heading_ref.step(self.heading_target, dt)
        ref = self.heading_ref
        plant_yaw = pid["_plants"][AXIS_YAW]
        error = wrap_angle(ref.value - psi)
        demand[AXIS_YAW] = (plant_yaw.inertia * ref.acceleration + plant_yaw.damping * ref.velocity
                            + pid["heading"].output(error, ref.velocity - r_rate, dt,
                                                    AXIS_YAW in saturated))
        # depth (heave force, z up: depth = −Z)
        self.depth_ref.step(depth_target, dt)
        dref = self.depth_ref
        plant_z = pid["_plants"][AXIS_HEAVE]
        depth = -state[sixdof.IZ]
        rate = depth_rate(state)
        force_down = (plant_z.inertia * dref.acceleration + plant_z.damping * dref.velocity
                      + pid["depth"].output(dref.value - depth, dref.velocity - rate, dt,
                                            AXIS_HEAVE in saturated))
        demand[AXIS_HEAVE] = -force_down / max(math.cos(phi) * math.cos(theta), 0.5)
        if self.manual_heave_n is not None:
            demand[AXIS_HEAVE] = self.manual_heave_n
        # attitude: roll and pitch to level (K from the fins' θc, M from the caudal fin)
        demand[AXIS_ROLL] = pid["roll"].output(-phi, -p_rate, dt, AXIS_ROLL in saturated)
        demand[AXIS_PITCH] = pid["pitch"].output(-theta, -q_rate, dt, AXIS_PITCH in saturated)
        water = np.array([0.0, 0.0, 0.0])
        if self.station:
            x_pid, y_pid = pid["x"], pid["y"]
            ex = self.position_target[0] - state[sixdof.IX]
            ey = self.position_target[1] - state[sixdof.IY]
            c, s = math.cos(psi), math.sin(psi)
            vx = u * c - v * s  # earth-frame velocity (level)
            vy = u * s + v * c
            # the integral is the current's drag: always integrated (it must build up for
            # the water-speed estimate below even while sway saturates), clamped to the drag
            # of the strongest current the loop is meant for
            limit_x = self.p[sixdof.P_CX] * MAX_CURRENT_M_S ** 2
            limit_y = self.p[sixdof.P_CY] * MAX_CURRENT_M_S ** 2
            fx = x_pid.output(ex, -vx, dt, integral_limit=max(limit_x, limit_y))
            fy = y_pid.output(ey, -vy, dt, integral_limit=max(limit_x, limit_y))
            demand[AXIS_SURGE] = c * fx + s * fy
            demand[AXIS_SWAY] = -s * fx + c * fy
            # the integral holds the current's drag: C·u_c|u_c| per body axis, so the water's
            # velocity through which the fins work is estimated from it
            ix_f = x_pid.ki * x_pid.integral
            iy_f = y_pid.ki * y_pid.integral
            body_x = c * ix_f + s * iy_f
            body_y = -s * ix_f + c * iy_f
            if self.weathervane and math.hypot(ix_f, iy_f) > WEATHERVANE_MIN_N:
                # the integral pushes against the current's drag, i.e. upstream: face it, so
                # the fins hold the point with thrust (they cannot push sideways at rest)
                self.heading_target = math.atan2(iy_f, ix_f)
            water[0] = -math.copysign(math.sqrt(abs(body_x) / self.p[sixdof.P_CX]), body_x)
            water[1] = -math.copysign(math.sqrt(abs(body_y) / self.p[sixdof.P_CY]), body_y)
        else:
            self.speed_ref.step(self.speed_target, dt)
            sref = self.speed_ref
            plant_x = pid["_plants"][AXIS_SURGE]
            drag = self.p[sixdof.P_CX] * sref.value * abs(sref.value)  # the model's Cx u|u|
            demand[AXIS_SURGE] = (plant_x.inertia * sref.acceleration + drag
                                  + pid["surge"].output(sref.value - u, 0.0, dt,
                                                        AXIS_SURGE in saturated))
            # sway: no side-slip.  Eq. 4.8 has −(M + Mx) r u, the centripetal share of a turn,
            # which the hull (C_yuv ≈ 0) does not give, so the fins are asked for it, and the
            # sway speed is damped at the speed loop's bandwidth (given up first if the fins
            # cannot: sway is the allocator's last priority)
            plant_y = pid["_plants"][AXIS_SWAY]
            demand[AXIS_SWAY] = (self.p[sixdof.P_MASS_X] * r_rate * u
                                 - plant_y.inertia * g.speed_bandwidth_rad_s * v)
        alloc_state = np.array(state, dtype=float)
        alloc_state[sixdof.IU:sixdof.IW + 1] -= water
        allocation = self.allocator.allocate(demand, alloc_state)
        command = self._slew(allocation.command, dt)
        if command != allocation.command:
            # what the slewed command makes is what the loops get: an axis held back by the
            # slew counts as saturated, so its integral does not wind up meanwhile
            achieved = actuator_wrench(alloc_state, command, self.p)
            allocation = dataclasses.replace(
                allocation, command=command, achieved=achieved,
                saturated=not within(achieved, allocation.demand),
                notes=allocation.notes + ["slew-limited"])
        self.last_allocation = allocation
        return allocation.command

    def _slew(self, command: FinCommand, dt: float) -> FinCommand:
        """``command`` with each fin's N, θmax and θc moved from the last command sent by at
        most the ``[control]`` table's slew rates × ``dt`` (the allocator's answer can jump
        from +2 to −2 Hz and 1° to 60° between control steps: issue 23), θmax then kept within
        the envelope (servo range − |θc|, the servo rate at the slewed N)."""
        previous = self.command  # the last sent, the auto-brake's wave included
        if not self._slewing:
            self._slewing = True
            return command
        g = self.gains
        lim = self.allocator.limits
        dn = g.fin_freq_slew_hz_s * dt
        da = g.fin_amplitude_slew_deg_s * dt
        dc = g.fin_center_slew_deg_s * dt

        def toward(old, new, step):
            return old + max(-step, min(step, new - old))

        def wave(old: FinWave, new: FinWave) -> FinWave:
            n = toward(old.freq_hz, new.freq_hz, dn)
            center = toward(old.center_deg, new.center_deg, dc)
            amplitude = toward(old.amplitude_deg, new.amplitude_deg, da)
            amplitude = min(amplitude, lim.max_amplitude_deg, lim.servo_range_deg - abs(center),
                            lim.servo_rate_deg_s / (2 * math.pi * max(abs(n), 1e-9)))
            return FinWave(n, max(amplitude, 0.0), center, new.wave_number)

        return dataclasses.replace(command, right=wave(previous.right, command.right),
                                   left=wave(previous.left, command.left))

    def _schedule(self, speed: float) -> dict:
        """The loops placed again on the plant at ``speed`` once the speed reference has moved
        away from the design's operating point (the heave and surge damping grow with the
        speed: a loop placed at 0.3 m/s is under-damped at rest), keeping the integrals."""
        if abs(speed - self.pid["_speed"]) <= SCHEDULE_STEP_M_S:
            return self.pid
        fresh = self.design(speed)
        for name, old in self.pid.items():
            if isinstance(old, PID):
                fresh[name].integral = old.integral
        self.pid = fresh
        return fresh

    def _guide(self, state, dt: float, depth_target: float) -> float:
        """Waypoint following: LOS on the legs; at a sharp corner stop on the waypoint
        (position hold), turn in place to the next leg, go on.  Returns the depth to hold."""

        g = self.gains
        guide = self.guidance
        u, v = float(state[sixdof.IU]), float(state[sixdof.IV])
        psi = float(state[sixdof.IPSI])
        x, y = float(state[sixdof.IX]), float(state[sixdof.IY])
        if self._corner is None:
            course, depth_wp, done = guide.update(x, y)
            if done:
                if not self.station:
                    self.station = True
                    self.position_target = guide.final_xy
                    self.pid = self.design(0.0)
                return depth_target if depth_wp is None else depth_wp
            stopping = u * u / (2 * CORNER_DECEL_M_S2)
            if guide.turn_rad > SHARP_TURN_RAD and guide.to_go_m <= stopping + 0.02:
                self._corner = "stop"
                self.station = True
                self.position_target = guide.corner_xy
                self.pid = self.design(0.0)
            else:
                # LOS gives the course; at speed the heading that makes it differs by the
                # side-slip, which the sway loop keeps small (Fossen 2011 §10.3)
                self.heading_target = course
                # a turn at speed u and rate r needs the side force (M + Mx) u r from the
                # fins (the hull gives none): the turn rate is kept to what the budget buys
                self.heading_ref.rate_max = min(
                    math.radians(g.heading_rate_max_deg_s),
                    CENTRIPETAL_BUDGET_N / (self.p[sixdof.P_MASS_X] * max(abs(u), 1e-3)))
                self.speed_target = corner_speed(self.cruise_speed, guide.to_go_m, 0.0,
                                                 wrap_angle(course - psi),
                                                 g.speed_accel_max_m_s2)
                return depth_target if depth_wp is None else depth_wp
        speed = math.hypot(u, v)
        if self._corner == "stop" and speed <= CORNER_STOP_M_S:
            self._corner = "turn"
            self.heading_target = guide.next_course_rad
            self.heading_ref.rate_max = math.radians(g.heading_rate_max_deg_s)
        if self._corner == "turn":
            error = abs(wrap_angle(self.heading_target - psi))
            if error <= CORNER_ALIGNED_RAD and abs(float(state[sixdof.IR])) < math.radians(1.0):
                guide.advance()
                self._corner = None
                self.station = False
                operating = max(self.cruise_speed, 0.0)
                self.pid = self.design(operating)
                self.speed_ref = Reference(u, math.inf, g.speed_accel_max_m_s2,
                                           g.speed_bandwidth_rad_s)
        return depth_target

    def _saturated_axes(self) -> set[int]:
        a = self.last_allocation
        if not a.saturated:
            return set()
        out = set()
        for axis in range(6):
            scale = max(abs(a.demand[axis]), 1e-6)
            if abs(a.demand[axis] - a.achieved[axis]) > 0.02 * scale + 1e-4:
                out.add(axis)
        return out
