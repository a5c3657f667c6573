"""The real-time loop of the operator simulator (§4.4.5): pacing, recording and replay.

* :class:`Pacer` holds a fixed physics rate locked to the wall clock.  It never sprints to
  "catch up" more than ``max_catch_up`` steps: when the machine cannot keep up, simulated
  time falls behind and the real-time factor (simulated / wall seconds) drops below 1 for
  everyone to see, instead of the simulation drifting silently.
* :class:`Recorder` writes every step's command and state to CSV at the physics rate and
  flushes at least once per wall-clock second, so a crash loses at most one second.
* :func:`replay` feeds a recorded command stream to a fresh simulator; on the same machine
  it reproduces the recorded states (the model is deterministic).
* :class:`OperatorSession` ties controls, vehicle and recorder together for one step; the
  terminal front end (``squidctl teleop``) and the headless ``--keys`` runner both use it.

A vehicle here is anything with ``step(command) -> state`` and ``time`` (``sim.sixdof.
Simulator``; a board client offers the same).
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from .commands import FinCommand, FinWave
from .controls import OperatorControls
from .errors import InputError

# The columns and units of a simulator run CSV (sim.scenario), so `squidctl sim plot` draws a
# session; plus whether the vehicle was armed and the key pressed at that step.
STATE_COLUMNS = ("X_m", "Y_m", "Z_m", "phi_deg", "theta_deg", "psi_deg", "u_m_s", "v_m_s",
                 "w_m_s", "p_deg_s", "q_deg_s", "r_deg_s")
_STATE_TO_FILE = np.array([1.0, 1.0, 1.0, *[180.0 / math.pi] * 3, 1.0, 1.0, 1.0,
                           *[180.0 / math.pi] * 3])
COMMAND_COLUMNS = ("right_freq_hz", "right_amplitude_deg", "right_center_deg",
                   "left_freq_hz", "left_amplitude_deg", "left_center_deg",
                   "caudal_deg", "bg_m")
LOG_COLUMNS = ("time_s",) + STATE_COLUMNS + COMMAND_COLUMNS + ("armed", "key")


class Vehicle(Protocol):
    def step(self, command: FinCommand) -> np.ndarray: ...

    @property
    def time(self) -> float: ...


class Pacer:
    """Ticks at ``rate_hz`` on ``clock``; records each tick's lateness (preallocated)."""

    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep, max_catch_up: int = 5,
                 capacity: int = 1 << 20):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise InputError(f"rate must be a positive number of Hz, got {rate_hz!r}")
        self.period = 1.0 / rate_hz
        self.clock = clock
        self.sleep = sleep
        self.max_catch_up = max_catch_up
        self.lateness = np.zeros(capacity)
        self.ticks = 0
        self.dropped = 0
        self._start = 0.0
        self._next = 0.0
        self._served = 0.0

    def start(self) -> None:
        self._start = self.clock()
        self._next = self._start + self.period

    def wait(self) -> float:
        """Sleep until the next tick is due; returns how late it was served (s)."""
        now = self.clock()
        while now < self._next:
            self.sleep(min(self._next - now, 0.002) if self._next - now > 0.0005 else 0.0)
            now = self.clock()
        late = now - self._next
        behind = int(late / self.period)
        if behind > self.max_catch_up:
            # Too far behind: give up the missed ticks (simulated time slips, RTF < 1).
            self.dropped += behind
            self._next += behind * self.period
        self.lateness[self.ticks % len(self.lateness)] = late
        self.ticks += 1
        self._next += self.period
        self._served = now
        return late

    def elapsed(self) -> float:
        return self.clock() - self._start

    def realtime_factor(self) -> float:
        """Simulated over wall time, up to the last tick served: measured to "now" instead,
        the first second would read below 1 between ticks (k ticks in (k + 1) periods) and
        the screen would say BEHIND REAL TIME at every start."""
        wall = self._served - self._start
        return (self.ticks * self.period / wall) if self.ticks and wall > 0 else 1.0

    def lateness_percentile(self, q: float) -> float:
        n = min(self.ticks, len(self.lateness))
        return float(np.percentile(self.lateness[:n], q)) if n else 0.0


def command_row(command: FinCommand) -> list[float]:
    r, left = command.right, command.left
    return [r.freq_hz, r.amplitude_deg, r.center_deg, left.freq_hz, left.amplitude_deg,
            left.center_deg, command.caudal_deg,
            float("nan") if command.bg_m is None else command.bg_m]


def command_from_row(values: dict[str, str]) -> FinCommand:
    f = {k: float(values[k]) for k in COMMAND_COLUMNS}
    return FinCommand(
        right=FinWave(f["right_freq_hz"], f["right_amplitude_deg"], f["right_center_deg"]),
        left=FinWave(f["left_freq_hz"], f["left_amplitude_deg"], f["left_center_deg"]),
        caudal_deg=f["caudal_deg"],
        bg_m=None if math.isnan(f["bg_m"]) else f["bg_m"],
    )


class Recorder:
    """CSV log of every step; flushed at least every ``flush_s`` of wall time."""

    def __init__(self, path: str | Path, flush_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic):
        self.path = Path(path)
        try:
            self._file = self.path.open("w", newline="", encoding="utf-8")
        except OSError as exc:
            raise InputError(f"{path}: cannot write the log ({exc.strerror})") from None
        self._writer = csv.writer(self._file)
        self._writer.writerow(LOG_COLUMNS)
        self._clock = clock
        self._flush_s = flush_s
        self._last_flush = clock()
        self.rows = 0

    def write(self, time_s: float, state: np.ndarray, command: FinCommand, armed: bool,
              key: str = "") -> None:
        # repr() keeps every bit of a float, so a replay can be compared to 1e-9 and better.
        self._writer.writerow([repr(float(time_s))]
                              + [repr(float(v)) for v in np.asarray(state) * _STATE_TO_FILE]
                              + [repr(float(v)) for v in command_row(command)]
                              + [int(armed), key])
        self.rows += 1
        now = self._clock()
        if now - self._last_flush >= self._flush_s:
            self._file.flush()
            self._last_flush = now

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()


@dataclass
class LoggedRun:
    time_s: np.ndarray
    states: np.ndarray  # (n, 12) SI (radians), sim.sixdof.STATE_NAMES order
    commands: list[FinCommand]
    keys: list[str]


def read_log(path: str | Path) -> LoggedRun:
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            missing = [c for c in ("time_s",) + STATE_COLUMNS + COMMAND_COLUMNS
                       if c not in (reader.fieldnames or [])]
            if missing:
                raise InputError(f"{path}: not a teleop log (missing column {missing[0]!r})")
            times, states, commands, keys = [], [], [], []
            for line, row in enumerate(reader, start=2):
                try:
                    times.append(float(row["time_s"]))
                    states.append([float(row[c]) for c in STATE_COLUMNS])
                    commands.append(command_from_row(row))
                except (TypeError, ValueError) as exc:
                    raise InputError(f"{path}:{line}: bad value ({exc})") from None
                keys.append(row.get("key", ""))
    except FileNotFoundError:
        raise InputError(f"{path}: no such log file") from None
    if not times:
        raise InputError(f"{path}: the log has no steps")
    return LoggedRun(np.array(times), np.array(states) / _STATE_TO_FILE, commands, keys)


def replay(run: LoggedRun, vehicle: Vehicle,
           on_step: Callable[[int, np.ndarray], None] | None = None) -> np.ndarray:
    """Feed the logged commands to ``vehicle`` in order; returns the states it produced."""
    out = np.empty_like(run.states)
    for i, command in enumerate(run.commands):
        out[i] = vehicle.step(command)
        if on_step is not None:
            on_step(i, out[i])
    return out


class OperatorSession:
    """One operator session: controls -> command -> vehicle -> state -> recorder."""

    def __init__(self, vehicle: Vehicle, controls: OperatorControls,
                 recorder: Recorder | None = None):
        self.vehicle = vehicle
        self.controls = controls
        self.recorder = recorder
        self.state = np.zeros(len(STATE_COLUMNS))  # SI, sim.sixdof.STATE_NAMES order
        self.command = controls.command()
        self._pending_key = ""

    def press(self, key: str, now_s: float) -> None:
        self.controls.press(key, now_s, surge_speed=float(self.state[6]),
                            yaw_rate=float(self.state[11]))
        self._pending_key = self.controls.last_key

    def step(self) -> np.ndarray:
        now = self.vehicle.time
        self.controls.update(now, float(self.state[6]), float(self.state[11]))
        self.command = self.controls.command()
        self.state = self.vehicle.step(self.command)
        if self.recorder is not None:
            self.recorder.write(self.vehicle.time, self.state, self.command, self.controls.armed,
                                self._pending_key)
        self._pending_key = ""
        return self.state


def parse_key_script(path: str | Path) -> list[tuple[float, str]]:
    """Lines ``SECONDS KEY`` (``#`` comments allowed); KEY is a character or a name
    (space, up, down, left, right)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise InputError(f"{path}: no such key script") from None
    events: list[tuple[float, str]] = []
    for number, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip() if not line.strip().startswith("#") else ""
        if not text:
            continue
        parts = text.split()
        if len(parts) != 2:
            raise InputError(f"{path}:{number}: expected 'SECONDS KEY', got {line.strip()!r}")
        try:
            at = float(parts[0])
        except ValueError:
            raise InputError(f"{path}:{number}: {parts[0]!r} is not a time in seconds") from None
        if not math.isfinite(at) or at < 0:
            raise InputError(f"{path}:{number}: time must be >= 0 s")
        if events and at < events[-1][0]:
            raise InputError(f"{path}:{number}: times must not decrease")
        events.append((at, parts[1]))
    return events


def run_scripted(session: OperatorSession, events: Iterable[tuple[float, str]],
                 duration_s: float, pacer: Pacer | None = None,
                 on_step: Callable[[OperatorSession], None] | None = None) -> None:
    """Run a key script in simulated time (or paced to the wall clock if ``pacer``)."""
    queue = list(events)
    index = 0
    if pacer is not None:
        pacer.start()
    while session.vehicle.time < duration_s - 1e-12 and not session.controls.quit:
        now = session.vehicle.time
        while index < len(queue) and queue[index][0] <= now + 1e-12:
            session.press(queue[index][1], now)
            index += 1
        if session.controls.quit:
            break
        if pacer is not None:
            pacer.wait()
        session.step()
        if on_step is not None:
            on_step(session)
