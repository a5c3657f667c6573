"""Calibrating the coefficients the thesis does not give (C_yuv, C_zuw of Eqs. 4.14-4.18).

A *target* is a figure a maneuver of the 6-DOF model should reproduce, e.g. the 1.34 m
steady turning circle of §4.4.1 (Fig. 4.5: 1 Hz right / 0.5 Hz left, 45°, θc 0).  Chosen
coefficients of a parameter set are fitted to chosen targets by bounded least squares
(``scipy.optimize.least_squares``); the fitted set's sources say ``calibrated: ...``.

Every run starts from rest and lasts 120 s.  Diameters are read from the final state (the
steady turning diameter 2·√(u² + v²)/|r|; the circle is steady to 1e-12 by then), depth rates
as the mean dZ/dt over the second minute, ΔZ/Δt over 60-120 s (the vertical motions keep a
slow pitch drift for minutes, so a tank-length average is what the figures can show).  Both
vary smoothly with the coefficients, so finite-difference Jacobians are meaningful.  Each
result reports the largest body acceleration left at the end of the run.

Targets with a default value are thesis figures; the others need a value (``NAME=VALUE``).
``vertical_balance_m_s`` (default 0) is the criterion used for C_zuw, for which the text of
the thesis gives no number (its Figs. 4.7-4.15 are plots whose data are not in the text).
Two of its statements bound C_zuw in this model: the caudal fin "works well when the robot
is only in vertical motion" (§4.4.2) needs C_zuw large enough that running straight with the
caudal fin at +30° climbs, and Fig. 4.7 needs θc +30° on the side fins to descend, which a
large C_zuw reverses (the Munk-like moment C_zuw·u·w·bL/4 of Eq. 4.17 pitches it nose up).
``vertical_balance_m_s`` is the caudal-fin climb rate minus the side-fin descent rate at the
same 1 Hz, 45°, 30° settings: zero where both statements hold with equal margin.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim.core.errors import InputError
from sim.model import sixdof
from sim.model.charts import FinChart
from sim.model.params import SPEC_BY_NAME, VehicleParams
from sim.model.sixdof import IR, ITHETA, IU, IV, IZ
from sim.runs.runner import builtin_scenario, run_scenario

_RUN_S = 120.0  # s: every calibration run starts from rest and is this long
_RATE_FROM_S = 60.0  # s: depth rates are averaged from here to the end of the run


@dataclass(frozen=True)
class Target:
    name: str
    unit: str
    default: float | None
    description: str
    metric: Callable[[VehicleParams, FinChart, float], tuple[float, float]]
    positive: bool = False  # a diameter: only > 0 is a target at all


# What calibration may move: the hydrodynamic coefficients and the added masses, which the
# thesis estimates or leaves out.  The body's and fins' dimensions, its mass and the servo
# limits are measured properties: fitting them to a turning circle would hide a model error
# behind a wrong mass.
CALIBRATABLE_SECTIONS = ("hydro", "inertia")
NOT_CALIBRATABLE = frozenset({"density_kg_m3", "gravity_m_s2"})  # physics, not the vehicle


def _final(params: VehicleParams, chart: FinChart, dt: float, maneuver: str, **overrides):
    """Run a built-in maneuver for ``_RUN_S`` and return (final state, its derivative)."""

    scenario = builtin_scenario(maneuver, duration_s=_RUN_S, dt=dt, **overrides)
    result = run_scenario(scenario, params=params, chart=chart)
    state = result.states[-1]
    rate = sixdof.derivative(state, result.commands[-1], sixdof.pack_params(params, chart))
    return state, rate, result


def _unsteadiness(rate: np.ndarray) -> float:
    """Largest body acceleration left at the end of the run (m/s², rad/s²)."""
    return float(np.max(np.abs(rate[6:12])))


def _circle_diameter(params, chart, dt):
    state, rate, _ = _final(params, chart, dt, "circle")
    if abs(state[IR]) < 1e-9:
        return math.inf, _unsteadiness(rate)
    return 2.0 * math.hypot(state[IU], state[IV]) / abs(state[IR]), _unsteadiness(rate)


def _spiral_diameter(params, chart, dt):
    _, rate, _ = _final(params, chart, dt, "spiral")
    # the horizontal circle of the spiral: speed over the ground over the heading rate
    return 2.0 * math.hypot(rate[0], rate[1]) / abs(rate[5]), _unsteadiness(rate)


def _depth_rate(maneuver, **overrides):
    def metric(params, chart, dt):
        _, rate, result = _final(params, chart, dt, maneuver, **overrides)
        t = result.time_s
        z_from = float(np.interp(_RATE_FROM_S, t, result.states[:, IZ]))
        mean_rate = (result.states[-1, IZ] - z_from) / (t[-1] - _RATE_FROM_S)  # z up
        return float(mean_rate), _unsteadiness(rate)

    return metric


def _vertical_pitch(params, chart, dt):
    state, rate, _ = _final(params, chart, dt, "vertical")
    return math.degrees(state[ITHETA]), _unsteadiness(rate)


def _vertical_balance(params, chart, dt):
    climb, a = _depth_rate("straight", caudal_deg=30.0)(params, chart, dt)
    descent, b = _depth_rate("vertical", center_deg=30.0)(params, chart, dt)
    return climb - (-descent), max(a, b)


TARGETS: dict[str, Target] = {t.name: t for t in (
    Target("circle_diameter_m", "m", 1.34,
           "steady turning diameter, 1 Hz right / 0.5 Hz left, 45°, θc 0 (§4.4.1, Fig. 4.5)",
           _circle_diameter, positive=True),
    Target("vertical_depth_rate_m_s", "m/s", None,
           "steady dZ/dt (z up), both fins 1 Hz, 45°, θc +30° (§4.4.2, Fig. 4.7)",
           _depth_rate("vertical")),
    Target("vertical_pitch_deg", "deg", None,
           "steady pitch θ (nose down > 0), both fins 1 Hz, 45°, θc +30° (Fig. 4.8)",
           _vertical_pitch),
    Target("caudal_climb_rate_m_s", "m/s", None,
           "steady dZ/dt, both fins 1 Hz, 45°, caudal fin +30° (§4.4.2)",
           _depth_rate("straight", caudal_deg=30.0)),
    Target("spiral_diameter_m", "m", None,
           "steady horizontal diameter of the side-fin spiral, 1 Hz / 0.5 Hz, 45°, θc +15° "
           "(§4.4.4, Fig. 4.14a)", _spiral_diameter, positive=True),
    Target("spiral_depth_rate_m_s", "m/s", None,
           "steady dZ/dt of the side-fin spiral (§4.4.4, Fig. 4.15)", _depth_rate("spiral")),
    Target("vertical_balance_m_s", "m/s", 0.0,
           "caudal-fin climb (ang +30°) minus side-fin descent (θc +30°), both 1 Hz, 45° "
           "(§4.4.2 and Fig. 4.7 with equal margin)", _vertical_balance),
)}


def parse_target(text: str) -> tuple[str, float]:
    """``NAME`` (its thesis default) or ``NAME=VALUE``."""
    name, _, value = text.partition("=")
    name = name.strip()
    if name not in TARGETS:
        raise InputError(f"unknown calibration goal {name!r} (known: {', '.join(TARGETS)})")
    if value.strip():
        try:
            number = float(value)
        except ValueError:
            raise InputError(f"goal {name}: {value!r} is not a number") from None
        if not math.isfinite(number):
            raise InputError(f"goal {name}: value must be finite")
        if TARGETS[name].positive and number <= 0:
            raise InputError(f"goal {name}: a diameter must be > 0 {TARGETS[name].unit}, "
                             f"got {number:g}")
        return name, number
    if TARGETS[name].default is None:
        raise InputError(f"goal {name} has no thesis value: give one as {name}=VALUE "
                         f"[{TARGETS[name].unit}]")
    return name, float(TARGETS[name].default)


@dataclass
class CalibrationResult:
    params: VehicleParams
    coefficients: dict[str, float]
    initial: dict[str, float]
    targets: dict[str, float]
    achieved: dict[str, float]
    unsteadiness: dict[str, float]
    on_bound: dict[str, bool]
    evaluations: int
    success: bool
    message: str

    def to_dict(self) -> dict:
        return {
            "coefficients": {
                name: {"value": value, "initial": self.initial[name],
                       "unit": SPEC_BY_NAME[name].unit, "on_bound": self.on_bound[name],
                       "source": self.params.coefficient(name).source}
                for name, value in self.coefficients.items()
            },
            "targets": {
                name: {"target": value, "achieved": self.achieved[name],
                       "deviation_pct": (100.0 * (self.achieved[name] / value - 1.0)
                                         if value else None),
                       "residual": self.achieved[name] - value, "unit": TARGETS[name].unit,
                       "description": TARGETS[name].description,
                       "final_acceleration": self.unsteadiness[name]}
                for name, value in self.targets.items()
            },
            "evaluations": self.evaluations,
            "success": self.success,
            "message": self.message,
        }


def calibrate(params: VehicleParams, chart: FinChart, coefficients: list[str],
              targets: dict[str, float], dt: float = 0.01) -> CalibrationResult:
    """Fit ``coefficients`` of ``params`` so the maneuvers reproduce ``targets``."""
    from scipy.optimize import least_squares

    if not coefficients:
        raise InputError("name at least one coefficient to calibrate")
    if not targets:
        raise InputError("name at least one calibration target")
    for name in coefficients:
        if name not in SPEC_BY_NAME or SPEC_BY_NAME[name].kind is not float:
            raise InputError(f"cannot calibrate {name!r}: not a real-valued parameter")
        section = SPEC_BY_NAME[name].section
        if section not in CALIBRATABLE_SECTIONS or name in NOT_CALIBRATABLE:
            raise InputError(
                f"cannot calibrate {name!r}: a measured [{section}] property "
                f"({SPEC_BY_NAME[name].description}), not a model coefficient; calibrate "
                f"[{'] or ['.join(CALIBRATABLE_SECTIONS)}] coefficients, e.g. lift_yuv_kg_m")
    if len(set(coefficients)) != len(coefficients):
        raise InputError("a coefficient is named twice")
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(f"--dt must be > 0 s, got {dt!r}")
    lower = np.array([0.0 if (SPEC_BY_NAME[n].nonnegative or SPEC_BY_NAME[n].positive)
                      else -np.inf for n in coefficients])
    initial = {n: float(getattr(params, n)) for n in coefficients}
    # the scale of each coefficient for the finite differences: its value, or 1 if zero
    scale = np.array([max(abs(initial[n]), 1.0) for n in coefficients])
    names = list(targets)
    values = np.array([targets[n] for n in names])
    weights = np.array([1.0 / abs(v) if v else 1.0 for v in values])
    last: dict[str, tuple[float, float]] = {}

    def with_values(x: np.ndarray, source: str = "calibration trial") -> VehicleParams:
        return params.replace(source=source, **{n: float(v) for n, v in zip(coefficients, x, strict=False)})

    def residuals(x: np.ndarray) -> np.ndarray:
        trial = with_values(np.maximum(x, lower))
        out = []
        for name in names:
            achieved, unsteady = TARGETS[name].metric(trial, chart, dt)
            last[name] = (achieved, unsteady)
            out.append(achieved)
        return (np.array(out) - values) * weights

    # start inside the bounds: trust-region reflective scales the gradient by the distance
    # to a bound, so a start exactly on one (C_yuv = 0 uncalibrated) would never move
    x0 = np.array([initial[n] for n in coefficients])
    x0 = np.where(np.isfinite(lower) & (x0 <= lower + 1e-9 * scale), lower + 0.1 * scale, x0)
    solution = least_squares(residuals, x0, bounds=(lower, np.inf), x_scale=scale,
                             diff_step=1e-4, xtol=1e-10, ftol=1e-12, gtol=1e-12, max_nfev=200)
    x = np.maximum(solution.x, lower)
    x = np.where(np.isfinite(lower) & (x <= lower + 1e-7 * scale), lower, x)  # report the bound
    residuals(x)  # leave `last` at the solution
    summary = "; ".join(
        f"{n} {last[n][0]:.6g} {TARGETS[n].unit} for target {targets[n]:g} "
        f"({TARGETS[n].description})" for n in names)
    fitted = {n: float(v) for n, v in zip(coefficients, x, strict=False)}
    on_bound = {n: bool(np.isfinite(lo) and v <= lo + 1e-9 * max(1.0, abs(lo)))
                for (n, v), lo in zip(fitted.items(), lower, strict=False)}
    bound_note = "".join(f"; {n} ends on its bound {lo:g}" for (n, hit), lo in
                         zip(on_bound.items(), lower, strict=False) if hit)
    source = (f"calibrated: least squares on {', '.join(coefficients)} gives {summary}"
              f"{bound_note} (squidctl sim calibrate, chart {chart.name}, dt {dt:g} s)")
    return CalibrationResult(
        params=with_values(x, source), coefficients=fitted, initial=initial,
        targets=dict(targets), achieved={n: last[n][0] for n in names},
        unsteadiness={n: last[n][1] for n in names}, on_bound=on_bound,
        evaluations=int(solution.nfev), success=bool(solution.success),
        message=str(solution.message))
