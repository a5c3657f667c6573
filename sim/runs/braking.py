"""The 1-DOF quasi-steady braking tests of Chapter 3 (Eqs. 3.3-3.9, 3.12, 3.13), on the model
and strategies of :mod:`sim.model.onedof` (its docstring has the equations).

The test: start from rest at the start frequency (both fins, or +N right / −N left to turn in
place), run to steady state, then apply a braking strategy until the velocity reaches zero,
after which the fins are flat (N = 0) and the vehicle stays at rest.

Strategies (§3.4 "various stopping maneuver strategies were tested"):

* ``reverse`` — the thesis's: the reversed wave at a fixed brake frequency.
* ``coast`` — flat fins (N = 0); quadratic drag never quite stops the vehicle, so "stopped"
  means the speed has fallen to ``coast_stop_fraction`` of the steady speed (default 1%).
* ``min-time`` — at every step the frequency in [−N_lim, +N_lim] that decelerates hardest.
  For a 1-DOF system T = ∫ du/|a(u, N)|, so maximising |a| pointwise is time-optimal (and,
  since the distance is ∫ u du/|a|, distance-optimal too).  With the printed charts |a| grows
  monotonically with the reversed |N|, so the optimum is the reverse wave at the limit —
  a result the strategy finds numerically rather than assumes, and one a fitted chart need not
  share.

The stop is located inside the last step by root finding on the RK4 map itself, so stopping
times do not carry the step size as an error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim.core.commands import FinCommand
from sim.core.errors import InputError
from sim.core.states import IPSI, IR, IU, IX
from sim.model.charts import FinChart
from sim.model.envelope import MAX_RUN_STEPS, envelope_for
from sim.model.estimation import Quality
from sim.model.onedof import (
    ROTATIONAL,
    STRATEGIES,
    TRANSLATIONAL,
    History,
    OneDofModel,
    Strategy,
    equilibrium_velocity,
    rk4_step,
    strategy_names,
)
from sim.model.params import VehicleParams

# Table 3.1 (translational) and Table 3.2 (rotational): brake frequency [Hz] ->
# (stopping time [s], distance [cm] or heading change [deg]), start 1 Hz, θmax 45°.
THESIS_TABLE = {
    TRANSLATIONAL: {
        0.5: (5.169981, 40.21835), 1.0: (1.794836, 16.20572), 1.25: (1.239141, 11.55574),
        1.5: (0.9073238, 8.642387), 2.0: (0.5460224, 5.343938),
    },
    ROTATIONAL: {
        0.5: (3.376776, 32.79260), 1.0: (1.170884, 12.66049), 1.25: (0.8077374, 8.851536),
        1.5: (0.5906496, 6.997125), 2.0: (0.3555546, 3.501827),
    },
}
THESIS_BRAKE_FREQS = (0.5, 1.0, 1.25, 1.5, 2.0)


def parse_strategies(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    if names == ["all"]:
        return strategy_names()
    if not names:
        raise InputError(f"no braking strategy given (choose from {', '.join(STRATEGIES)}, all)")
    for name in names:
        if name not in STRATEGIES:
            raise InputError(
                f"unknown braking strategy {name!r} (choose from {', '.join(STRATEGIES)}, all)"
            )
    return names


def parse_frequency_list(text: str, what: str = "brake frequency") -> list[float]:
    """'0.5,1,1.25' -> [0.5, 1.0, 1.25]; empty, non-numeric, zero or negative is an error."""
    items = [s.strip() for s in str(text).split(",")]
    if not any(items):
        raise InputError(f"empty {what} list")
    values = []
    for item in items:
        try:
            value = float(item)
        except ValueError:
            raise InputError(f"{what} {item!r} is not a number") from None
        if not math.isfinite(value) or value <= 0:
            raise InputError(f"{what} must be a positive number of Hz, got {item!r}")
        if value in values:
            raise InputError(f"{what} {value:g} Hz is given twice")
        values.append(value)
    return values


@dataclass
class BrakeRow:
    strategy: str
    brake_freq_hz: float | None
    stop_time_s: float
    travel: float  # distance [m] or heading change [rad]
    thesis_stop_time_s: float | None
    thesis_travel: float | None  # [cm] or [deg], as the thesis prints it
    history: History = field(repr=False)


@dataclass
class BrakeReport:
    motion: str
    chart: FinChart
    params: VehicleParams
    start_freq_hz: float
    amplitude_deg: float
    steady_velocity: float  # m/s or rad/s
    run_up: History = field(repr=False)
    rows: list[BrakeRow]
    dt_s: float
    coast_stop_fraction: float

    @property
    def steady_speed_m_s(self) -> float:
        return self.steady_velocity

    @property
    def steady_yaw_rate_deg_s(self) -> float:
        return math.degrees(self.steady_velocity)

    def min_time_note(self) -> str | None:
        """Why min-time equals (or beats) reverse, when both ran: measured, not assumed."""
        reverse = {r.brake_freq_hz: r.stop_time_s for r in self.rows if r.strategy == "reverse"}
        fastest = {r.brake_freq_hz: r.stop_time_s for r in self.rows if r.strategy == "min-time"}
        common = sorted(set(reverse) & set(fastest))
        if not common:
            return None
        gain = max(1.0 - fastest[f] / reverse[f] for f in common)
        if gain <= 1e-6:
            return (f"min-time equals reverse on chart {self.chart.name}: at every speed the "
                    "braking force grows with the reversed |N|, so the hardest deceleration "
                    "within the limit is the full reversed wave (found step by step, not assumed)")
        return (f"min-time stops up to {gain:.1%} sooner than reverse on chart "
                f"{self.chart.name}: a weaker or forward wave decelerates harder at some speeds")

    def to_dict(self) -> dict:
        """The JSON shape of ``squidctl brake --format json``."""
        body_length = self.params.overall_length_m
        out: dict = {
            "motion": self.motion,
            "chart": self.chart.name,
            "chart_source": self.chart.source,
            "params": self.params.preset,
            "start_freq_hz": self.start_freq_hz,
            "amplitude_deg": self.amplitude_deg,
            "dt_s": self.dt_s,
            "min_time_vs_reverse": self.min_time_note(),
        }
        if self.motion == TRANSLATIONAL:
            out["steady_speed_m_s"] = self.steady_velocity
        else:
            out["steady_yaw_rate_deg_s"] = math.degrees(self.steady_velocity)
        rows = []
        for row in self.rows:
            item = {"strategy": row.strategy, "brake_freq_hz": row.brake_freq_hz,
                    "stop_time_s": row.stop_time_s, "thesis_stop_time_s": row.thesis_stop_time_s,
                    "stop_time_dev_pct": _dev(row.stop_time_s, row.thesis_stop_time_s)}
            if self.motion == TRANSLATIONAL:
                distance_cm = 100.0 * row.travel
                item.update(distance_cm=distance_cm, thesis_distance_cm=row.thesis_travel,
                            distance_dev_pct=_dev(distance_cm, row.thesis_travel),
                            distance_over_body_length=row.travel / body_length)
            else:
                heading = math.degrees(row.travel)
                item.update(heading_change_deg=heading, thesis_heading_change_deg=row.thesis_travel,
                            heading_change_dev_pct=_dev(heading, row.thesis_travel),
                            heading_change_over_360=heading / 360.0)
            rows.append(item)
        out["rows"] = rows
        return out


def _dev(value: float, reference: float | None) -> float | None:
    if reference is None or reference == 0:
        return None
    return 100.0 * (value / reference - 1.0)


def _run_up(model: OneDofModel, n_start: float, dt: float, max_time_s: float) -> History:
    """Integrate from rest until the acceleration has died out (steady state)."""
    target = equilibrium_velocity(model, n_start)
    n_right, n_left = model.wave(n_start)
    steps = int(math.ceil(max_time_s / dt))
    t = np.empty(steps + 1)
    x = np.empty(steps + 1)
    v = np.empty(steps + 1)
    t[0] = x[0] = v[0] = 0.0
    end = steps
    for i in range(steps):
        x[i + 1], v[i + 1] = rk4_step(model, x[i], v[i], n_right, n_left, dt)
        t[i + 1] = (i + 1) * dt
        if abs(v[i + 1] - target) <= 1e-12 * abs(target):
            end = i + 1
            break
    else:
        raise InputError(
            f"no steady state within {max_time_s:g} s (reached {v[-1]:.6g} of {target:.6g})"
        )
    return History(t[: end + 1], x[: end + 1], v[: end + 1], np.full(end + 1, n_right))


def _check_braking_force(model: OneDofModel, strategy: Strategy, limit_hz: float,
                         v0: float, stop_at: float) -> None:
    """Refuse, in one line, a chart under which this strategy cannot stop the vehicle: at some
    speed between the brake's start and the stop the fins push along the motion at least as
    hard as the drag holds it back, so the vehicle settles there (or speeds up) instead of
    stopping (a fitted chart's braking quadrant, J < 0, may do that; ch4's does not)."""
    speeds = np.abs(v0) * np.linspace(1.0, max(stop_at, 1e-3), 400)
    direction = math.copysign(1.0, v0)
    for speed in speeds:
        velocity = direction * speed
        n = strategy.frequency(model, velocity, limit_hz)
        if n == 0.0:
            continue  # flat fins: the drag alone slows it
        n_right, n_left = model.wave(n)
        if direction * model.acceleration(velocity, n_right, n_left) >= 0.0:
            f_right, f_left = model.fin_thrusts(velocity, n_right, n_left)
            if model.motion == TRANSLATIONAL:
                unit, shown, push = "m/s", speed, f"fins {direction * (f_right + f_left):+.3g} N"
            else:
                unit, shown = "deg/s", math.degrees(speed)
                push = f"fins {direction * (f_right - f_left) * model.lever_m:+.3g} N·m"
            j = speed * (1.0 if model.motion == TRANSLATIONAL else model.lever_m) / (
                abs(n) * model.fin_length_m)
            raise InputError(
                f"chart {model.chart.name} gives no braking force with the {strategy.name} "
                f"strategy at {abs(n):g} Hz: at {shown:.3g} {unit} (J = {-j:.3g}) its reversed "
                f"wave pushes the vehicle on ({push}) as hard as the "
                "drag holds it back, so it would never stop; fit the chart's braking quadrant "
                "(J < 0) or brake with another chart")


def _brake(model: OneDofModel, strategy: Strategy, limit_hz: float, x0: float, v0: float,
           t0: float, dt: float, max_time_s: float, coast_stop_fraction: float,
           settle_s: float) -> tuple[float, float, History]:
    """Apply a strategy from (x0, v0) until the vehicle stops; returns (time, travel, history)."""
    from scipy.optimize import brentq

    steps = int(math.ceil(max_time_s / dt))
    extra = int(math.ceil(settle_s / dt))
    t = np.empty(steps + extra + 2)
    x = np.empty_like(t)
    v = np.empty_like(t)
    nr = np.empty_like(t)
    t[0], x[0], v[0] = 0.0, x0, v0
    direction = math.copysign(1.0, v0)
    threshold = 0.0 if strategy.stops_at_rest else coast_stop_fraction * abs(v0)
    _check_braking_force(model, strategy, limit_hz, v0, threshold / abs(v0) if v0 else 0.0)
    stop_time = None
    i = 0
    for i in range(steps):
        n = strategy.frequency(model, v[i], limit_hz)
        n_right, n_left = model.wave(n)
        nr[i] = n_right
        x_new, v_new = rk4_step(model, x[i], v[i], n_right, n_left, dt)
        if direction * v_new <= threshold:
            # The stop lies inside this step: solve v(h) = threshold on the RK4 map itself.
            def gap(h, xi=x[i], vi=v[i], a=n_right, b=n_left):
                return direction * rk4_step(model, xi, vi, a, b, h)[1] - threshold
            h = brentq(gap, 0.0, dt, xtol=1e-15, rtol=1e-15) if gap(dt) < 0 else dt
            x[i + 1], v[i + 1] = rk4_step(model, x[i], v[i], n_right, n_left, h)
            t[i + 1] = t[i] + h
            stop_time = t[i + 1]
            i += 1
            break
        t[i + 1], x[i + 1], v[i + 1] = t[i] + dt, x_new, v_new
    if stop_time is None:
        raise InputError(
            f"strategy {strategy.name} did not stop the vehicle within {max_time_s:g} s"
        )
    travel = x[i] - x0
    # After the stop the fins are flat (N = 0); a stopped vehicle stays stopped, shown for the plot.
    if not strategy.stops_at_rest:
        extra = 0  # a coasting vehicle keeps creeping; its history ends at the stop criterion
    nr[i] = 0.0
    for k in range(extra):
        j = i + 1 + k
        t[j], x[j], v[j], nr[j] = t[j - 1] + dt, x[i], 0.0, 0.0
    end = i + extra + 1
    if threshold == 0.0:
        v[i] = 0.0  # exactly at rest at the located stop
    return float(stop_time), float(travel), History(t[:end] + t0, x[:end], v[:end], nr[:end])


def brake_test(
    motion: str,
    params: VehicleParams,
    chart: FinChart,
    start_freq_hz: float = 1.0,
    amplitude_deg: float = 45.0,
    brake_freqs_hz: Sequence[float] = THESIS_BRAKE_FREQS,
    strategies: Sequence[str] = ("reverse",),
    dt_s: float = 0.01,
    coast_stop_fraction: float = 0.01,
    max_time_s: float = 3600.0,
    settle_s: float = 1.0,
) -> BrakeReport:
    """Run the Chapter 3 braking test for every strategy and brake frequency."""
    if start_freq_hz <= 0 or not math.isfinite(start_freq_hz):
        raise InputError(f"start frequency must be a positive number of Hz, got {start_freq_hz!r}")

    envelope = envelope_for(params)
    envelope.check_dt(dt_s, "time step")
    if not (0 < coast_stop_fraction < 1):
        raise InputError(f"coast stop fraction must be in (0, 1), got {coast_stop_fraction!r}")
    if not brake_freqs_hz:
        raise InputError("empty brake frequency list")
    if len(set(brake_freqs_hz)) != len(brake_freqs_hz):
        twice = next(f for f in brake_freqs_hz if brake_freqs_hz.count(f) > 1)
        raise InputError(f"brake frequency {twice:g} Hz is given twice")
    for f in brake_freqs_hz:
        if not (math.isfinite(f) and f > 0):
            raise InputError(f"brake frequency must be a positive number of Hz, got {f!r}")
    for label, f in (("start", start_freq_hz), *(("brake", f) for f in brake_freqs_hz)):
        problem = envelope.wave_problem(label, f, amplitude_deg, 0.0)
        if problem:
            raise InputError(problem.replace(f"{label} fin", f"{label} wave", 1))
    # the histories are preallocated: a tiny step shortens the longest run instead of
    # allocating gigabytes (dt 1e-4 s still allows 200 s, far beyond any stop)

    max_time_s = min(max_time_s, MAX_RUN_STEPS * dt_s)
    model = OneDofModel.build(motion, params, chart, amplitude_deg)
    run_up = _run_up(model, start_freq_hz, dt_s, max_time_s)
    x0, v0, t0 = float(run_up.position[-1]), float(run_up.velocity[-1]), float(run_up.time[-1])
    thesis = THESIS_TABLE[motion] if (start_freq_hz == 1.0 and amplitude_deg == 45.0) else {}
    rows = []
    for name in strategies:
        strategy = STRATEGIES[name]
        freqs = brake_freqs_hz if strategy.uses_brake_freq else [None]
        for f in freqs:
            stop_time, travel, history = _brake(model, strategy, f or 0.0, x0, v0, t0, dt_s,
                                                max_time_s, coast_stop_fraction, settle_s)
            reference = thesis.get(f) if name == "reverse" else None
            rows.append(BrakeRow(name, f, stop_time, travel,
                                 reference[0] if reference else None,
                                 reference[1] if reference else None, history))
    chart.check_range(np.concatenate([model.advance_coefficients(h)
                                      for h in [run_up] + [r.history for r in rows]]),
                      f"brake {motion}")
    return BrakeReport(motion, chart, params, start_freq_hz, amplitude_deg, v0, run_up, rows,
                       dt_s, coast_stop_fraction)


# --- the same command schedule on a vehicle (in-process 6-DOF, the emulator, the board) -----
@dataclass
class VehicleBrakeRow:
    """One brake case run on a vehicle, beside what the 1-DOF model predicted for it."""

    model: BrakeRow
    stop_time_s: float | None  # None: the velocity never reached zero in the telemetry
    travel: float | None  # distance [m] or heading change [rad]; None: not measured
    history: History = field(repr=False)
    measured: str = "telemetry"  # what the figures rest on ("IMU", "not measured", ...)


def brake_on_vehicle(vehicle, report: BrakeReport, settle_s: float = 1.0) -> list[VehicleBrakeRow]:
    """Send each case's command schedule to ``vehicle`` and measure what it did.

    The schedule is the model's, step by step: the start frequency for as long as the model
    took to reach steady state, then the strategy's frequencies until the model's stop
    (rounded to whole steps), then flat fins for ``settle_s``.  On hardware this is what an
    operator would run in the tank; the stop is measured from the vehicle's own telemetry.
    ``vehicle`` is anything with ``reboot() arm() set_command(FinCommand) advance(steps) dt``
    (``protocols.client.vehicle``), so this module needs no wire code."""

    model = OneDofModel.build(report.motion, report.params, report.chart, report.amplitude_deg)
    translational = report.motion == TRANSLATIONAL
    dt = float(vehicle.dt)
    if abs(dt - report.dt_s) > 1e-12:
        raise InputError(f"the vehicle steps {dt:g} s, the model {report.dt_s:g} s: use the same --dt")

    def command(n: float) -> FinCommand:
        right, left = model.wave(n)
        return FinCommand.differential(right, left, report.amplitude_deg)

    def position_velocity(state) -> tuple[float, float]:
        return ((float(state[IX]), float(state[IU])) if translational
                else (float(state[IPSI]), float(state[IR])))

    run_steps = len(report.run_up.time) - 1
    settle = int(round(settle_s / dt))
    out = []
    for row in report.rows:
        vehicle.reboot()
        vehicle.arm()
        vehicle.set_command(command(report.start_freq_hz))
        x0, v0 = position_velocity(vehicle.advance(run_steps))
        strategy = STRATEGIES[row.strategy]
        last_brake = max(0, math.ceil(row.stop_time_s / dt - 1e-9) - 1)  # model's last brake step
        threshold = 0.0 if strategy.stops_at_rest else report.coast_stop_fraction * abs(v0)
        # A coast lasts minutes of model time: its flat-fin schedule goes in blocks of steps.
        block = 1 if strategy.stops_at_rest else 50
        limit = 2 * (last_brake + 1) // block + 100  # the vehicle may stop later than the model
        n_max = limit + settle
        t = np.arange(n_max + 1) * dt * block
        x = np.empty(n_max + 1)
        v = np.empty(n_max + 1)
        nr = np.zeros(n_max + 1)
        x[0], v[0] = x0, v0
        stop = None
        stop_position = None
        end = n_max
        for i in range(n_max):
            if stop is None:
                # The model's frequencies, ended (as in the thesis) when the telemetry shows
                # the velocity has reached zero — not after the model's time, which would
                # carry the model's error and a rounding to whole steps.
                nr[i] = row.history.freq_right[min(i * block, last_brake)]
            vehicle.set_command(command(nr[i]))
            x[i + 1], v[i + 1] = position_velocity(vehicle.advance(block))
            margin_now = math.copysign(1.0, v0) * v[i + 1] - threshold
            if stop is None and margin_now <= 0.0:
                margin_before = math.copysign(1.0, v0) * v[i] - threshold
                share = margin_before / (margin_before - margin_now)
                stop = float(t[i] + (t[i + 1] - t[i]) * share)
                # The distance to the full stop, as Table 3.1 counts it: where the velocity
                # crossed zero, not after the settle (a whole last step of reverse wave
                # leaves a small backward drift that is the step's, not the brake's).
                stop_position = float(x[i] + (x[i + 1] - x[i]) * share)
                end = min(n_max, i + 1 + (settle if strategy.stops_at_rest else 0))
            if i + 1 >= end:
                break
            if stop is None and i + 1 >= limit:
                break
        t, x, v, nr = t[:end + 1], x[:end + 1], v[:end + 1], nr[:end + 1]
        travel = (stop_position if stop_position is not None else float(x[-1])) - x0
        out.append(VehicleBrakeRow(row, stop, travel,
                                   History(t + report.run_up.time[-1], x, v, nr)))
    vehicle.disarm()
    return out


def brake_on_own_clock(vehicle, report: BrakeReport, settle_s: float = 1.0,
                       clock=None, sleep=None) -> list[VehicleBrakeRow]:
    """:func:`brake_on_vehicle` for a board on its own clock (``board serve``, ``board
    emulate --sensors sim``): the same schedule paced by the wall clock, one command every
    ``vehicle.dt``, read from what the board measures (``vehicle.estimate()``,
    ``sim.model.estimation``).

    A figure is reported only where a sensor measures it: a rotational brake's stop (the
    gyro's r crossing zero) and heading change with an IMU; a translational stop with a DVL
    (u), its distance with a position fix.  Without them the brake ends at the model's stop
    time (open loop) and the figure is None, "not measured" -- the estimate's model-aided u
    is the model's own prediction, not a measurement of the robot."""
    import time as _time

    clock = clock or _time.monotonic
    sleep = sleep or _time.sleep
    model = OneDofModel.build(report.motion, report.params, report.chart, report.amplitude_deg)
    translational = report.motion == TRANSLATIONAL
    dt = float(vehicle.dt)

    def command(n: float) -> FinCommand:
        right, left = model.wave(n)
        return FinCommand.differential(right, left, report.amplitude_deg)

    def read():
        """(velocity or None, position or None, what measured them) now."""
        est = vehicle.estimate()
        if translational:
            v = float(est.mean[IU]) if est.quality[IU] == Quality.MEASURED else None
            x = float(est.mean[IX]) if est.fresh("position") else None
            what = ", ".join(w for w, ok in (("DVL", v is not None), ("position fix", x is not None))
                             if ok) or "not measured"
        else:
            v = float(est.mean[IR]) if est.quality[IR] == Quality.MEASURED else None
            x = float(est.mean[IPSI]) if est.quality[IPSI] == Quality.MEASURED else None
            what = "IMU" if v is not None else "not measured"
        return v, x, what

    def run_for(n_steps: int, n_of_step, stop_when=None):
        """Hold the schedule for ``n_steps`` of dt on the wall clock; returns the samples
        (t, v, x) and the step index at which ``stop_when(v)`` first held (or None)."""
        samples, stopped = [], None
        next_t = clock()
        for i in range(n_steps):
            vehicle.set_command(command(n_of_step(i)))
            next_t += dt
            wait = next_t - clock()
            if wait > 0:
                sleep(wait)
            v, x, _ = read()
            samples.append((i * dt, v, x))
            if stop_when is not None and stopped is None and v is not None and stop_when(v):
                stopped = i
                break
        return samples, stopped

    run_steps = len(report.run_up.time) - 1
    settle = int(round(settle_s / dt))
    out = []
    for row in report.rows:
        vehicle.reboot()
        vehicle.arm()
        run_for(run_steps, lambda i: report.start_freq_hz)
        v0, x0, what = read()
        strategy = STRATEGIES[row.strategy]
        last_brake = max(0, math.ceil(row.stop_time_s / dt - 1e-9) - 1)
        direction = math.copysign(1.0, v0) if v0 else 1.0
        threshold = 0.0 if strategy.stops_at_rest else report.coast_stop_fraction * abs(v0 or 0.0)
        limit = 2 * (last_brake + 1) + 100 if v0 is not None else last_brake + 1
        freqs = row.history.freq_right

        def brake_schedule(i, freqs=freqs, last=last_brake):
            return freqs[min(i, last)]

        def at_stop(v, sign=direction, level=threshold):
            return sign * v - level <= 0.0

        samples, stopped = run_for(limit, brake_schedule, at_stop if v0 is not None else None)
        stop_time = None
        if stopped is not None:
            t1, v1, _ = samples[stopped]
            t_prev, v_prev, _ = samples[stopped - 1] if stopped else (0.0, v0, x0)
            m0, m1 = direction * v_prev - threshold, direction * v1 - threshold
            share = m0 / (m0 - m1) if m0 != m1 else 1.0
            stop_time = t_prev + (t1 - t_prev) * share + dt
        _, _, x_end = samples[-1]
        travel = None if x0 is None or x_end is None else x_end - x0
        run_for(settle, lambda i: 0.0)
        t = np.array([s[0] for s in samples]) + report.run_up.time[-1]
        v = np.array([np.nan if s[1] is None else s[1] for s in samples])
        x = np.array([np.nan if s[2] is None else s[2] for s in samples])
        nr = np.array([brake_schedule(i) for i in range(len(samples))])
        out.append(VehicleBrakeRow(row, stop_time, travel, History(t, x, v, nr), what))
    vehicle.disarm()
    return out


def vehicle_rows_to_dicts(report: BrakeReport, rows: list[VehicleBrakeRow]) -> list[dict]:
    """JSON rows for a vehicle run: what the vehicle did, the model's figures beside it."""
    model_rows = {id(r): d for r, d in zip(report.rows, report.to_dict()["rows"], strict=True)}
    out = []
    for row in rows:
        item = dict(model_rows[id(row.model)])
        model_time = item["stop_time_s"]
        item["model_stop_time_s"] = model_time
        item["stop_time_s"] = row.stop_time_s
        item["measured_by"] = row.measured
        item["stop_time_vs_model_pct"] = _dev(row.stop_time_s, model_time) if row.stop_time_s else None
        measured = row.travel is not None

        def dev(a, b):
            return _dev(a, b) if a is not None else None

        if report.motion == TRANSLATIONAL:
            item["model_distance_cm"] = item["distance_cm"]
            item["distance_cm"] = 100.0 * row.travel if measured else None
            item["distance_vs_model_pct"] = dev(item["distance_cm"], item["model_distance_cm"])
            item["distance_dev_pct"] = dev(item["distance_cm"], item["thesis_distance_cm"])
            item["distance_over_body_length"] = (row.travel / report.params.overall_length_m
                                                 if measured else None)
        else:
            item["model_heading_change_deg"] = item["heading_change_deg"]
            item["heading_change_deg"] = math.degrees(row.travel) if measured else None
            item["heading_change_vs_model_pct"] = dev(item["heading_change_deg"],
                                                      item["model_heading_change_deg"])
            item["heading_change_dev_pct"] = dev(item["heading_change_deg"],
                                                 item["thesis_heading_change_deg"])
            item["heading_change_over_360"] = (item["heading_change_deg"] / 360.0
                                               if measured else None)
        item["stop_time_dev_pct"] = _dev(row.stop_time_s, item["thesis_stop_time_s"]) \
            if row.stop_time_s else None
        out.append(item)
    return out
