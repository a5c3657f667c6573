"""The 1-DOF quasi-steady model of Chapter 3 and its braking strategies (Eqs. 3.3-3.9, 3.12).

Translational (Eqs. 3.3-3.5)::

    dx/dt = u,   (M + Mx) du/dt = f_xp,r + f_xp,l − Cx u|u|

Rotational about z (Eqs. 3.6-3.8, lever l0 = bB/2 + fB as in Eqs. 4.18/4.21)::

    dψ/dt = r,   (Izz + Jzz) dr/dt = (f_xp,r − f_xp,l) l0 − Cψ r|r|

with the fin thrust from a chart at the fins' local advance u ± l0 r (Eq. 3.9; right fin +).
The braking tests built on it are :mod:`sim.runs.braking`; the autopilot's brake predictor
and the open-loop brake mode use the model and the strategies here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim.core.errors import InputError, NoEquilibriumError
from sim.model.charts import FinChart
from sim.model.params import VehicleParams

TRANSLATIONAL = "translational"


ROTATIONAL = "rotational"


MOTIONS = (TRANSLATIONAL, ROTATIONAL)


@dataclass(frozen=True)
class OneDofModel:
    """Constants of one 1-DOF model, taken from a parameter set and a chart (pure data)."""

    motion: str
    chart: FinChart
    inertia: float  # M + Mx [kg] or Izz + Jzz [kg·m²]
    drag: float  # Cx [kg/m] or Cψ [kg·m²]
    lever_m: float  # l0 = bB/2 + fB
    density_kg_m3: float
    fin_length_m: float
    amplitude_deg: float

    @classmethod
    def build(cls, motion: str, params: VehicleParams, chart: FinChart,
              amplitude_deg: float) -> OneDofModel:
        if motion not in MOTIONS:
            raise InputError(f"unknown motion {motion!r} (known: {', '.join(MOTIONS)})")
        if motion == TRANSLATIONAL:
            inertia, drag = params.surge_inertia_kg, params.drag_x_kg_m
        else:
            inertia, drag = params.yaw_inertia_kg_m2, params.yaw_damping_kg_m2
        return cls(motion, chart, inertia, drag, params.fin_lever_arm_m, params.density_kg_m3,
                   params.fin_length_m, amplitude_deg)

    def fin_thrusts(self, velocity: float, n_right: float, n_left: float) -> tuple[float, float]:
        """(f_xp,r, f_xp,l) at surge speed u (translational) or yaw rate r (rotational)."""
        if self.motion == TRANSLATIONAL:
            u_right = u_left = velocity
        else:  # turning in place: u = 0, the fins advance at ±l0 r (Eq. 3.9)
            u_right, u_left = self.lever_m * velocity, -self.lever_m * velocity
        thrust = self.chart.thrust
        return (thrust(u_right, n_right, self.amplitude_deg, self.density_kg_m3, self.fin_length_m),
                thrust(u_left, n_left, self.amplitude_deg, self.density_kg_m3, self.fin_length_m))

    def acceleration(self, velocity: float, n_right: float, n_left: float) -> float:
        """du/dt (Eq. 3.4-3.5) or dr/dt (Eq. 3.7-3.8).  Pure."""
        f_right, f_left = self.fin_thrusts(velocity, n_right, n_left)
        if self.motion == TRANSLATIONAL:
            force = f_right + f_left
        else:
            force = (f_right - f_left) * self.lever_m
        return (force - self.drag * velocity * abs(velocity)) / self.inertia

    def advance_coefficients(self, history: History) -> np.ndarray:
        """J = u_local / (N fL) of the right fin at every step with a moving fin (Eq. 3.9;
        turning in place the left fin's is the same)."""
        n = history.freq_right
        moving = n != 0.0
        u = history.velocity[moving] * (1.0 if self.motion == TRANSLATIONAL else self.lever_m)
        return u / (n[moving] * self.fin_length_m)

    def wave(self, n: float) -> tuple[float, float]:
        """(N_r, N_l) for a signed frequency: both fins, or opposite waves to turn in place."""
        return (n, n) if self.motion == TRANSLATIONAL else (n, -n)


def rk4_step(model: OneDofModel, position: float, velocity: float, n_right: float,
             n_left: float, dt: float) -> tuple[float, float]:
    """One classical RK4 step of (position, velocity) with the command held constant."""
    a = model.acceleration
    k1v = a(velocity, n_right, n_left)
    k2v = a(velocity + 0.5 * dt * k1v, n_right, n_left)
    k3v = a(velocity + 0.5 * dt * k2v, n_right, n_left)
    k4v = a(velocity + dt * k3v, n_right, n_left)
    k1x, k2x, k3x, k4x = (velocity, velocity + 0.5 * dt * k1v, velocity + 0.5 * dt * k2v,
                          velocity + dt * k3v)
    return (position + dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x),
            velocity + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v))


def equilibrium_velocity(model: OneDofModel, n: float) -> float:
    """The steady speed (or yaw rate) at a signed frequency, or NoEquilibriumError.

    Looks for the first sign change of the net acceleration on a geometric grid up to a
    speed no fin could reach (100 m/s or 100 rad/s), then polishes it with brentq."""
    from scipy.optimize import brentq

    n_right, n_left = model.wave(n)
    direction = 1.0 if n > 0 else -1.0
    grid = direction * np.geomspace(1e-6, 100.0, 400)
    acc = np.array([model.acceleration(v, n_right, n_left) for v in grid])
    change = np.nonzero(np.sign(acc[:-1]) != np.sign(acc[1:]))[0]
    if len(change) == 0:
        quantity = "speed" if model.motion == TRANSLATIONAL else "yaw rate"
        where = (f"chart {model.chart.name} ({model.chart.source}) has no equilibrium "
                 f"{quantity} at {n:g} Hz, {model.amplitude_deg:g}°")
        if acc[0] * direction <= 0.0:
            raise NoEquilibriumError(f"{where}: the fins give no thrust there, so the vehicle "
                                     "never moves (a larger amplitude or frequency?)")
        hint = "" if model.chart.name == "ch4" else " (chart ch4 balances it)"
        raise NoEquilibriumError(
            f"{where}: the fin thrust exceeds the drag at every {quantity}, so the vehicle "
            f"would accelerate without bound{hint}")
    i = change[0]
    return brentq(lambda v: model.acceleration(v, n_right, n_left), grid[i], grid[i + 1],
                  xtol=1e-14, rtol=1e-14)


@dataclass(frozen=True)
class Strategy:
    """A braking strategy: the signed frequency to apply given the state, and its stop rule."""

    name: str
    description: str
    uses_brake_freq: bool
    choose: Callable[[OneDofModel, float, float], float]  # (model, velocity, limit) -> N
    stops_at_rest: bool = True  # False: "stopped" is a fraction of the steady speed (coast)

    def frequency(self, model: OneDofModel, velocity: float, limit_hz: float) -> float:
        return self.choose(model, velocity, limit_hz)


def _reverse(model: OneDofModel, velocity: float, limit_hz: float) -> float:
    return -math.copysign(limit_hz, velocity)


def _coast(model: OneDofModel, velocity: float, limit_hz: float) -> float:
    return 0.0


_CANDIDATES = np.linspace(-1.0, 1.0, 81)


def _min_time(model: OneDofModel, velocity: float, limit_hz: float) -> float:
    """The admissible frequency with the largest deceleration at this velocity."""
    from scipy.optimize import minimize_scalar

    sign = math.copysign(1.0, velocity)

    def braking_acc(n: float) -> float:  # larger is better: deceleration along the motion
        return -sign * model.acceleration(velocity, *model.wave(n))

    candidates = _CANDIDATES * limit_hz
    values = [braking_acc(n) for n in candidates]
    best = int(np.argmax(values))
    lo = candidates[max(best - 1, 0)]
    hi = candidates[min(best + 1, len(candidates) - 1)]
    if hi > lo:
        refined = minimize_scalar(lambda n: -braking_acc(n), bounds=(lo, hi), method="bounded",
                                  options={"xatol": 1e-9 * max(limit_hz, 1e-12)})
        if -refined.fun > values[best]:
            return float(refined.x)
    return float(candidates[best])


STRATEGIES: dict[str, Strategy] = {
    "reverse": Strategy("reverse", "reversed wave at the brake frequency (thesis §3.4)", True,
                        _reverse),
    "coast": Strategy("coast", "flat fins, N = 0; 'stopped' at a fraction of the steady speed",
                      False, _coast, stops_at_rest=False),
    "min-time": Strategy("min-time", "hardest deceleration with |N| ≤ brake frequency", True,
                         _min_time),
}


def strategy_names() -> list[str]:
    return list(STRATEGIES)


@dataclass
class History:
    """A time series: time [s], position [m or rad], velocity [m/s or rad/s], N_r [Hz]."""

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    freq_right: np.ndarray
