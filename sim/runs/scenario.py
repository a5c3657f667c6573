"""Maneuvers as data: timed fin-command segments run through the 6-DOF model (Chapter 4).

A scenario is a list of segments, each holding one :class:`~sim.core.commands.FinCommand` for a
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
non-finite numbers) raise :class:`~sim.core.errors.InputError` naming the file and the key.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sim.control.autopilot import MODES
from sim.core.commands import COMMAND_COLUMNS, FinCommand, FinWave
from sim.core.errors import InputError
from sim.core.resultfile import StreamedFile, read_text, read_toml, require_complete
from sim.core.states import ANGULAR, IPSI, IR, IU, IW, IX, IY, IZ, STATE_COLUMNS, STATE_NAMES
from sim.model import sixdof
from sim.model.current import current_from_mapping
from sim.model.envelope import envelope_for
from sim.model.sixdof import C_AMP_L, C_AMP_R, C_CAUDAL, C_CEN_L, C_CEN_R, C_NL, C_NR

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
    control: Any = None  # sim.runs.assist.ControlSegment: a closed-loop mode and its set-points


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
    current: Any = None  # sim.model.current.OceanCurrent (None: still water)

    @property
    def max_duration_s(self) -> float:
        return sum(seg.duration_s for seg in self.segments)


# --- file parsing -------------------------------------------------------------------------
_TOP_KEYS = {"name", "description", "dt", "chart", "params", "log_every", "initial", "segment",
             "current"}
_SEGMENT_KEYS = {"start", "end", "duration", "until", "max_duration", "label", "freq_hz",
                 "amplitude_deg", "center_deg", "caudal_deg", "bg_m", "right", "left",
                 # closed-loop segments (sim.runs.assist): a mode and its set-points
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
    """Hold a scenario against the command envelope of ``params`` (:mod:`sim.model.envelope`):
    every segment's command, the time step, each segment's and the whole run's length.
    Called by every runner, so a file, a built-in and a sweep are refused alike."""

    envelope = envelope_for(params)
    envelope.check_dt(scenario.dt, f"{scenario.name}: dt")
    for index, seg in enumerate(scenario.segments):
        where = f"{scenario.name}: segment {index + 1}" + (f" ({seg.label})" if seg.label else "")
        envelope.check_command(seg.command, where)
        envelope.check_duration(seg.duration_s, name=f"{where}: duration")
    envelope.check_duration(scenario.max_duration_s, scenario.dt, f"{scenario.name}: run length")
    return scenario


def advance_coefficients(states: np.ndarray, commands: np.ndarray, params) -> np.ndarray:
    """Every fin's J = (u ± l0 r)/(N fL) (Eq. 4.21) over a run's rows with a moving fin."""

    lever = params.fin_lever_arm_m
    out = []
    for n, sign in ((commands[:, C_NR], 1.0), (commands[:, C_NL], -1.0)):
        moving = n != 0.0
        u_local = states[moving, IU] + sign * lever * states[moving, IR]
        out.append(u_local / (n[moving] * params.fin_length_m))
    return np.concatenate(out)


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
    """A run's time series streamed to CSV as it is computed (:class:`sim.core.resultfile.
    StreamedFile`: ``PATH.partial``, flushed every second, renamed to ``PATH`` with an end
    line when the run finishes; an interrupted run never replaces an earlier ``PATH``)."""

    def __init__(self, path: str | Path):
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


MODE_KEYS = ("mode", "heading_deg", "depth_m", "speed_m_s", "stop_at_m", "waypoints",
             "position_xy", "weathervane")


@dataclass(frozen=True)
class ControlSegment:
    """A segment's mode and set-points (file units: degrees, metres, m/s)."""

    mode: str
    heading_deg: float | None = None
    depth_m: float | None = None
    speed_m_s: float | None = None
    stop_at_m: float | None = None
    waypoints: tuple[tuple[float, ...], ...] | None = None
    position_xy: tuple[float, float] | None = None
    weathervane: bool | None = None

    def setpoints(self) -> dict:
        out = {}
        if self.weathervane:
            out["weathervane"] = True
        if self.heading_deg is not None:
            out["heading_rad"] = math.radians(self.heading_deg)
        for key in ("depth_m", "speed_m_s", "stop_at_m", "position_xy"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.waypoints is not None:
            out["waypoints"] = [tuple(w) for w in self.waypoints]
        return out

    def to_dict(self) -> dict:
        return {k: (list(map(list, v)) if k == "waypoints" and v is not None else v)
                for k, v in self.__dict__.items() if v is not None}


def control_from_mapping(raw: dict, where: str) -> ControlSegment | None:
    """A segment table's mode and set-points, or None for an open-loop segment."""

    given = [k for k in MODE_KEYS if k in raw]
    if not given:
        return None
    if "mode" not in raw:
        raise InputError(f"{where}.{given[0]}: a set-point needs a mode "
                         f"({', '.join(MODES)})")
    mode = raw["mode"]
    if mode not in MODES:
        raise InputError(f"{where}.mode: unknown mode {mode!r} (known: {', '.join(MODES)})")
    if "until" in raw:
        raise InputError(f"{where}.until: a closed-loop segment runs for a duration")
    for key in ("freq_hz", "amplitude_deg", "center_deg", "caudal_deg", "right", "left"):
        if key in raw:
            raise InputError(f"{where}.{key}: the autopilot sets the fins in mode {mode!r}")
    values: dict = {"mode": mode}
    for key in ("heading_deg", "depth_m", "speed_m_s", "stop_at_m"):
        if key in raw:
            value = raw[key]
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise InputError(f"{where}.{key} must be a finite number, got {value!r}")
            values[key] = float(value)
    if values.get("stop_at_m", 0.0) < 0:
        raise InputError(f"{where}.stop_at_m must be >= 0 m (a distance ahead)")
    if "weathervane" in raw:
        if not isinstance(raw["weathervane"], bool):
            raise InputError(f"{where}.weathervane must be true or false")
        if mode != "station_keep":
            raise InputError(f"{where}.weathervane is for mode 'station_keep'")
        values["weathervane"] = raw["weathervane"]
    if "position_xy" in raw:
        values["position_xy"] = tuple(_points([raw["position_xy"]], f"{where}.position_xy", 2)[0])
    if "waypoints" in raw:
        values["waypoints"] = tuple(_points(raw["waypoints"], f"{where}.waypoints", 3))
    if mode == "waypoints" and "waypoints" not in values:
        raise InputError(f"{where}.waypoints: mode 'waypoints' needs waypoints = [[x, y, z], ...]")
    return ControlSegment(**values)


def _points(value, where: str, size: int):
    if not isinstance(value, list) or not value:
        raise InputError(f"{where} must be a non-empty list of [x, y{', z' if size == 3 else ''}]")
    out = []
    for k, point in enumerate(value):
        ok = (isinstance(point, list) and len(point) in ((2, 3) if size == 3 else (2,))
              and all(isinstance(c, int | float) and not isinstance(c, bool)
                      and math.isfinite(c) for c in point))
        if not ok:
            raise InputError(f"{where}[{k + 1}] must be [x, y{', z' if size == 3 else ''}] "
                             f"finite numbers (m, earth frame, z up), got {point!r}")
        out.append(tuple(float(c) for c in point))
    return out


def needs_stepping(scenario) -> bool:
    """True when a scenario has a closed-loop segment or a current that varies in time."""
    current = getattr(scenario, "current", None)
    return (any(getattr(seg, "control", None) is not None for seg in scenario.segments)
            or (current is not None and not current.steady))
