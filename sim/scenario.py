"""Maneuvers as data: timed fin-command segments run through the 6-DOF model (Chapter 4).

A scenario is a list of segments, each holding one :class:`~sim.commands.FinCommand` for a
fixed time or until a condition holds ("brake at −1 Hz until u ≤ 0").  The built-ins are the
thesis's maneuvers: straight running, turning in place (§3.3.1), the circle of §4.4.1
(1 Hz right / 0.5 Hz left, 45°), the vertical motion of §4.4.2 (θc ±30°), the spirals of
§4.4.3 (caudal fin) and §4.4.4 (side fins only, θc +15°) and the brake of §3.3.1.

Scenario file (TOML; angles in degrees, rates in deg/s, everything else SI)::

    name = "brake"                 # optional
    description = "..."            # optional
    dt = 0.01                      # RK4 step [s], > 0 (default 0.01)
    chart = "ch4"                  # optional: preset name or chart file
    params = "my_params.toml"      # optional: parameter file (relative to this file)
    log_every = 1                  # keep every n-th step in the log (default 1)

    [initial]                      # optional start state; any of X Y Z [m], phi theta psi
    u = 0.0                        # [deg], u v w [m/s], p q r [deg/s]

    [[segment]]                    # segments run in file order
    start = 0.0                    # optional [s]: must be where the previous one ended
    duration = 30.0                # or end = 30.0; > 0
    freq_hz = 1.0                  # both fins; or right = { freq_hz = 1.0, ... }, left = {...}
    amplitude_deg = 45.0           # both fins (θmax)
    center_deg = 0.0               # both fins (θc)
    caudal_deg = 0.0               # caudal fin angle (Eq. 4.19's ang)
    bg_m = 0.003                   # BG set-point
    label = "run-up"

    [[segment]]
    until = "u <= 0"               # stop condition: u [m/s] or r [deg/s], <= or >=
    max_duration = 20.0            # [s]: the segment ends here if the condition never holds
    freq_hz = -1.0

    [[segment]]
    duration = 10.0
    freq_hz = 0.0

A segment starts from the previous segment's command and changes only what it names.  The
stop of an ``until`` segment is located inside the last step by root finding on the RK4 map.
Errors (unknown key, unordered/overlapping/gapped segments, non-positive durations, dt ≤ 0,
non-finite numbers) raise :class:`~sim.errors.InputError` naming the file and the key.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .commands import COMMAND_COLUMNS, FinCommand, FinWave
from .errors import InputError, read_toml
from .states import ANGULAR, STATE_COLUMNS, STATE_NAMES

_EPS_T = 1e-9  # s: tolerance when comparing segment boundaries written in a file

STATE_FILE_KEYS = STATE_NAMES
_ANGULAR = ANGULAR  # degrees (rates deg/s) in files and CSV
CSV_STATE_COLUMNS = STATE_COLUMNS
CSV_COMMAND_COLUMNS = COMMAND_COLUMNS
CSV_FORCE_COLUMNS = ("right_fx_n", "right_fy_n", "left_fx_n", "left_fy_n")
CSV_COLUMNS = ("time_s",) + CSV_STATE_COLUMNS + CSV_COMMAND_COLUMNS + CSV_FORCE_COLUMNS + ("segment",)

_UNTIL_RE = re.compile(r"^\s*(u|r)\s*(<=|>=)\s*([-+0-9.eE]+)\s*$")


@dataclass(frozen=True)
class Until:
    """A stop condition: ``u <= 0`` (m/s) or ``r >= -5`` (deg/s)."""

    variable: str  # "u" or "r"
    op: str  # "<=" or ">="
    value: float  # in the file's units (m/s for u, deg/s for r)

    @classmethod
    def parse(cls, text: str, where: str) -> Until:
        match = _UNTIL_RE.match(text) if isinstance(text, str) else None
        if not match:
            raise InputError(f"{where} must look like 'u <= 0' or 'r >= 0' "
                             f"(u in m/s, r in deg/s), got {text!r}")
        value = float(match.group(3))
        if not math.isfinite(value):
            raise InputError(f"{where} must compare with a finite number, got {text!r}")
        return cls(match.group(1), match.group(2), value)

    def kernel_args(self) -> tuple[int, float]:
        from . import sixdof

        kind = {("u", "<="): sixdof.STOP_U_BELOW, ("u", ">="): sixdof.STOP_U_ABOVE,
                ("r", "<="): sixdof.STOP_R_BELOW, ("r", ">="): sixdof.STOP_R_ABOVE}
        value = math.radians(self.value) if self.variable == "r" else self.value
        return kind[(self.variable, self.op)], value

    def __str__(self) -> str:
        return f"{self.variable} {self.op} {self.value:g}"


@dataclass(frozen=True)
class Segment:
    """One command held for ``duration_s`` or, with ``until``, until the condition holds
    (``duration_s`` is then the longest it may last)."""

    command: FinCommand
    duration_s: float
    until: Until | None = None
    label: str = ""
    control: Any = None  # sim.assist.ControlSegment: a closed-loop mode and its set-points


@dataclass(frozen=True)
class Scenario:
    name: str
    segments: tuple[Segment, ...]
    dt: float = 0.01
    chart: str = "ch4"
    params_file: str | None = None
    initial_state: tuple[float, ...] | None = None  # SI, sixdof.STATE_NAMES order
    log_every: int = 1
    description: str = ""
    current: Any = None  # sim.current.OceanCurrent (None: still water)

    @property
    def max_duration_s(self) -> float:
        return sum(seg.duration_s for seg in self.segments)


# --- file parsing -------------------------------------------------------------------------
_TOP_KEYS = {"name", "description", "dt", "chart", "params", "log_every", "initial", "segment",
             "current"}
_SEGMENT_KEYS = {"start", "end", "duration", "until", "max_duration", "label", "freq_hz",
                 "amplitude_deg", "center_deg", "caudal_deg", "bg_m", "right", "left",
                 # closed-loop segments (sim.assist): a mode and its set-points
                 "mode", "heading_deg", "depth_m", "speed_m_s", "stop_at_m", "waypoints",
                 "position_xy", "weathervane"}
_WAVE_KEYS = {"freq_hz", "amplitude_deg", "center_deg", "wave_number"}


def _number(value: Any, where: str, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{where} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{where} must be finite, got {value!r}")
    if positive and value <= 0:
        raise InputError(f"{where} must be > 0, got {value!r}")
    if nonnegative and value < 0:
        raise InputError(f"{where} must be >= 0, got {value!r}")
    return value


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise InputError(f"{where} must be a string, got {value!r}")
    return value


def _unknown(keys, allowed, where: str) -> None:
    extra = sorted(set(keys) - allowed)
    if extra:
        raise InputError(f"{where}: unknown key {extra[0]!r} (known: {', '.join(sorted(allowed))})")


def _wave(base: FinWave, table: dict, where: str) -> FinWave:
    _unknown(table, _WAVE_KEYS, where)
    changes = {key: _number(value, f"{where}.{key}") for key, value in table.items()}
    return replace(base, **changes)


def scenario_from_mapping(data: dict, where: str, base_dir: Path | None = None) -> Scenario:
    """Build a :class:`Scenario` from parsed TOML; ``where`` names the file in errors."""
    _unknown(data, _TOP_KEYS, where)
    dt = _number(data.get("dt", 0.01), f"{where}: dt", positive=True)
    log_every = data.get("log_every", 1)
    if isinstance(log_every, bool) or not isinstance(log_every, int) or log_every < 1:
        raise InputError(f"{where}: log_every must be an integer >= 1, got {log_every!r}")
    chart = _string(data.get("chart", "ch4"), f"{where}: chart")
    if chart not in ("ch3", "ch4") and base_dir is not None and not Path(chart).is_absolute():
        chart = str(base_dir / chart)
    params_file = data.get("params")
    if params_file is not None:
        params_file = _string(params_file, f"{where}: params")
        if base_dir is not None and not Path(params_file).is_absolute():
            params_file = str(base_dir / params_file)
    initial = _initial_state(data, where)
    raw_segments = data.get("segment")
    if not isinstance(raw_segments, list) or not raw_segments:
        raise InputError(f"{where}: segment: a scenario needs at least one [[segment]]")
    segments: list[Segment] = []
    command = FinCommand()
    clock: float | None = 0.0  # where the previous segment ended (None: decided at run time)
    for index, raw in enumerate(raw_segments):
        key = f"{where}: segment[{index + 1}]"
        if not isinstance(raw, dict):
            raise InputError(f"{key} must be a table")
        _unknown(raw, _SEGMENT_KEYS, key)
        from .assist import control_from_mapping

        control = control_from_mapping(raw, key)
        duration, until = _segment_timing(raw, key, clock)
        command = _segment_command(raw, key, command)
        label = _string(raw.get("label", ""), f"{key}.label")
        segments.append(Segment(command, duration, until, label, control=control))
        clock = None if (until is not None or clock is None) else clock + duration
    name = _string(data.get("name", Path(where).stem), f"{where}: name")
    description = _string(data.get("description", ""), f"{where}: description")
    current = None
    if "current" in data:
        from .current import current_from_mapping

        current = current_from_mapping(data["current"], f"{where}: current")
    return Scenario(name, tuple(segments), dt, chart, params_file, initial, log_every, description,
                    current)


def _initial_state(data: dict, where: str) -> tuple | None:
    """The ``[initial]`` table as a state tuple (angles given in degrees), or None."""
    if "initial" not in data:
        return None
    table = data["initial"]
    if not isinstance(table, dict):
        raise InputError(f"{where}: initial must be a table of state values")
    _unknown(table, set(STATE_FILE_KEYS), f"{where}: initial")
    values = []
    for key in STATE_FILE_KEYS:
        value = _number(table.get(key, 0.0), f"{where}: initial.{key}")
        values.append(math.radians(value) if key in _ANGULAR else value)
    return tuple(values)


def _segment_timing(raw: dict, key: str, clock: float | None) -> tuple[float | None, Until | None]:
    """(duration, until) of a segment from its start/duration/end/until/max_duration keys,
    checked against where the previous segment ended (``clock``; None: at run time)."""
    start = _number(raw["start"], f"{key}.start", nonnegative=True) if "start" in raw else None
    if start is not None:
        if clock is None:
            raise InputError(f"{key}.start: the previous segment ends when its 'until' holds, "
                             "so this segment cannot have a fixed start")
        if start < clock - _EPS_T:
            raise InputError(f"{key}.start = {start:g} s overlaps the previous segment "
                             f"(which ends at {clock:g} s): segments must be in time order")
        if start > clock + _EPS_T:
            raise InputError(f"{key}.start = {start:g} s leaves a gap after {clock:g} s "
                             "(add a segment for it)")
    until = Until.parse(raw["until"], f"{key}.until") if "until" in raw else None
    if until is not None:
        for bad in ("duration", "end"):
            if bad in raw:
                raise InputError(f"{key}.{bad}: an 'until' segment takes max_duration instead")
        if "max_duration" not in raw:
            raise InputError(f"{key}.max_duration: an 'until' segment needs a time limit")
        duration = _number(raw["max_duration"], f"{key}.max_duration", positive=True)
    else:
        if "max_duration" in raw:
            raise InputError(f"{key}.max_duration is only for 'until' segments")
        duration = None
        if "duration" in raw:
            duration = _number(raw["duration"], f"{key}.duration", positive=True)
        if "end" in raw:
            end = _number(raw["end"], f"{key}.end")
            begin = start if start is not None else clock
            if begin is None:
                raise InputError(f"{key}.end: the start of this segment is decided at run "
                                 "time; give a duration")
            if end <= begin:
                raise InputError(f"{key}.end = {end:g} s is not after its start {begin:g} s")
            if duration is not None and abs(begin + duration - end) > _EPS_T:
                raise InputError(f"{key}.end disagrees with start + duration")
            duration = end - begin
        if duration is None:
            raise InputError(f"{key}.duration: give duration, end or until")
    return duration, until


def _segment_command(raw: dict, key: str, previous: FinCommand) -> FinCommand:
    """The segment's fin command: the previous one with the keys it sets changed (both fins,
    then right/left tables, caudal angle, BG)."""
    command = previous
    both = {k: raw[k] for k in ("freq_hz", "amplitude_deg", "center_deg") if k in raw}
    right = _wave(command.right, both, key)
    left = _wave(command.left, both, key)
    for side in ("right", "left"):
        if side in raw:
            if not isinstance(raw[side], dict):
                raise InputError(f"{key}.{side} must be a table like {{ freq_hz = 1.0 }}")
            if side == "right":
                right = _wave(right, raw[side], f"{key}.{side}")
            else:
                left = _wave(left, raw[side], f"{key}.{side}")
    caudal = (_number(raw["caudal_deg"], f"{key}.caudal_deg") if "caudal_deg" in raw
              else command.caudal_deg)
    bg = _number(raw["bg_m"], f"{key}.bg_m", nonnegative=True) if "bg_m" in raw else command.bg_m
    return FinCommand(right=right, left=left, caudal_deg=caudal, bg_m=bg)


def load_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    return scenario_from_mapping(read_toml(path, "scenario file"), str(path), path.parent)


# --- built-in maneuvers -------------------------------------------------------------------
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


def _assisted_specs() -> dict[str, ManeuverSpec]:
    """The closed-loop built-ins (sim.assist), listed with the thesis's maneuvers; their fin
    columns are 0: the autopilot sets the fins."""
    from .assist import ASSISTED_MANEUVERS

    return {m.name: ManeuverSpec(m.name, m.description, 0.0, 0.0, duration_s=m.duration_s)
            for m in ASSISTED_MANEUVERS.values()}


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
    from .assist import ASSISTED_MANEUVERS, assisted_scenario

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
    from .envelope import DEFAULT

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


# --- running ------------------------------------------------------------------------------
@dataclass
class RunResult:
    """A run's preallocated log (trimmed to the rows written) and its segments' times."""

    scenario: Scenario
    chart_name: str
    params_preset: str
    time_s: np.ndarray
    states: np.ndarray  # (n, 12) SI
    commands: np.ndarray  # (n, 8) SI (radians)
    forces: np.ndarray  # (n, 4) N
    segment: np.ndarray  # (n,) 0-based segment index; row 0 is the initial state (-1)
    segment_times: list[dict] = field(default_factory=list)
    wall_time_s: float = 0.0

    def summary(self) -> dict:
        return summarize(self)

    def write_csv(self, path: str | Path) -> None:
        write_csv(self, path)


def check_scenario(scenario: Scenario, params) -> Scenario:
    """Hold a scenario against the command envelope of ``params`` (:mod:`sim.envelope`):
    every segment's command, the time step, each segment's and the whole run's length.
    Called by every runner, so a file, a built-in and a sweep are refused alike."""
    from .envelope import envelope_for

    envelope = envelope_for(params)
    envelope.check_dt(scenario.dt, f"{scenario.name}: dt")
    for index, seg in enumerate(scenario.segments):
        where = f"{scenario.name}: segment {index + 1}" + (f" ({seg.label})" if seg.label else "")
        envelope.check_command(seg.command, where)
        envelope.check_duration(seg.duration_s, name=f"{where}: duration")
    envelope.check_duration(scenario.max_duration_s, scenario.dt, f"{scenario.name}: run length")
    return scenario


def run_scenario(scenario: Scenario, params=None, chart=None,
                 out: str | Path | None = None) -> RunResult:
    """Run every segment in order with fixed-step RK4: the compiled kernel for open-loop
    segments, :func:`sim.assist.run_assisted` step by step for closed-loop ones (or a current
    that varies) -- both held to the same envelope first (:func:`check_scenario`: dt, every
    command, 24 h and 2·10⁶ steps) and both streaming their rows.

    ``out``: stream the time series to this CSV as it is computed (:class:`RunCsvWriter`),
    opened only once the scenario has passed its checks."""
    params, chart = _prepared(scenario, params, chart)
    return _streamed(out, _run_scenario, scenario, params, chart)


def _prepared(scenario: Scenario, params, chart):
    """The parameter set and chart a run uses, and the scenario checked against them: every
    runner calls this before it opens an output or sizes an array."""
    from .charts import load_chart
    from .params import resolve_params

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
        from .sixdof import N_COMMAND, N_STATE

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
    from . import sixdof
    from .assist import needs_stepping, run_assisted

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
    from . import sixdof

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


def advance_coefficients(states: np.ndarray, commands: np.ndarray, params) -> np.ndarray:
    """Every fin's J = (u ± l0 r)/(N fL) (Eq. 4.21) over a run's rows with a moving fin."""
    from .sixdof import C_NL, C_NR, IR, IU

    lever = params.fin_lever_arm_m
    out = []
    for n, sign in ((commands[:, C_NR], 1.0), (commands[:, C_NL], -1.0)):
        moving = n != 0.0
        u_local = states[moving, IU] + sign * lever * states[moving, IR]
        out.append(u_local / (n[moving] * params.fin_length_m))
    return np.concatenate(out)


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
    """The same command schedule sent to a vehicle (``protocols.vehicle``: the in-process
    model, the board emulator or the board), logged from its telemetry.

    Each segment's command is held for its duration in whole steps of ``vehicle.dt``; an
    ``until`` condition is checked on the telemetry after every step (no sub-step refinement:
    the wire knows only whole steps).  Fin forces are not telemetered, so their columns are
    NaN rather than invented."""
    from . import sixdof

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
    from . import sixdof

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
    every ``dt`` from the board's estimate (``vehicle.estimate()``, ``sim.estimation``) --
    unknown components empty (NaN), never zero.  An ``until`` needs its variable known (an
    IMU gives r; u is the model-aided estimate): on a board that cannot tell, the run is
    refused before anything moves."""
    from . import sixdof
    from .states import IR, IU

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


# --- summaries ----------------------------------------------------------------------------
def fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle through points (Kåsa's algebraic fit): (x0, y0, radius)."""
    a = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(a, x * x + y * y, rcond=None)
    x0, y0, c = sol
    return float(x0), float(y0), float(math.sqrt(max(c + x0 * x0 + y0 * y0, 0.0)))


def last_revolution(time_s: np.ndarray, heading_rad: np.ndarray) -> slice | None:
    """Rows covering the final full turn of the heading, or None if it never turned 360°."""
    turned = np.abs(heading_rad[-1] - heading_rad)
    full = np.nonzero(turned >= 2 * math.pi)[0]
    if full.size == 0:
        return None
    return slice(int(full[-1]), len(time_s))


def steady_window(time_s: np.ndarray, seconds: float = 10.0) -> slice:
    """The last ``seconds`` of a run (the last quarter of a shorter one)."""
    span = min(seconds, 0.25 * (time_s[-1] - time_s[0]))
    return slice(int(np.searchsorted(time_s, time_s[-1] - span)), len(time_s))


def summarize(result: RunResult) -> dict:
    from .sixdof import IPSI, IU, IW, IX, IY, IZ, STATE_NAMES

    t = result.time_s
    s = result.states
    final = {column: float(math.degrees(v)) if name in _ANGULAR else float(v)
             for column, name, v in zip(CSV_STATE_COLUMNS, STATE_NAMES, s[-1], strict=False)}
    window = steady_window(t)
    speed = np.linalg.norm(s[window, IU:IW + 1], axis=1)
    depth_rate = None
    if t[window].size >= 2 and t[window][-1] > t[window][0]:
        depth_rate = float(np.polyfit(t[window], s[window, IZ], 1)[0])
    diameter = None
    centre = None
    revolution = last_revolution(t, s[:, IPSI])
    if revolution is not None:
        x0, y0, radius = fit_circle(s[revolution, IX], s[revolution, IY])
        diameter = 2 * radius
        centre = [x0, y0]
    return {
        "scenario": result.scenario.name,
        "chart": result.chart_name,
        "params": result.scenario.params_file or result.params_preset,
        "dt_s": result.scenario.dt,
        "duration_s": float(t[-1]),
        "rows": int(t.size),
        "final_state": final,
        "steady_speed_m_s": float(np.mean(speed)),
        "turning_diameter_m": diameter,
        "turning_centre_m": centre,
        "depth_rate_m_s": depth_rate,
        "segments": result.segment_times,
        "wall_time_s": result.wall_time_s,
        **({"current": result.scenario.current.to_dict()}
           if getattr(result.scenario, "current", None) is not None else {}),
        **({"assist": result.assist} if getattr(result, "assist", None) else {}),
    }


def _columns(times, states, commands, forces, segment) -> dict[str, np.ndarray]:
    from .sixdof import C_AMP_L, C_AMP_R, C_CAUDAL, C_CEN_L, C_CEN_R, STATE_NAMES

    columns = {"time_s": times}
    for i, (column, name) in enumerate(zip(CSV_STATE_COLUMNS, STATE_NAMES, strict=False)):
        values = states[:, i]
        columns[column] = np.degrees(values) if name in _ANGULAR else values
    in_degrees = {C_AMP_R, C_CEN_R, C_AMP_L, C_CEN_L, C_CAUDAL}
    for i, column in enumerate(CSV_COMMAND_COLUMNS):
        values = commands[:, i]
        columns[column] = np.degrees(values) if i in in_degrees else values
    for i, column in enumerate(CSV_FORCE_COLUMNS):
        columns[column] = forces[:, i]
    columns["segment"] = segment + 1  # 1-based as in the file; 0 = the initial row
    return columns


def run_columns(result: RunResult) -> dict[str, np.ndarray]:
    """The log as named columns in file units (what :func:`read_csv` gives back)."""
    return _columns(result.time_s, result.states, result.commands, result.forces, result.segment)


_CSV_FORMAT = ["%.6f"] + ["%.9g"] * (len(CSV_COLUMNS) - 2) + ["%d"]


class RunCsvWriter:
    """A run's time series streamed to CSV as it is computed (:class:`sim.resultfile.
    StreamedFile`: ``PATH.partial``, flushed every second, renamed to ``PATH`` with an end
    line when the run finishes; an interrupted run never replaces an earlier ``PATH``)."""

    def __init__(self, path: str | Path):
        from .resultfile import StreamedFile

        self.file = StreamedFile(path)
        self.file.write(",".join(CSV_COLUMNS) + "\n")
        self.written = 0

    def rows(self, times, states, commands, forces, segment, upto: int) -> None:
        """Write the rows from the last written one up to (not including) ``upto``."""
        a = self.written
        if upto <= a:
            return
        columns = _columns(times[a:upto], states[a:upto], commands[a:upto], forces[a:upto],
                           segment[a:upto])
        np.savetxt(self.file.stream, np.column_stack([columns[n] for n in CSV_COLUMNS]),
                   delimiter=",", fmt=_CSV_FORMAT)
        self.file.tick()
        self.written = upto

    def commit(self) -> None:
        self.file.commit()

    def abort(self) -> None:
        self.file.abort()


def write_csv(result: RunResult, path: str | Path) -> None:
    """The time series: time, states (angles in deg), commands (deg), fin forces, segment."""
    writer = RunCsvWriter(path)
    try:
        writer.rows(result.time_s, result.states, result.commands, result.forces,
                    result.segment, len(result.time_s))
    except BaseException:
        writer.abort()
        raise
    writer.commit()


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """A run written by :func:`write_csv`, as columns (errors name the file)."""
    import io

    from .resultfile import read_text, require_complete

    path = Path(path)
    text = read_text(path, "run file")
    header = text.split("\n", 1)[0].strip().split(",")
    missing = [c for c in ("time_s", "X_m", "Y_m", "Z_m", "psi_deg") if c not in header]
    if missing:
        raise InputError(f"{path}: not a squidctl run CSV (no column {missing[0]!r})")
    text = require_complete(path, text, "run CSV")
    # Numeric columns we know; others (a teleop log's pressed keys) are carried, not parsed.
    known = [i for i, name in enumerate(header) if name in CSV_COLUMNS or name == "armed"]
    try:
        data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2, usecols=known)
    except ValueError as exc:
        raise InputError(f"{path}: malformed run CSV ({exc})") from None
    if data.shape[0] == 0:
        raise InputError(f"{path}: malformed run CSV (no rows)")
    return {header[i]: data[:, k] for k, i in enumerate(known)}
