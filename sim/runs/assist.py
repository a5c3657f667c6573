"""Closed-loop scenarios: segments whose fin command comes from :class:`sim.control.autopilot.Autopilot`.

A scenario segment may name a ``mode`` (``heading_hold``, ``depth_hold``, ``speed_hold``,
``station_keep``, ``auto_brake``, ``waypoints``, ``stabilize``) with its set-points
(``heading_deg``, ``depth_m``, ``speed_m_s``, ``stop_at_m``, ``waypoints = [[x, y, z], ...]``);
a scenario may have a ``current`` (``sim.model.current``).  Such a scenario is run here, one RK4 step
at a time (the controller updates every ``control_period_s``, the auto-brake's trigger every
step), into the same :class:`sim.runs.scenario.RunResult` as an open-loop run, with a summary of
the response of each closed-loop segment (:func:`assist_metrics`):

* heading / depth / speed: rise time (10-90%), settling time to 2% of the step, overshoot
  (% of the step), steady error (mean over the segment's last 10 s), and the largest error
  over the segment's last ``hold_window_s`` (the "held ±" figure);
* station keeping: largest and RMS distance from the point and largest heading error after
  ``settle_s``;
* auto-brake: where and when the brake began, the stop's distance from the commanded point,
  the brake's duration beside the min-time strategy's predicted time;
* waypoints: cross-track RMS and largest (distance to the polyline from the segment's start
  through the waypoints) while following, and whether all were reached.

The built-in closed-loop maneuvers (``ASSISTED_MANEUVERS``) are listed with the thesis's in
``sim.runs.scenario.MANEUVERS`` and built by :func:`assisted_scenario`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from sim.control.autopilot import Autopilot, wrap_angle
from sim.control.guidance import distance_to_polyline
from sim.core.commands import FinCommand
from sim.core.errors import InputError
from sim.core.states import IU, N_STATE
from sim.model import sixdof
from sim.model.charts import load_chart
from sim.model.current import OceanCurrent, parse_current
from sim.model.params import load_control_gains, resolve_params
from sim.runs.scenario import _EPS_T, ControlSegment, RunResult, Scenario, Segment

# --- running ---------------------------------------------------------------------------------


def run_assisted(scenario, params=None, chart=None, gains=None, autopilot=None, on_rows=None):
    """Run ``scenario`` step by step with the autopilot on its closed-loop segments.

    ``on_rows(times, states, commands, forces, segment, upto)``, if given, is called as rows
    are logged (every 2000 rows and at each segment's end) so a file streams them while the
    run goes (``sim.runs.scenario.RunCsvWriter.rows``).  Check the scenario first
    (``sim.runs.scenario.check_scenario``): the arrays are sized from its durations."""

    params = params if params is not None else resolve_params(scenario.params_file)
    chart = chart if chart is not None else load_chart(scenario.chart)
    if gains is None:
        gains = load_control_gains(scenario.params_file)
    current = getattr(scenario, "current", None) or OceanCurrent()
    dt = scenario.dt
    sim = sixdof.Simulator(params, chart, dt, current=current)
    if scenario.initial_state is not None:
        sim.reset(scenario.initial_state)
    pilot = autopilot or Autopilot(params, chart, gains)
    steps = [int(math.floor(seg.duration_s / dt + _EPS_T)) for seg in scenario.segments]
    total = sum(steps)
    every = scenario.log_every
    capacity = total // every + len(steps) + 2
    states = np.zeros((capacity, sixdof.N_STATE))
    commands = np.zeros((capacity, sixdof.N_COMMAND))
    forces = np.zeros((capacity, 4))
    times = np.zeros(capacity)
    seg_index = np.full(capacity, -1, dtype=np.int64)
    references = np.full((capacity, 3), np.nan)  # heading [rad], depth [m], speed [m/s]
    states[0] = sim.state
    commands[0] = sixdof.pack_command(scenario.segments[0].command, params)
    row = 1
    clock = 0.0  # s: where the segment starts (a located stop ends one between steps)
    segment_times = []
    reports = []
    started = time.perf_counter()
    for index, (seg, n_steps) in enumerate(zip(scenario.segments, steps, strict=True)):
        control = getattr(seg, "control", None)
        t_start = clock
        if control is not None:
            pilot.engage(control.mode, sim.state, t_start, **control.setpoints())
        stopped = None
        previous = sim.state
        for k in range(n_steps):
            t = clock + k * dt
            command = pilot.update(t, sim.state) if control is not None else seg.command
            previous = sim.state
            state = sim.step(command)
            if seg.until is not None and control is None:
                kind, value = seg.until.kernel_args()
                if sixdof.stop_margin(state, kind, value) <= 0.0:
                    vec = sixdof.pack_command(command, params)
                    h, located = sixdof.locate_stop(previous, vec, sim.param_vector, dt, kind,
                                                    value)
                    sim.reset(located, keep_time=True)
                    stopped = (k, h)
                    break
            if (k + 1) % every == 0 or k + 1 == n_steps:
                states[row] = state
                commands[row] = sixdof.pack_command(command, params)
                f = sim.fin_forces
                forces[row] = (f.right_x_n, f.right_y_n, f.left_x_n, f.left_y_n)
                times[row] = t + dt
                seg_index[row] = index
                if control is not None:
                    # while the point is held (station keeping, after an auto-brake or a
                    # waypoint's stop) there is no speed set-point: the position loop rules
                    holding = pilot.station or (pilot.brake is not None
                                                and getattr(pilot, "_brake_phase", "") != "approach")
                    references[row] = (pilot.heading_target, pilot.depth_target
                                       if pilot.guidance is None else np.nan,
                                       0.0 if holding else pilot.speed_target)
                row += 1
                if on_rows is not None and row % 2000 == 0:
                    on_rows(times, states, commands, forces, seg_index, row)
        if stopped is not None:
            k, h = stopped
            taken_time = k * dt + h
            states[row] = sim.state
            commands[row] = sixdof.pack_command(seg.command, params)
            times[row] = t_start + taken_time
            seg_index[row] = index
            row += 1
            clock += taken_time
        else:
            taken_time = n_steps * dt
            clock += taken_time
        if on_rows is not None:
            on_rows(times, states, commands, forces, seg_index, row)
        segment_times.append({
            "label": seg.label or (control.mode if control else f"segment {index + 1}"),
            "start_s": t_start, "end_s": t_start + taken_time, "duration_s": taken_time,
            "until": str(seg.until) if seg.until else None,
            "stopped_by_condition": (stopped is not None) if seg.until else None,
        })
        if control is not None:
            reports.append({"segment": index, "control": control,
                            "brake": pilot.brake, "guidance": pilot.guidance,
                            "position_target": pilot.position_target,
                            "heading_target": pilot.heading_target,
                            "depth_target": pilot.depth_target,
                            "speed_target": pilot.speed_target})
    wall = time.perf_counter() - started
    result = RunResult(scenario, chart.name, params.preset, times[:row].copy(),
                       states[:row].copy(), commands[:row].copy(), forces[:row].copy(),
                       seg_index[:row].copy(), segment_times, wall)
    result.references = references[:row].copy()
    result.assist = assist_metrics(result, reports)
    return result


# --- metrics ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class MetricSettings:
    settle_s: float = 30.0  # station keeping: figures after this
    hold_window_s: float = 120.0  # "held ±": the segment's last this many seconds, if settled
    steady_window_s: float = 10.0
    band: float = 0.02  # settling band, fraction of the step


def step_response(t: np.ndarray, y: np.ndarray, start: float, target: float,
                  settings: MetricSettings = MetricSettings(), min_step: float = 0.0) -> dict:
    """Rise time 10-90%, settling time to ``band`` of the step, overshoot (% of the step),
    steady error (mean of the last ``steady_window_s``) and the largest error over the last
    ``hold_window_s`` once settled (``held_max_error`` over ``held_for_s``), timed from the
    segment start ``t[0]``.  A step
    smaller than ``min_step`` is a hold: only the errors are given."""
    step = target - start
    t = t - t[0]
    out = {"start": start, "target": target, "step": step}
    settled_from = 0.0
    if abs(step) <= min_step:
        out.update(rise_time_s=None, settling_time_s=None, overshoot_pct=None)
    else:
        progress = (y - start) / step
        above10 = np.nonzero(progress >= 0.1)[0]
        above90 = np.nonzero(progress >= 0.9)[0]
        out["rise_time_s"] = (float(t[above90[0]] - t[above10[0]])
                              if above10.size and above90.size else None)
        outside = np.nonzero(np.abs(y - target) > settings.band * abs(step))[0]
        if outside.size == 0:
            out["settling_time_s"] = 0.0
        elif outside[-1] + 1 < len(t):
            out["settling_time_s"] = float(t[outside[-1] + 1])
        else:
            out["settling_time_s"] = None  # never settled within the segment
        settled_from = out["settling_time_s"] if out["settling_time_s"] is not None else t[-1]
        out["overshoot_pct"] = float(max(0.0, np.max(progress) - 1.0) * 100.0)
    window = t >= t[-1] - settings.steady_window_s
    out["steady_error"] = float(np.mean(y[window]) - target)
    held = t >= max(settled_from, t[-1] - settings.hold_window_s)
    out["held_for_s"] = float(t[-1] - t[held][0])
    out["held_max_error"] = float(np.max(np.abs(y[held] - target)))
    return out


def assist_metrics(result, reports, settings: MetricSettings = MetricSettings()) -> list[dict]:
    out = []
    t_all = result.time_s
    s_all = result.states
    for report in reports:
        index = report["segment"]
        control: ControlSegment = report["control"]
        rows = np.nonzero(result.segment == index)[0]
        if rows.size == 0:
            continue
        first = max(rows[0] - 1, 0)  # the state the segment started from
        rows = np.r_[first, rows]
        t = t_all[rows]
        s = s_all[rows]
        item = {"segment": index, "label": result.segment_times[index]["label"],
                "mode": control.mode, "setpoints": control.to_dict()}
        mode = control.mode
        if mode in ("heading_hold", "stabilize", "depth_hold", "speed_hold"):
            psi0 = s[0, sixdof.IPSI]
            target = report["heading_target"]
            heading = psi0 + np.unwrap(s[:, sixdof.IPSI] - psi0)
            heading_target = psi0 + wrap_angle(target - psi0)
            item["heading_deg"] = _degrees(step_response(t, heading, psi0, heading_target,
                                                         settings, math.radians(0.5)))
            item["depth_m"] = step_response(t, -s[:, sixdof.IZ], -s[0, sixdof.IZ],
                                            report["depth_target"], settings, 0.01)
            item["speed_m_s"] = step_response(t, s[:, sixdof.IU], s[0, sixdof.IU],
                                              report["speed_target"], settings, 0.005)
        if mode in ("station_keep", "auto_brake"):
            after = t >= t[0] + (settings.settle_s if mode == "station_keep" else 0.0)
            if mode == "auto_brake" and report["brake"] is not None and \
                    report["brake"].stop_time_s is not None:
                after = t >= report["brake"].stop_time_s
            px, py = report["position_target"]
            distance = np.hypot(s[after, sixdof.IX] - px, s[after, sixdof.IY] - py)
            heading_error = np.degrees(np.abs([wrap_angle(a - report["heading_target"])
                                               for a in s[after, sixdof.IPSI]]))
            item["position"] = {
                "target_xy_m": [px, py], "after_s": float(t[after][0] - t[0]) if after.any()
                else None,
                "max_drift_m": float(distance.max()) if distance.size else None,
                "rms_error_m": float(np.sqrt(np.mean(distance ** 2))) if distance.size else None,
                "max_heading_error_deg": float(heading_error.max()) if distance.size else None,
            }
        if mode == "auto_brake" and report["brake"] is not None:
            brake = report["brake"]
            start_xy = None
            if brake.start_time_s is not None:
                k = int(np.searchsorted(t_all, brake.start_time_s - 1e-9))
                start_xy = (float(s_all[k, sixdof.IX]), float(s_all[k, sixdof.IY]))
            item["brake"] = {
                "target_xy_m": list(brake.target_xy),
                "start_time_s": brake.start_time_s, "start_speed_m_s": brake.start_speed_m_s,
                "start_xy_m": list(start_xy) if start_xy else None,
                "predicted_time_s": brake.predicted_time_s,
                "predicted_distance_m": brake.predicted_distance_m,
                "brake_duration_s": brake.brake_duration_s,
                "stop_time_s": brake.stop_time_s,
                "stop_xy_m": list(brake.stop_xy) if brake.stop_xy else None,
                "stop_error_m": brake.stop_error_m,
                "stop_distance_m": (math.hypot(brake.stop_xy[0] - start_xy[0],
                                               brake.stop_xy[1] - start_xy[1])
                                    if brake.stop_xy and start_xy else None),
                "target_closer_than_stopping_distance": bool(brake.too_close),
            }
        if mode == "waypoints" and report["guidance"] is not None:
            guide = report["guidance"]
            path = np.array([(p[0], p[1]) for p in guide.path])
            following = np.ones(len(t), dtype=bool)
            done_at = None
            if guide.done:
                # the figures cover the path up to the last waypoint's arrival
                last = np.array(guide.final_xy)
                distance = np.hypot(s[:, sixdof.IX] - last[0], s[:, sixdof.IY] - last[1])
                # arrival: the first time within the acceptance radius after having left it
                # (a closed path ends where it starts)
                away = np.nonzero(distance > 2 * guide.acceptance)[0]
                start = away[0] if away.size else 0
                near = start + np.nonzero(distance[start:] <= guide.acceptance)[0]
                if near.size:
                    done_at = float(t[near[0]] - t[0])
                    following = t <= t[near[0]]
            xtrack = distance_to_polyline(s[following][:, [sixdof.IX, sixdof.IY]], path)
            item["waypoints"] = {
                "count": len(guide.path) - 1, "reached_all": bool(guide.done),
                "time_to_last_s": done_at,
                "cross_track_rms_m": float(np.sqrt(np.mean(xtrack ** 2))),
                "cross_track_max_m": float(xtrack.max()),
            }
        out.append(item)
    return out


def _degrees(response: dict) -> dict:
    out = dict(response)
    for key in ("start", "target", "step", "steady_error", "held_max_error"):  # rad → deg
        if out.get(key) is not None:
            out[key] = math.degrees(out[key])
    return out


# --- built-in closed-loop maneuvers ----------------------------------------------------------
@dataclass(frozen=True)
class AssistedManeuver:
    name: str
    description: str
    duration_s: float  # the closed-loop segment's length (``--duration``)
    current_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    extra: dict = field(default_factory=dict)


SQUARE_4M = ((4.0, 0.0, 0.0), (4.0, 4.0, 0.0), (0.0, 4.0, 0.0), (0.0, 0.0, 0.0))

ASSISTED_MANEUVERS: dict[str, AssistedManeuver] = {m.name: m for m in (
    AssistedManeuver("heading-step", "closed loop: swimming straight at 0.2 m/s, a heading "
                     "step of 90° (heading hold, speed hold)", 40.0),
    AssistedManeuver("depth-step", "closed loop: swimming straight at 0.2 m/s, a depth step "
                     "of 1 m (depth hold, speed hold)", 150.0),
    AssistedManeuver("station-keep", "closed loop: hold x, y, ψ at rest against a 0.05 m/s "
                     "current from ahead", 150.0, (-0.05, 0.0, 0.0)),
    AssistedManeuver("auto-brake", "closed loop: swimming straight at 0.23 m/s, auto-brake "
                     "to stop 2 m ahead (min-time reversed wave), then hold", 20.0),
    AssistedManeuver("waypoints", "closed loop: a 4 m × 4 m square of waypoints at 0.2 m/s "
                     "(line-of-sight guidance; stop and turn at the corners)", 260.0),
)}


def assisted_scenario(name: str, duration_s: float | None = None, dt: float = 0.01,
                      chart: str = "ch4", params_file: str | None = None,
                      current: OceanCurrent | tuple | None = None, **setpoints):
    """A built-in closed-loop maneuver as a :class:`sim.runs.scenario.Scenario`; ``setpoints``
    override its set-points (heading_deg, depth_m, speed_m_s, stop_at_m, waypoints)."""

    spec = ASSISTED_MANEUVERS[name]
    duration = spec.duration_s if duration_s is None else float(duration_s)
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration must be > 0 s, got {duration!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(f"--dt must be > 0 s, got {dt!r}")
    if current is None:
        current = OceanCurrent(spec.current_m_s)
    elif not isinstance(current, OceanCurrent):
        current = parse_current(current)
    flat = FinCommand()
    speed = setpoints.pop("speed_m_s", None)

    def seg(label, mode, **values):
        return Segment(flat, duration, None, label, control=ControlSegment(mode, **values))

    # the swimming maneuvers start in steady straight running at their speed (the initial
    # state), so that the one segment is the response: ``--duration`` is its length
    initial = None
    if name == "heading-step":
        cruise = 0.2 if speed is None else speed
        initial = _cruising(cruise)
        segments = [seg("heading step", "heading_hold",
                        heading_deg=setpoints.pop("heading_deg", 90.0), speed_m_s=cruise)]
    elif name == "depth-step":
        cruise = 0.2 if speed is None else speed
        initial = _cruising(cruise)
        segments = [seg("depth step", "depth_hold", depth_m=setpoints.pop("depth_m", 1.0),
                        speed_m_s=cruise)]
    elif name == "station-keep":
        segments = [seg("station keeping", "station_keep",
                        heading_deg=setpoints.pop("heading_deg", None),
                        weathervane=setpoints.pop("weathervane", None))]
    elif name == "auto-brake":
        cruise = 0.23 if speed is None else speed
        initial = _cruising(cruise)
        segments = [seg("auto-brake", "auto_brake", stop_at_m=setpoints.pop("stop_at_m", 2.0),
                        speed_m_s=cruise)]
    else:  # waypoints
        cruise = 0.2 if speed is None else speed
        points = setpoints.pop("waypoints", SQUARE_4M)
        segments = [seg("waypoints", "waypoints", speed_m_s=cruise,
                        waypoints=tuple(tuple(p) for p in points))]
    if setpoints:
        raise InputError(f"maneuver {name}: set-points {sorted(setpoints)} do not apply")
    return Scenario(name, tuple(segments), dt, chart, params_file, initial_state=initial,
                    description=spec.description, current=current)


def _cruising(speed_m_s: float) -> tuple[float, ...]:
    state = [0.0] * N_STATE
    state[IU] = speed_m_s
    return tuple(state)


# --- robustness -----------------------------------------------------------------------------
PERTURBED = ("drag_x_kg_m", "drag_y_kg_m", "drag_z_kg_m", "roll_damping_kg_m2",
             "pitch_damping_kg_m2", "yaw_damping_kg_m2", "lift_yuv_kg_m", "lift_zuw_kg_m",
             "tail_lift_kg_m_deg", "added_mass_x_kg", "added_mass_y_kg", "added_mass_z_kg",
             "added_inertia_xx_kg_m2", "added_inertia_yy_kg_m2", "added_inertia_zz_kg_m2")


def perturbed_params(params, seed: int, low: float = 0.7, high: float = 1.3):
    """``params`` with every drag, lift and added-mass coefficient (``PERTURBED``) scaled by
    its own factor drawn uniformly from [low, high] with ``seed``; returns (params, factors)."""
    rng = np.random.default_rng(seed)
    factors = {name: float(rng.uniform(low, high)) for name in PERTURBED}
    values = {name: getattr(params, name) * f for name, f in factors.items()}
    return params.replace(source=f"perturbed: seed {seed}, x U({low:g}, {high:g})",
                          **values), factors
