"""Running a scenario (Chapter 4): in-process through the 6-DOF model (open loop, or stepped
with the autopilot where a segment holds a mode), against a lockstep vehicle, or on a board's
own clock -- and the thesis's built-in maneuvers (§3.3.1, §4.4.1-4.4.4) with the assisted ones.

The scenario as data (segments, files, the run's log and its summary) is
:mod:`sim.runs.scenario`; the closed-loop run is :mod:`sim.runs.assist`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.core.commands import FinCommand
from sim.core.errors import InputError
from sim.core.states import IR, IU
from sim.model import sixdof
from sim.model.charts import load_chart
from sim.model.envelope import DEFAULT
from sim.model.params import resolve_params
from sim.model.sixdof import N_COMMAND, N_STATE
from sim.runs.assist import ASSISTED_MANEUVERS, assisted_scenario, run_assisted
from sim.runs.scenario import (
    _EPS_T,
    RunCsvWriter,
    RunResult,
    Scenario,
    Segment,
    Until,
    advance_coefficients,
    check_scenario,
    needs_stepping,
)


@dataclass(frozen=True)
class ManeuverSpec:
    """A built-in maneuver's defaults (each can be overridden from the command line)."""

    name: str
    description: str
    right_hz: float
    left_hz: float
    center_deg: float = 0.0
    caudal_deg: float = 0.0
    duration_s: float = 60.0
    amplitude_deg: float = 45.0


def _assisted_specs() -> dict[str, ManeuverSpec]:
    """The closed-loop built-ins (sim.runs.assist), listed with the thesis's maneuvers; their fin
    columns are 0: the autopilot sets the fins."""

    return {m.name: ManeuverSpec(m.name, m.description, 0.0, 0.0, duration_s=m.duration_s)
            for m in ASSISTED_MANEUVERS.values()}


MANEUVERS: dict[str, ManeuverSpec] = {m.name: m for m in (
    ManeuverSpec("straight", "both fins 1 Hz, 45°: straight running", 1.0, 1.0),
    ManeuverSpec("turn-in-place", "+1 Hz right / −1 Hz left: turning at one point (§3.3.1)",
                 1.0, -1.0),
    ManeuverSpec("circle", "1 Hz right / 0.5 Hz left, 45°: the circle of §4.4.1 (Fig. 4.5)",
                 1.0, 0.5, duration_s=120.0),
    ManeuverSpec("vertical", "both fins 1 Hz, θc +30° (up: descends) — §4.4.2, Fig. 4.7",
                 1.0, 1.0, center_deg=30.0, duration_s=30.0),
    ManeuverSpec("spiral", "side fins only: 1 Hz right / 0.5 Hz left, θc +15° — §4.4.4, "
                 "Figs. 4.13-4.15", 1.0, 0.5, center_deg=15.0, duration_s=120.0),
    ManeuverSpec("spiral-caudal", "1 Hz right / 0.5 Hz left with the caudal fin at −15° "
                 "(§4.4.3, Fig. 4.9; the thesis's table of values is not in the text)",
                 1.0, 0.5, caudal_deg=-15.0, duration_s=120.0),
    ManeuverSpec("brake", "both fins 1 Hz for 30 s, reversed wave until u ≤ 0, then flat "
                 "(§3.3.1, Table 3.1)", 1.0, 1.0, duration_s=30.0),
    ManeuverSpec("brake-turn", "+1/−1 Hz turning for 30 s, reversed waves until r ≤ 0, then "
                 "flat (§3.3.1, Table 3.2)", 1.0, -1.0, duration_s=30.0),
)}


MANEUVERS.update(_assisted_specs())


def maneuver_names() -> list[str]:
    return list(MANEUVERS)


def builtin_scenario(name: str, right_hz: float | None = None, left_hz: float | None = None,
                     amplitude_deg: float | None = None, center_deg: float | None = None,
                     caudal_deg: float | None = None, bg_m: float | None = None,
                     duration_s: float | None = None, dt: float = 0.01,
                     brake_hz: float | None = None, chart: str = "ch4",
                     params_file: str | None = None) -> Scenario:
    """A built-in maneuver with any of its defaults overridden (None keeps the default)."""

    if name in ASSISTED_MANEUVERS:
        fin_options = {"--right-freq": right_hz, "--left-freq": left_hz, "--amplitude": amplitude_deg,
                       "--center": center_deg, "--caudal": caudal_deg, "--bg": bg_m,
                       "--brake-freq": brake_hz}
        given = [option for option, value in fin_options.items() if value is not None]
        if given:
            raise InputError(f"{given[0]}: maneuver {name} is closed loop, the autopilot sets "
                             "the fins")
        return assisted_scenario(name, duration_s, dt, chart, params_file)
    try:
        spec = MANEUVERS[name]
    except KeyError:
        raise InputError(f"unknown maneuver {name!r} (known: {', '.join(MANEUVERS)})") from None

    DEFAULT.check_dt(dt, "--dt")
    duration = DEFAULT.check_duration(spec.duration_s if duration_s is None else duration_s, dt,
                                      "--duration")
    right = spec.right_hz if right_hz is None else right_hz
    left = spec.left_hz if left_hz is None else left_hz
    command = FinCommand.differential(
        right, left, spec.amplitude_deg if amplitude_deg is None else amplitude_deg,
        spec.center_deg if center_deg is None else center_deg,
        caudal_deg=spec.caudal_deg if caudal_deg is None else caudal_deg, bg_m=bg_m)
    brakes = name in ("brake", "brake-turn")
    segments = [Segment(command, duration, label="run-up" if brakes else spec.name)]
    if brakes:
        if brake_hz is None:
            braking = command.with_freqs(-right, -left)
        else:  # brake frequency given as a magnitude: the reversed wave of each fin
            braking = command.with_freqs(-math.copysign(abs(brake_hz), right),
                                         -math.copysign(abs(brake_hz), left))
        until = (Until("u", "<=", 0.0) if name == "brake"
                 else Until("r", "<=" if right > left else ">=", 0.0))
        segments += [Segment(braking, 30.0, until, "brake"),
                     Segment(command.flat(), 10.0, label="flat")]
    return Scenario(spec.name, tuple(segments), dt, chart, params_file,
                    description=spec.description)


def run_scenario(scenario: Scenario, params=None, chart=None,
                 out: str | Path | None = None) -> RunResult:
    """Run every segment in order with fixed-step RK4: the compiled kernel for open-loop
    segments, :func:`sim.runs.assist.run_assisted` step by step for closed-loop ones (or a current
    that varies) -- both held to the same envelope first (:func:`check_scenario`: dt, every
    command, 24 h and 2·10⁶ steps) and both streaming their rows.

    ``out``: stream the time series to this CSV as it is computed (:class:`RunCsvWriter`),
    opened only once the scenario has passed its checks."""
    params, chart = _prepared(scenario, params, chart)
    return _streamed(out, _run_scenario, scenario, params, chart)


def _prepared(scenario: Scenario, params, chart):
    """The parameter set and chart a run uses, and the scenario checked against them: every
    runner calls this before it opens an output or sizes an array."""

    params = params if params is not None else resolve_params(scenario.params_file)
    check_scenario(scenario, params)
    chart = chart if chart is not None else load_chart(scenario.chart)
    return params, chart


def _streamed(out, run, *args) -> RunResult:
    """``run(*args, writer)`` with the writer committed on success and left partial on any
    exception (KeyboardInterrupt included)."""
    writer = RunCsvWriter(out) if out is not None else None
    try:
        result = run(*args, writer)
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    if writer is not None:
        writer.commit()
    return result


# steps per kernel call: a long segment is integrated in pieces so its rows reach the
# file (and the flush) while it runs
_CHUNK_STEPS = 20_000


class _RunLog:
    """A run's preallocated log: rows of time, state, command, fin forces and segment."""

    def __init__(self, capacity: int):
        self.states = np.zeros((capacity, N_STATE))
        self.forces = np.zeros((capacity, 4))
        self.commands = np.zeros((capacity, N_COMMAND))
        self.times = np.zeros(capacity)
        self.segment = np.full(capacity, -1, dtype=np.int64)
        self.row = 0

    def stream(self, writer: RunCsvWriter | None, upto: int | None = None) -> None:
        if writer is not None:
            writer.rows(self.times, self.states, self.commands, self.forces, self.segment,
                        self.row if upto is None else upto)

    def result(self, scenario, chart, params, segment_times, wall) -> RunResult:
        n = self.row
        return RunResult(scenario, chart.name, params.preset, self.times[:n].copy(),
                         self.states[:n].copy(), self.commands[:n].copy(),
                         self.forces[:n].copy(), self.segment[:n].copy(), segment_times, wall)


def _run_scenario(scenario: Scenario, params, chart, writer: RunCsvWriter | None) -> RunResult:
    """One scenario, already checked (:func:`_prepared`), its rows streamed to ``writer``."""

    if needs_stepping(scenario):  # closed-loop segments or a varying current
        return run_assisted(scenario, params, chart,
                            on_rows=writer.rows if writer is not None else None)
    p = sixdof.pack_params(params, chart)
    if scenario.current is not None:
        sixdof.set_current(p, scenario.current.velocity_m_s)
    capacity = 2  # initial row + a possible refined stop row per segment
    for seg in scenario.segments:
        capacity += int(math.floor(seg.duration_s / scenario.dt + _EPS_T)) // scenario.log_every + 2
    log = _RunLog(capacity)
    state = np.zeros(sixdof.N_STATE)
    if scenario.initial_state is not None:
        state[:] = scenario.initial_state
    log.states[0] = state
    command_vec = sixdof.pack_command(scenario.segments[0].command, params)
    sixdof.fin_forces_into(state, command_vec, p, log.forces[0])
    log.commands[0] = command_vec
    log.row = 1
    clock = 0.0
    segment_times = []
    started = time.perf_counter()
    for index, seg in enumerate(scenario.segments):
        sixdof.pack_command(seg.command, params, out=command_vec)
        step_time, stopped = _integrate_segment(seg, index, state, command_vec, p, scenario.dt,
                                                scenario.log_every, clock, log, writer)
        segment_times.append({
            "label": seg.label or f"segment {index + 1}",
            "start_s": clock, "end_s": clock + step_time, "duration_s": step_time,
            "until": str(seg.until) if seg.until else None,
            "stopped_by_condition": stopped if seg.until else None,
        })
        clock += step_time
        log.stream(writer)
    wall = time.perf_counter() - started
    chart.check_range(advance_coefficients(log.states[:log.row], log.commands[:log.row], params),
                      scenario.name)
    return log.result(scenario, chart, params, segment_times, wall)


def _integrate_segment(seg: Segment, index: int, state, command_vec, p, dt: float, every: int,
                       clock: float, log: _RunLog, writer) -> tuple[float, bool]:
    """One segment from ``state`` (advanced in place), logged every ``every`` steps, in
    kernel calls of at most :data:`_CHUNK_STEPS` (rows reach the file while it runs); an
    ``until`` stop is located inside its step.  Returns (the segment's time, stopped)."""

    n_full = int(math.floor(seg.duration_s / dt + _EPS_T))
    remainder = seg.duration_s - n_full * dt
    stop_kind, stop_value = (seg.until.kernel_args() if seg.until is not None
                             else (sixdof.STOP_NONE, 0.0))
    if seg.until is not None and sixdof.stop_margin(state, stop_kind, stop_value) <= 0.0:
        return 0.0, True  # already met: the segment is empty
    previous = np.zeros(sixdof.N_STATE)
    stopped = False
    taken = 0
    chunk = max(every, _CHUNK_STEPS // every * every)  # whole logging periods
    while True:
        n = min(chunk, n_full - taken)
        got = sixdof.integrate(state, command_vec, p, dt, n, stop_kind, stop_value,
                               log.states, log.forces, log.row, every, previous)
        logged = got // every
        row = log.row
        for k in range(logged):
            log.times[row + k] = clock + (taken + (k + 1) * every) * dt
        log.commands[row:row + logged] = command_vec
        log.segment[row:row + logged] = index
        log.row += logged
        taken += got
        if got < n or taken >= n_full:
            break
        log.stream(writer, log.row - 1)  # the last row may still become a located stop
    step_time = taken * dt
    if seg.until is not None and sixdof.stop_margin(state, stop_kind, stop_value) <= 0.0:
        stopped = True
        h, _ = sixdof.locate_stop(previous, command_vec, p, dt, stop_kind, stop_value, out=state)
        step_time = (taken - 1) * dt + h
        if taken % every == 0:
            log.row -= 1  # replace the logged overshooting row by the located stop
    elif remainder > _EPS_T * dt:
        previous[:] = state
        sixdof.rk4_step(previous, command_vec, p, remainder, state, np.empty((5, sixdof.N_STATE)))
        step_time += remainder
        if seg.until is not None and sixdof.stop_margin(state, stop_kind, stop_value) <= 0:
            stopped = True
            h, _ = sixdof.locate_stop(previous, command_vec, p, remainder, stop_kind,
                                      stop_value, out=state)
            step_time += h - remainder
    if step_time > (taken // every) * every * dt + _EPS_T or stopped:
        row = log.row
        log.states[row] = state
        sixdof.fin_forces_into(state, command_vec, p, log.forces[row])
        log.times[row] = clock + step_time
        log.commands[row] = command_vec
        log.segment[row] = index
        log.row += 1
    return step_time, stopped


def run_scenario_on_vehicle(scenario: Scenario, vehicle, params=None, chart=None,
                            out: str | Path | None = None) -> RunResult:
    """:func:`_run_on_vehicle`, streaming the rows to ``out`` as they arrive (the scenario
    checked before ``out`` is opened)."""
    if any(seg.control is not None for seg in scenario.segments):
        raise InputError("closed-loop segments (mode = ...) run on the in-process model only "
                         "for now: leave out --target")
    if scenario.current is not None and not scenario.current.zero:
        raise InputError("a target has its own water: remove current to run this scenario on it")
    if scenario.initial_state is not None:
        raise InputError("a vehicle starts at rest at the origin: remove initial_state to run "
                         "this scenario on a target")
    dt = float(vehicle.dt)
    if abs(dt - scenario.dt) > 1e-12:
        raise InputError(f"the vehicle steps {dt:g} s, the scenario {scenario.dt:g} s")
    params, chart = _prepared(scenario, params, chart)
    return _streamed(out, _run_on_vehicle, scenario, vehicle, params, chart)


def _run_on_vehicle(scenario: Scenario, vehicle, params, chart,
                    writer: RunCsvWriter | None) -> RunResult:
    """The same command schedule sent to a vehicle (``protocols.client.vehicle``: the in-process
    model, the board emulator or the board), logged from its telemetry.

    Each segment's command is held for its duration in whole steps of ``vehicle.dt``; an
    ``until`` condition is checked on the telemetry after every step (no sub-step refinement:
    the wire knows only whole steps).  Fin forces are not telemetered, so their columns are
    NaN rather than invented."""

    dt = float(vehicle.dt)
    capacity = 1 + sum(int(math.ceil(seg.duration_s / dt - _EPS_T)) for seg in scenario.segments)
    states = np.zeros((capacity, sixdof.N_STATE))
    commands = np.zeros((capacity, sixdof.N_COMMAND))
    times = np.zeros(capacity)
    seg_index = np.full(capacity, -1, dtype=np.int64)
    forces = np.full((capacity, 4), np.nan)
    vehicle.reboot()
    arrays = (times, states, commands, seg_index, forces)
    if not vehicle.clock().steppable:  # a board on its own clock: paced, what it measures
        return _run_on_own_clock(scenario, vehicle, params, chart, writer, arrays)
    vehicle.arm()
    return _drive_segments(scenario, vehicle, params, chart, writer, arrays,
                           vehicle.advance(0), lambda: vehicle.advance(1))


def _drive_segments(scenario: Scenario, vehicle, params, chart, writer, arrays, first_state,
                    next_state) -> RunResult:
    """Each segment's command held for its duration in whole steps of ``vehicle.dt``;
    ``next_state()`` gives the state after one more step (lockstep: the board's; on its own
    clock: the estimate once a step has passed on the wall clock, NaN where unknown); an
    ``until`` is checked on it after every step (never on an unknown value)."""

    times, states, commands, seg_index, forces = arrays
    dt = float(vehicle.dt)
    states[0] = first_state
    row, clock, segment_times = 1, 0.0, []
    started = time.perf_counter()

    def reached(stop_kind, stop_value) -> bool:
        return sixdof.stop_margin(np.nan_to_num(states[row - 1]), stop_kind, stop_value) <= 0.0

    for index, seg in enumerate(scenario.segments):
        vehicle.set_command(seg.command)
        command_vec = sixdof.pack_command(seg.command, params)
        stop_kind, stop_value = (seg.until.kernel_args() if seg.until is not None
                                 else (sixdof.STOP_NONE, 0.0))
        steps = int(math.ceil(seg.duration_s / dt - _EPS_T))
        stopped = seg.until is not None and reached(stop_kind, stop_value)
        taken = 0
        while not stopped and taken < steps:
            states[row] = next_state()
            taken += 1
            times[row] = clock + taken * dt
            commands[row] = command_vec
            seg_index[row] = index
            row += 1
            stopped = seg.until is not None and reached(stop_kind, stop_value)
            if writer is not None:
                writer.rows(times, states, commands, forces, seg_index, row)
        segment_times.append({
            "label": seg.label or f"segment {index + 1}",
            "start_s": clock, "end_s": clock + taken * dt, "duration_s": taken * dt,
            "until": str(seg.until) if seg.until else None,
            "stopped_by_condition": stopped if seg.until else None,
        })
        clock += taken * dt
    vehicle.all_stop()
    wall = time.perf_counter() - started
    return RunResult(scenario, chart.name, params.preset, times[:row].copy(), states[:row].copy(),
                     commands[:row].copy(), forces[:row].copy(), seg_index[:row].copy(),
                     segment_times, wall)


def _run_on_own_clock(scenario: Scenario, vehicle, params, chart, writer, arrays,
                      clock=time.monotonic, sleep=time.sleep) -> RunResult:
    """:func:`_run_on_vehicle` on a board's own clock (``board serve``, ``board emulate
    --sensors sim``): each segment's command held for its duration on the wall clock, a row
    every ``dt`` from the board's estimate (``vehicle.estimate()``, ``sim.model.estimation``) --
    unknown components empty (NaN), never zero.  An ``until`` needs its variable known (an
    IMU gives r; u is the model-aided estimate): on a board that cannot tell, the run is
    refused before anything moves."""

    dt = float(vehicle.dt)
    deadline = clock() + 1.5  # after the reboot: the sensors' first frames
    est = vehicle.estimate()
    while not est.fresh("attitude") and clock() < deadline:
        sleep(0.05)
        est = vehicle.estimate()
    for index, seg in enumerate(scenario.segments):
        if seg.until is not None:
            kind, _ = seg.until.kernel_args()
            i = IU if kind in (sixdof.STOP_U_BELOW, sixdof.STOP_U_ABOVE) else IR
            if not est.valid(i):
                raise InputError(
                    f"segment {index + 1}: until {seg.until} needs "
                    f"{'the surge speed' if i == IU else 'the yaw rate'}, which the board does "
                    "not measure (no IMU): give the segment a duration instead")
    vehicle.arm()
    due = [clock()]

    def next_state():
        due[0] += dt
        wait = due[0] - clock()
        if wait > 0:
            sleep(wait)
        return vehicle.estimate().state_or_nan()

    return _drive_segments(scenario, vehicle, params, chart, writer, arrays,
                           est.state_or_nan(), next_state)
