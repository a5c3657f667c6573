"""Batch runs of the 6-DOF model: a parameter grid or seeded random draws, summaries only.

Each run holds one command (a built-in maneuver's main segment, with swept settings) from rest
for a fixed time, integrated by the same RK4 and derivative as every other run
(``sim.model.sixdof``).  The runs are independent, so :func:`sweep_kernel` spreads them over all
cores with numba's ``prange``; nothing is logged per step, each run keeps only the summary
figures of ``sim.runs.scenario.summarize`` computed on the fly:

* ``steady_speed_m_s`` — mean √(u² + v² + w²) over the final window (10 s or a quarter);
* ``turning_diameter_m`` — steady 2·√(u² + v²)/|r| at the end (None below 0.01°/s);
* ``depth_rate_m_s`` — (Z_end − Z_window-start)/window, z up.

Memory is a few hundred bytes per run (a 10,000-run sweep stays in megabytes).  Swept
variables are command settings (``right_freq``, ``left_freq``, ``freq`` for both fins,
``amplitude``, ``center``, ``caudal``, ``bg``) or any real parameter of the set
(``lift_yuv_kg_m``, ``drag_x_kg_m``, ...).

The same kernels replay logged commands for system identification (``sim.ident.identify``):
:func:`replay_kernel` runs many (segment, parameter set, initial state) replays in parallel,
each writing the states at the log's rows; :func:`sweep_kernel_serial` and
:func:`replay_kernel_serial` are the one-core twins the parallel kernels are tested equal to
(bit for bit) and timed against (``benchmarks/sim_step.py``).  Each kernel has a plain-numpy
reference below them (``*_reference``: RK4 on ``sixdof.derivative_reference``) that
tests/sim/runs/test_sweep_references.py holds it to.

For users who outgrow one machine, ``dask_address`` sends the same chunks to a Dask
distributed cluster (the optional ``dask`` extra): each chunk is one task running the same
compiled kernel on a worker, gathered as they complete; the results are identical to a
local run, row for row.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError
from sim.core.resultfile import END_LINE, StreamedFile
from sim.core.states import STATE_COLUMNS
from sim.model import sixdof
from sim.model.envelope import envelope_for
from sim.model.params import SPEC_BY_NAME, VehicleParams
from sim.runs.assist import ASSISTED_MANEUVERS
from sim.runs.distributed import map_on_dask
from sim.runs.runner import builtin_scenario

COMMAND_VARIABLES = {  # name -> (command-vector indices, to SI)
    "right_freq": ((sixdof.C_NR,), 1.0),
    "left_freq": ((sixdof.C_NL,), 1.0),
    "freq": ((sixdof.C_NR, sixdof.C_NL), 1.0),
    "amplitude": ((sixdof.C_AMP_R, sixdof.C_AMP_L), math.pi / 180),
    "center": ((sixdof.C_CEN_R, sixdof.C_CEN_L), math.pi / 180),
    "caudal": ((sixdof.C_CAUDAL,), math.pi / 180),
    "bg": ((sixdof.C_BG,), 1.0),
}
UNITS = {"right_freq": "Hz", "left_freq": "Hz", "freq": "Hz", "amplitude": "deg",
         "center": "deg", "caudal": "deg", "bg": "m"}

RESULT_COLUMNS = STATE_COLUMNS + ("steady_speed_m_s", "turning_diameter_m", "depth_rate_m_s")

# The largest sweep one command runs: refused before anything is drawn or allocated.
MAX_RUNS = 1_000_000
MAX_VEHICLE_STEPS = 10**10        # runs × steps: about an hour at 3·10⁶ steps/s (two cores)
MAX_MEMORY_BYTES = 2 * 1024**3    # what the sweep's arrays (and rows kept for JSON) may take
_JSON_ROW_BYTES = 1500            # a row kept as a Python dict for --format json, measured
_CHUNK_STEPS = 5_000_000          # vehicle steps per kernel call: Ctrl-C waits for one at most
_N_OUT = 15
_MIN_TURN_RATE = math.radians(0.01)  # rad/s: slower than this is "not turning"


# error_model="numpy" as the sixdof kernels: the step is inlined here, and Python's error
# model would wrap every division of the derivative in a zero check
@njit(cache=True, error_model="numpy")
def run_summary(command, p, dt, n_steps, window_steps, out):
    """One run from rest: final state and the summary figures into ``out[0:15]``.  The
    current's path is chosen once per run (a step that tests it costs 0.32 µs against 0.20)."""
    if p[sixdof.P_CURRENT_ON] == 0.0:
        _run_summary(command, p, dt, n_steps, window_steps, out, False)
    else:
        _run_summary(command, p, dt, n_steps, window_steps, out, True)


@njit(inline="always", cache=True, error_model="numpy")
def _run_summary(command, p, dt, n_steps, window_steps, out, current):
    state = np.zeros(sixdof.N_STATE)
    scratch = np.empty((5, sixdof.N_STATE))
    prep = sixdof.prepare_command(command, p, np.empty(sixdof.N_PREPARED))  # once per run
    speed_sum = 0.0
    z_start = 0.0
    first = n_steps - window_steps
    for k in range(n_steps):
        if k == first:
            z_start = state[sixdof.IZ]
        sixdof.rk4_step_with(state, prep, p, dt, state, scratch, current)
        if k >= first:
            speed_sum += math.sqrt(state[sixdof.IU] ** 2 + state[sixdof.IV] ** 2
                                   + state[sixdof.IW] ** 2)
    for i in range(sixdof.N_STATE):
        out[i] = state[i]
    out[12] = speed_sum / window_steps
    r = abs(state[sixdof.IR])
    if r > _MIN_TURN_RATE:
        out[13] = 2.0 * math.sqrt(state[sixdof.IU] ** 2 + state[sixdof.IV] ** 2) / r
    else:
        out[13] = np.nan
    out[14] = (state[sixdof.IZ] - z_start) / (window_steps * dt)


@njit(cache=True, parallel=True)
def sweep_kernel(commands, params, dt, n_steps, window_steps, out):
    """Every run i (command row i, parameter row i) in parallel over the cores."""
    for i in prange(commands.shape[0]):
        run_summary(commands[i], params[i], dt, n_steps, window_steps, out[i])


@njit(cache=True, nogil=True)
def sweep_kernel_serial(commands, params, dt, n_steps, window_steps, out):
    """:func:`sweep_kernel` on one core: the baseline it is tested equal to and timed against."""
    for i in range(commands.shape[0]):
        run_summary(commands[i], params[i], dt, n_steps, window_steps, out[i])


# --- batched replays of logged commands (system identification, ``sim.ident.identify``) ---------
@njit(cache=True, error_model="numpy")
def replay_segment(x0, commands, p, dt, substeps, out):
    """One run through logged commands: ``out[0] = x0``; row k (k >= 1) is the state after
    ``substeps`` RK4 steps of ``dt`` holding ``commands[k]`` from row k − 1 (a log's command
    row is the command held over the interval that ends at that row).  The current's path is
    chosen once per replay, as in :func:`run_summary`."""
    if p[sixdof.P_CURRENT_ON] == 0.0:
        _replay_segment(x0, commands, p, dt, substeps, out, False)
    else:
        _replay_segment(x0, commands, p, dt, substeps, out, True)


@njit(inline="always", cache=True, error_model="numpy")
def _replay_segment(x0, commands, p, dt, substeps, out, current):
    state = np.empty(sixdof.N_STATE)
    scratch = np.empty((5, sixdof.N_STATE))
    prep = np.empty(sixdof.N_PREPARED)
    for i in range(sixdof.N_STATE):
        state[i] = x0[i]
        out[0, i] = x0[i]
    for k in range(1, commands.shape[0]):
        sixdof.prepare_command(commands[k], p, prep)
        for _ in range(substeps):
            sixdof.rk4_step_with(state, prep, p, dt, state, scratch, current)
        for i in range(sixdof.N_STATE):
            out[k, i] = state[i]


@njit(cache=True, parallel=True)
def replay_kernel(x0, starts, stops, commands, params, run_set, run_segment, dt, substeps, out):
    """Many replays in parallel: run k replays segment ``run_segment[k]`` (log rows
    ``starts[s]:stops[s]`` of ``commands``) from ``x0[k]`` with parameter row
    ``params[run_set[k]]`` into ``out[run_set[k], starts[s]:stops[s]]``.  Runs of one
    parameter set write disjoint rows, so they can run at once."""
    for k in prange(x0.shape[0]):
        s = run_segment[k]
        j = run_set[k]
        replay_segment(x0[k], commands[starts[s]:stops[s]], params[j], dt, substeps,
                       out[j, starts[s]:stops[s]])


@njit(cache=True, nogil=True)
def replay_kernel_serial(x0, starts, stops, commands, params, run_set, run_segment, dt,
                         substeps, out):
    """:func:`replay_kernel` on one core (the reference it is tested equal to)."""
    for k in range(x0.shape[0]):
        s = run_segment[k]
        j = run_set[k]
        replay_segment(x0[k], commands[starts[s]:stops[s]], params[j], dt, substeps,
                       out[j, starts[s]:stops[s]])



# --- plain-numpy references of the kernels above (no numba; tests/sim/runs/test_sweep_references.py)
def _rk4_reference(state, command, p, dt):
    """One classical RK4 step (§4.3.1) of ``sixdof.derivative_reference`` holding ``command``:
    x + Δt/6 (k1 + 2 k2 + 2 k3 + k4), k1 = f(x), k2 = f(x + Δt/2 k1), k3 = f(x + Δt/2 k2),
    k4 = f(x + Δt k3)."""
    k1 = sixdof.derivative_reference(state, command, p)
    k2 = sixdof.derivative_reference(state + 0.5 * dt * k1, command, p)
    k3 = sixdof.derivative_reference(state + 0.5 * dt * k2, command, p)
    k4 = sixdof.derivative_reference(state + dt * k3, command, p)
    return state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def run_summary_reference(command, p, dt, n_steps, window_steps):
    """:func:`run_summary` in plain numpy: ``n_steps`` RK4 steps of the numpy derivative from
    rest, then the module docstring's figures over the final ``window_steps`` steps (the states
    after steps n − W + 1 … n): the final state, the mean speed √(u² + v² + w²), the turning
    diameter 2·√(u² + v²)/|r| (NaN at |r| ≤ 0.01°/s) and the depth rate
    (Z_n − Z_{n−W})/(W Δt).  Returns the 15 values."""
    states = np.zeros((n_steps + 1, sixdof.N_STATE))  # row k: the state after k steps
    for k in range(n_steps):
        states[k + 1] = _rk4_reference(states[k], command, p, dt)
    final = states[-1]
    window = states[n_steps - window_steps + 1:]
    speed = np.linalg.norm(window[:, [sixdof.IU, sixdof.IV, sixdof.IW]], axis=1).mean()
    r = abs(final[sixdof.IR])
    diameter = 2.0 * np.hypot(final[sixdof.IU], final[sixdof.IV]) / r if r > _MIN_TURN_RATE \
        else np.nan
    z_start = states[n_steps - window_steps, sixdof.IZ]
    depth_rate = (final[sixdof.IZ] - z_start) / (window_steps * dt)
    return np.concatenate([final, [speed, diameter, depth_rate]])


def sweep_reference(commands, params, dt, n_steps, window_steps):
    """:func:`sweep_kernel` and :func:`sweep_kernel_serial` in plain numpy: run i is
    :func:`run_summary_reference` of command row i and parameter row i; (runs, 15)."""
    return np.array([run_summary_reference(c, p, dt, n_steps, window_steps)
                     for c, p in zip(commands, params, strict=True)]).reshape(-1, _N_OUT)


def replay_segment_reference(x0, commands, p, dt, substeps):
    """:func:`replay_segment` in plain numpy: row 0 is ``x0``, row k the state after
    ``substeps`` RK4 steps of Δt holding ``commands[k]`` from row k − 1."""
    out = np.empty((len(commands), sixdof.N_STATE))
    out[0] = x0
    for k in range(1, len(commands)):
        state = out[k - 1]
        for _ in range(substeps):
            state = _rk4_reference(state, commands[k], p, dt)
        out[k] = state
    return out


def replay_reference(x0, starts, stops, commands, params, run_set, run_segment, dt, substeps,
                     out):
    """:func:`replay_kernel` and :func:`replay_kernel_serial` in plain numpy: a copy of
    ``out`` in which run k's rows ``starts[s]:stops[s]`` (s = ``run_segment[k]``) of parameter
    set ``run_set[k]`` hold :func:`replay_segment_reference` from ``x0[k]``; other rows kept."""
    out = np.array(out, dtype=float)
    for k, (s, j) in enumerate(zip(run_segment, run_set, strict=True)):
        rows = slice(starts[s], stops[s])
        out[j, rows] = replay_segment_reference(x0[k], commands[rows], params[j], dt, substeps)
    return out


@dataclass
class SweepResult:
    variables: list[str]
    values: np.ndarray  # (runs, variables) in the units of UNITS / the parameter's unit
    results: np.ndarray  # (runs, 15) in RESULT_COLUMNS units
    maneuver: str
    duration_s: float
    dt: float
    wall_time_s: float

    @property
    def vehicle_steps_per_s(self) -> float:
        steps = self.results.shape[0] * round(self.duration_s / self.dt)
        return steps / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def rows(self, limit: int | None = None) -> list[dict]:
        n = self.results.shape[0] if limit is None else min(limit, self.results.shape[0])
        return [_row(i, self.variables, self.values[i], self.results[i]) for i in range(n)]

    def write_csv(self, path) -> None:
        """The table as the sweep streams it (:class:`SweepFiles`: the end line at the end)."""
        files = SweepFiles(path)
        files.open(self.variables, self.maneuver, self.duration_s, self.dt)
        files.rows(0, self.values, self.results)
        files.commit(self)

    def to_dict(self, with_rows: bool = True) -> dict:
        data = {"maneuver": self.maneuver, "runs": int(self.results.shape[0]),
                "variables": self.variables, "duration_s": self.duration_s, "dt_s": self.dt,
                "wall_time_s": self.wall_time_s,
                "vehicle_steps_per_s": self.vehicle_steps_per_s}
        if with_rows:
            data["rows"] = self.rows()
        return data


def _row(i: int, variables, values, results) -> dict:
    row = {"run": i + 1}
    row.update({v: float(x) for v, x in zip(variables, values, strict=False)})
    for name, value in zip(RESULT_COLUMNS, results, strict=False):
        row[name] = None if not math.isfinite(value) else float(value)
    return row


class SweepFiles:
    """A sweep's CSV and JSON, streamed as its chunks finish (:class:`sim.core.resultfile.
    StreamedFile`: ``NAME.partial``, renamed when the sweep ends).  The CSV ends with the end
    line every result file has; the JSON stays JSON and ends with the key ``"end"`` holding
    that line.  Opened by :func:`run_sweep` only after every check has passed."""

    def __init__(self, csv_path=None, json_path=None, extra: dict | None = None):
        self.csv_path, self.json_path, self.extra = csv_path, json_path, dict(extra or {})
        self._csv = self._json = None
        self._rows = 0

    def open(self, names: list[str], maneuver: str, duration_s: float, dt: float) -> None:
        import json

        self.names = list(names)
        if self.csv_path is not None:
            self._csv = StreamedFile(self.csv_path)
            self._csv.write(",".join(["run", *names, *RESULT_COLUMNS]) + "\n")
        if self.json_path is not None:
            self._json = StreamedFile(self.json_path, end_line=False)  # its "end" key instead
            head = {"maneuver": maneuver, "variables": list(names), "duration_s": duration_s,
                    "dt_s": dt}
            self._json.write(json.dumps(head, ensure_ascii=False)[:-1] + ', "rows": [\n')

    def rows(self, start: int, values: np.ndarray, results: np.ndarray) -> None:
        """Runs ``start + 1 …`` (results in output units: angles in degrees)."""
        import json

        start = int(start)
        if self._csv is not None:
            table = np.column_stack([np.arange(start + 1, start + 1 + len(values)), values,
                                     results])
            np.savetxt(self._csv.stream, table, delimiter=",",
                       fmt=["%d"] + ["%.9g"] * (table.shape[1] - 1))
            self._csv.tick()
        if self._json is not None:
            for k in range(len(values)):
                sep = ",\n" if self._rows + k else ""
                self._json.stream.write(sep + json.dumps(
                    _row(start + k, self.names, values[k], results[k]), allow_nan=False))
            self._json.tick()
        self._rows += len(values)

    def commit(self, result: SweepResult) -> None:
        import json

        if self._csv is not None:
            self._csv.commit()
        if self._json is not None:
            tail = {**result.to_dict(with_rows=False), **self.extra, "end": END_LINE}
            for key in ("maneuver", "variables", "duration_s", "dt_s"):
                tail.pop(key)
            self._json.write("\n], " + json.dumps(tail, ensure_ascii=False, allow_nan=False)[1:])
            self._json.commit()

    def abort(self) -> None:
        for file in (self._csv, self._json):
            if file is not None:
                file.abort()


def check_sweep_size(runs: int, n_steps: int, n_variables: int, n_params: int,
                     rows_in_memory: bool = False) -> None:
    """Refuse a sweep beyond :data:`MAX_RUNS` runs, :data:`MAX_VEHICLE_STEPS` vehicle steps
    or :data:`MAX_MEMORY_BYTES` of arrays (and of rows kept for ``--format json``)."""
    if runs > MAX_RUNS:
        raise InputError(f"{runs} runs is more than one sweep runs ({MAX_RUNS:.0e}): split it "
                         "(--seed) or use a coarser --grid")
    steps = runs * n_steps
    if steps > MAX_VEHICLE_STEPS:
        raise InputError(f"{runs} runs × {n_steps} steps is {steps:.3g} vehicle steps, more "
                         f"than one sweep runs ({MAX_VEHICLE_STEPS:.0e}): fewer runs, a "
                         "shorter --duration or a longer --dt")
    per_run = 8 * (n_variables + sixdof.N_COMMAND + n_params + _N_OUT) \
        + (_JSON_ROW_BYTES if rows_in_memory else 0)
    if runs * per_run > MAX_MEMORY_BYTES:
        raise InputError(f"{runs} runs need about {runs * per_run / 2**30:.1f} GiB, more than "
                         f"a sweep may take ({MAX_MEMORY_BYTES / 2**30:.0f} GiB)"
                         + ("; without --format json the rows are not kept in memory"
                            if rows_in_memory else ""))


def parse_grid(text: str) -> tuple[str, np.ndarray]:
    """``NAME=start:stop:count`` (inclusive linspace) or ``NAME=v1,v2,...``."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or not spec.strip():
        raise InputError(f"--grid {text!r}: write NAME=start:stop:count or NAME=v1,v2,...")
    _check_variable(name)
    try:
        if ":" in spec:
            start, stop, count = spec.split(":")
            n = int(count)
            if n < 1:
                raise ValueError
            values = np.linspace(float(start), float(stop), n)
        else:
            values = np.array([float(v) for v in spec.split(",")])
    except ValueError:
        raise InputError(f"--grid {text!r}: write NAME=start:stop:count or NAME=v1,v2,...") from None
    if not np.all(np.isfinite(values)):
        raise InputError(f"--grid {text!r}: values must be finite")
    return name, values


def parse_range(text: str) -> tuple[str, float, float]:
    """``NAME=low:high`` for seeded uniform draws."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    try:
        low, high = (float(v) for v in spec.split(":"))
    except ValueError:
        raise InputError(f"--range {text!r}: write NAME=low:high") from None
    _check_variable(name)
    if not (math.isfinite(low) and math.isfinite(high) and high >= low):
        raise InputError(f"--range {text!r}: need finite low <= high")
    return name, low, high


def _check_variable(name: str) -> None:
    if name in COMMAND_VARIABLES:
        return
    spec = SPEC_BY_NAME.get(name)
    if spec is None or spec.kind is not float:
        raise InputError(f"unknown sweep variable {name!r} (commands: "
                         f"{', '.join(COMMAND_VARIABLES)}; or a real parameter name)")


def design(grid: list[tuple[str, np.ndarray]] | None = None,
           ranges: list[tuple[str, float, float]] | None = None, draws: int = 0,
           seed: int = 0) -> tuple[list[str], np.ndarray]:
    """The runs: the Cartesian product of the grid, or ``draws`` seeded uniform draws."""
    if grid and ranges:
        raise InputError("give either --grid (a product) or --range with --random, not both")
    if grid:
        names = [name for name, _ in grid]
        if len(set(names)) != len(names):
            raise InputError("a sweep variable is named twice")
        check_sweep_size(math.prod(len(values) for _, values in grid), 0, 0, 0)
        mesh = np.meshgrid(*[values for _, values in grid], indexing="ij")
        return names, np.column_stack([m.ravel() for m in mesh])
    if ranges:
        if draws < 1:
            raise InputError("--random N: the number of random draws must be >= 1")
        check_sweep_size(draws, 0, 0, 0)  # before anything is drawn
        names = [name for name, _, _ in ranges]
        if len(set(names)) != len(names):
            raise InputError("a sweep variable is named twice")
        rng = np.random.default_rng(seed)
        lows = np.array([low for _, low, _ in ranges])
        highs = np.array([high for _, _, high in ranges])
        return names, lows + (highs - lows) * rng.random((draws, len(ranges)))
    raise InputError("nothing to sweep: give --grid NAME=start:stop:count or --range NAME=lo:hi")


def check_sweep_commands(commands: np.ndarray, envelope) -> None:
    """Every run's command inside the envelope (:mod:`sim.model.envelope`), or the first run that is
    not, named: a sweep is refused exactly as the same command given alone would be."""

    rows, first = np.unique(commands, axis=0, return_index=True)
    for row, run in sorted(zip(rows, first, strict=True), key=lambda pair: pair[1]):
        deg = math.degrees
        command = FinCommand(
            right=FinWave(row[sixdof.C_NR], deg(row[sixdof.C_AMP_R]), deg(row[sixdof.C_CEN_R])),
            left=FinWave(row[sixdof.C_NL], deg(row[sixdof.C_AMP_L]), deg(row[sixdof.C_CEN_L])),
            caudal_deg=deg(row[sixdof.C_CAUDAL]), bg_m=float(row[sixdof.C_BG]))
        problem = envelope.command_problem(command)
        if problem:
            raise InputError(f"sweep run {run + 1}: {problem}")


def sweep_chunk(commands, param_rows, dt, n_steps, window_steps) -> np.ndarray:
    """One chunk of runs (a Dask task; also what a local run does chunk by chunk)."""
    out = np.empty((commands.shape[0], _N_OUT))
    sweep_kernel(commands, param_rows, dt, n_steps, window_steps, out)
    return out


def run_sweep(names: list[str], values: np.ndarray, params: VehicleParams, chart,
              maneuver: str = "circle", duration_s: float = 60.0, dt: float = 0.01,
              chunks: int = 1, progress=None, dask_address: str | None = None,
              files: SweepFiles | None = None, rows_in_memory: bool = False) -> SweepResult:
    """Run every row of ``values``; ``progress(done, total)`` is called after each chunk.

    ``dask_address`` (``tcp://HOST:PORT``): run the chunks on that Dask cluster instead.
    ``files``: opened once every check has passed, fed each chunk's rows as it finishes,
    committed at the end (left ``.partial`` on any exception).  A chunk is at most
    :data:`_CHUNK_STEPS` vehicle steps, so an interrupt is answered within about a second.
    ``rows_in_memory``: the caller keeps every row (``--format json``), counted in the limit."""

    envelope = envelope_for(params)
    envelope.check_dt(dt, "dt")
    envelope.check_duration(duration_s, dt)
    n_steps = int(round(duration_s / dt))
    if n_steps < 1:
        raise InputError("the duration is shorter than one time step")
    window_steps = max(1, int(round(min(10.0, 0.25 * duration_s) / dt)))

    if maneuver in ASSISTED_MANEUVERS:
        raise InputError(f"--maneuver {maneuver} is closed-loop: a sweep holds one open-loop "
                         "command per run (sweep its set-points with a scenario per run)")
    scenario = builtin_scenario(maneuver, duration_s=duration_s, dt=dt)
    base_command = sixdof.pack_command(scenario.segments[0].command, params)
    runs = values.shape[0]
    packed = sixdof.pack_params(params, chart)
    check_sweep_size(runs, n_steps, len(names), len(packed), rows_in_memory)
    commands = np.tile(base_command, (runs, 1))
    param_rows = np.tile(packed, (runs, 1))
    param_columns = [j for j, n in enumerate(names) if n not in COMMAND_VARIABLES]
    for j, name in enumerate(names):
        if name in COMMAND_VARIABLES:
            indices, factor = COMMAND_VARIABLES[name]
            for index in indices:
                commands[:, index] = values[:, j] * factor
    check_sweep_commands(commands, envelope)
    if param_columns:
        cache: dict[tuple, np.ndarray] = {}
        for i in range(runs):
            key = tuple(values[i, j] for j in param_columns)
            if key not in cache:
                varied = params.replace(source="sweep",
                                        **{names[j]: float(values[i, j]) for j in param_columns})
                cache[key] = sixdof.pack_params(varied, chart)
            param_rows[i] = cache[key]
    results = np.empty((runs, _N_OUT))
    per_chunk = max(1, _CHUNK_STEPS // n_steps)
    bounds = np.linspace(0, runs, max(1, min(runs, max(chunks, -(-runs // per_chunk)))) + 1
                         ).astype(int)
    if files is not None:
        files.open(names, maneuver, duration_s, dt)
    try:
        wall = _run_chunks(commands, param_rows, dt, n_steps, window_steps, results, bounds,
                           progress, dask_address, values, files)
    except BaseException:
        if files is not None:
            files.abort()
        raise
    result = SweepResult(list(names), values, results, maneuver, duration_s, dt, wall)
    if files is not None:
        files.commit(result)
    return result


def _to_output_units(results: np.ndarray) -> None:
    for i in (3, 4, 5, 9, 10, 11):  # angles to degrees, as every other output
        results[:, i] = np.degrees(results[:, i])


def _run_chunks(commands, param_rows, dt, n_steps, window_steps, results, bounds, progress,
                dask_address, values, files) -> float:
    runs = len(results)
    started = time.perf_counter()
    pairs = list(zip(bounds[:-1], bounds[1:], strict=True))
    if dask_address is not None:

        # progress in runs, as the local path reports it (the chunks are equal to ±1 run)
        chunks_out = map_on_dask(
            dask_address, sweep_chunk,
            [(commands[a:b], param_rows[a:b], dt, n_steps, window_steps) for a, b in pairs],
            None if progress is None else
            (lambda finished, total: progress(int(round(finished / total * runs)), runs)))
        for (a, b), chunk in zip(pairs, chunks_out, strict=True):
            results[a:b] = chunk
            _to_output_units(results[a:b])
            if files is not None:
                files.rows(a, values[a:b], results[a:b])
    else:
        for a, b in pairs:
            sweep_kernel(commands[a:b], param_rows[a:b], dt, n_steps, window_steps, results[a:b])
            _to_output_units(results[a:b])
            if files is not None:
                files.rows(a, values[a:b], results[a:b])
            if progress is not None:
                progress(int(b), runs)
    return time.perf_counter() - started
