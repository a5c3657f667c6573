"""The real-time loop of the operator simulator (§4.4.5): pacing, recording and replay.

* :class:`Pacer` holds a fixed physics rate locked to the wall clock.  It never sprints to
  "catch up" more than ``max_catch_up`` steps: when the machine cannot keep up, simulated
  time falls behind and the real-time factor (simulated / wall seconds) drops below 1 for
  everyone to see, instead of the simulation drifting silently.
* :class:`Recorder` writes every step's command and state to CSV at the physics rate and
  flushes at least once per wall-clock second, so a crash loses at most one second.
* :func:`replay` feeds a recorded command stream to a fresh simulator; on the same machine
  it reproduces the recorded states (the model is deterministic).
* :class:`OperatorSession` ties controls, vehicle and recorder together for one step.
* :class:`PhysicsLoop` steps a session, live (its own thread, paced) or headless (the calling
  thread, on the session's clock or paced), fed by input devices through one interface
  (:class:`InputDevice` polled each step, feeding :class:`InputSink`): the terminal keyboard
  and the gamepad (``squidctl``'s readers), a key script (:class:`KeyScript`), a ground
  station's MANUAL_CONTROL (``protocols.ground.pilot_input``).

A session drives a :class:`SessionVehicle` (declared here, once): ``protocols.ground.operator.
SteppedVehicle`` over any vehicle of ``protocols.client.vehicle`` implements it, and a bare
``sim.model.sixdof.Simulator`` is driven through :class:`ModelVehicle` (:func:`as_session_vehicle`
wraps one where a session or a replay is given it).
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from sim.control.modes import MODES, OpenLoopBrake, mode_problem
from sim.core.commands import COMMAND_COLUMNS, FinCommand, FinWave
from sim.core.errors import InputError
from sim.core.resultfile import StreamedFile, read_text, require_complete
from sim.core.states import (
    IPHI,
    IPSI,
    IR,
    ITHETA,
    IU,
    IX,
    IY,
    IZ,
    N_STATE,
    STATE_COLUMNS,
    STATE_FILE_SCALE,
    STATE_NAMES,
)
from sim.model.envelope import MAX_DURATION_S
from sim.model.estimation import Estimate
from sim.operator.controls import ALIASES, KNOWN_KEYS, OperatorControls
from sim.operator.failsafe import (
    ARMING_CHECK_ALL,
    Health,
    HealthFailsafes,
    HealthSettings,
    surface_command,
    tilt_error_deg,
)

# The columns and units of a simulator run CSV (sim.runs.scenario), so `squidctl sim plot` draws a
# session; plus whether the vehicle was armed and the key pressed at that step.
_STATE_TO_FILE = np.array(STATE_FILE_SCALE)
# time_s is the vehicle's (model or telemetry) clock; session_time_s counts the session's
# steps, so a log recorded against a board on its own clock (telemetry at 10 Hz, the same
# time_s on several rows) still replays at the rate it was driven.
# sigma_<column>: the estimate's σ of each state (0 where the vehicle's own state is known, as
# in-process or from the emulator; empty where the component is unknown, as its value is)
SIGMA_COLUMNS = tuple(f"sigma_{c}" for c in STATE_COLUMNS)
LOG_COLUMNS = (("time_s",) + STATE_COLUMNS + COMMAND_COLUMNS + ("armed", "key", "session_time_s")
               + SIGMA_COLUMNS)


class LinkReport(Protocol):
    """What a session shows of its vehicle's link (``protocols.client.vehicle.LinkState``)."""

    lost: bool

    def text(self) -> str: ...


@runtime_checkable
class SessionVehicle(Protocol):
    """What an operator session (:class:`OperatorSession`, :func:`replay`) drives: the one
    session-level vehicle interface, declared here because ``sim`` is the floor the session
    lives on.  ``protocols.ground.operator.SteppedVehicle`` implements it over any link-level
    ``protocols.client.vehicle.Vehicle`` (the in-process model, the emulator, the board), and
    :class:`ModelVehicle` over a bare ``sim.model.sixdof.Simulator``.

    * ``step(command) -> state``: the command applied and the state after it (one model step
      in lockstep; the latest telemetry of a board on its own clock); ``time``, ``dt``;
    * arming that follows the operator: ``set_armed(bool) -> bool`` (armed now?), ``armed``,
      ``prearm_failure(...)`` (ArduSub's pre-arm checks, ``sim.operator.failsafe.prearm_failure``),
      ``board_disarmed()`` (why the board disarmed itself, else None), ``link_error``;
    * what is known: ``estimate()`` (``sim.model.estimation.Estimate``), ``health()`` (the failsafe
      inputs, ``sim.operator.failsafe.Health``), ``link_state()`` (None: no link);
    * ``in_process``: the model runs in this process, so its state is the truth and no
      measurement of it can go stale; ``target``: the summary's name ("sim" or "board")."""

    dt: float
    target: str
    in_process: bool
    armed: bool
    link_error: str | None

    @property
    def time(self) -> float: ...

    def step(self, command: FinCommand) -> np.ndarray: ...

    def set_armed(self, armed: bool) -> bool: ...

    def prearm_failure(self, batt_low_volt: float, arming_check: int,
                       mode_problem: str | None = None) -> str | None: ...

    def board_disarmed(self) -> str | None: ...

    def estimate(self): ...  # sim.model.estimation.Estimate

    def health(self): ...  # sim.operator.failsafe.Health

    def link_state(self) -> LinkReport | None: ...


class ModelVehicle:
    """A bare model (``sim.model.sixdof.Simulator``, or anything with ``step(command) -> state``,
    ``time`` and ``dt``) as a :class:`SessionVehicle`.  It has no arming of its own: arming
    always succeeds and the controls' flat command is the whole of "disarmed"; no board to
    check before arming, no failsafe input (all unknown), no link; its state is the truth."""

    target = "sim"
    in_process = True
    link_error = None

    def __init__(self, model):
        self.model = model
        self.dt = model.dt
        self.armed = False
        # the state as the session knows it: at rest until the first step, as the session's own
        self._estimate = Estimate.truth(np.zeros(N_STATE), float(model.time))

    @property
    def time(self) -> float:
        return self.model.time

    def step(self, command: FinCommand) -> np.ndarray:
        state = self.model.step(command)
        self._estimate = Estimate.truth(state, self.model.time)
        return state

    def set_armed(self, armed: bool) -> bool:
        self.armed = bool(armed)
        return self.armed

    def prearm_failure(self, batt_low_volt: float, arming_check: int,
                       mode_problem: str | None = None) -> str | None:
        return None  # no board, battery or leak probe to check: the model always arms

    def board_disarmed(self) -> str | None:
        return None  # no board to disarm itself

    def estimate(self):
        return self._estimate

    def health(self):
        return Health()  # no battery, leak detector or enclosure: all unknown

    def link_state(self) -> LinkReport | None:
        return None


def as_session_vehicle(vehicle) -> SessionVehicle:
    """``vehicle`` itself where it is a :class:`SessionVehicle`, a bare model wrapped in a
    :class:`ModelVehicle` (what tests and ``replay`` against the model pass)."""
    return vehicle if isinstance(vehicle, SessionVehicle) else ModelVehicle(vehicle)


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
    """CSV log of every step, streamed (:class:`sim.core.resultfile.StreamedFile`): flushed at
    least every ``flush_s`` of wall time into ``PATH.partial``, renamed to ``PATH`` with an end
    line by :meth:`close`; a crash loses at most a second and never passes for complete."""

    def __init__(self, path: str | Path, flush_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic):
        self.path = Path(path)
        self._file = StreamedFile(path, flush_s, clock)
        self._writer = csv.writer(self._file.stream)
        self._writer.writerow(LOG_COLUMNS)
        self.rows = 0

    def write(self, time_s: float, state: np.ndarray, command: FinCommand, armed: bool,
              key: str = "", session_time_s: float | None = None,
              sigma: np.ndarray | None = None) -> None:
        """``state`` NaN where a component is unknown (written empty, never a made-up 0);
        ``sigma`` the estimate's σ (None: the state is the vehicle's own, σ 0)."""
        # repr() keeps every bit of a float, so a replay can be compared to 1e-9 and better.
        def cell(v: float) -> str:
            return "" if math.isnan(v) else repr(float(v))

        scaled = np.asarray(state, dtype=float) * _STATE_TO_FILE
        sig = (np.zeros(len(STATE_COLUMNS)) if sigma is None
               else np.where(np.isnan(scaled), math.nan, np.asarray(sigma) * _STATE_TO_FILE))
        self._writer.writerow([repr(float(time_s))]
                              + [cell(v) for v in scaled]
                              + [repr(float(v)) for v in command_row(command)]
                              + [int(armed), key,
                                 repr(float(time_s if session_time_s is None else session_time_s))]
                              + [cell(v) for v in sig])
        self.rows += 1
        self._file.tick()

    def close(self) -> None:
        """The log is complete: end line and rename."""
        self._file.commit()

    def abort(self) -> None:
        """The session failed: keep ``PATH.partial`` as it is (no end line)."""
        self._file.abort()


@dataclass
class LoggedRun:
    time_s: np.ndarray
    states: np.ndarray  # (n, 12) SI (radians), sim.model.sixdof.STATE_NAMES order
    commands: list[FinCommand]
    keys: list[str]
    armed: list[bool] | None = None  # None: a log without the column (taken as armed)
    session_time_s: np.ndarray | None = None

    def step_s(self) -> float:
        """The session's step: from ``session_time_s`` (row k at (k + 1)·dt), else from
        ``time_s``; :class:`InputError` if the log was not stepped at a constant rate."""
        times = self.session_time_s if self.session_time_s is not None else self.time_s
        dt = float(times[0])
        expected = dt * np.arange(1, len(times) + 1)
        if not dt > 0 or np.max(np.abs(times - expected)) > 1e-9 * max(expected[-1], 1.0):
            raise InputError("the log's time step is not constant from t = 0")
        return dt


def read_log(path: str | Path) -> LoggedRun:
    import io

    path = Path(path)
    text = read_text(path, "teleop log")
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in ("time_s",) + STATE_COLUMNS + COMMAND_COLUMNS
               if c not in (reader.fieldnames or [])]
    if missing:
        raise InputError(f"{path}: not a teleop log (missing column {missing[0]!r})")
    reader = csv.DictReader(io.StringIO(require_complete(path, text, "teleop log")))
    times, states, commands, keys, armed, session = [], [], [], [], [], []
    has_armed = "armed" in reader.fieldnames
    has_session = "session_time_s" in reader.fieldnames
    for line, row in enumerate(reader, start=2):
        try:
            times.append(float(row["time_s"]))
            # an empty cell: a component the vehicle did not know (a board's sensors)
            states.append([float(row[c]) if row[c] != "" else math.nan for c in STATE_COLUMNS])
            commands.append(command_from_row(row))
            if has_armed:
                armed.append(bool(int(row["armed"])))
            if has_session:
                session.append(float(row["session_time_s"]))
        except (TypeError, ValueError) as exc:
            raise InputError(f"{path}:{line}: bad value ({exc})") from None
        keys.append(row.get("key", "") or "")
    if not times:
        raise InputError(f"{path}: the log has no steps")
    return LoggedRun(np.array(times), np.array(states) / _STATE_TO_FILE, commands, keys,
                     armed if has_armed else None,
                     np.array(session) if has_session else None)


def replay(run: LoggedRun, vehicle: SessionVehicle,
           on_step: Callable[[int, np.ndarray], None] | None = None) -> np.ndarray:
    """Feed the logged commands (and arming) to ``vehicle`` in order (a bare model through
    :class:`ModelVehicle`: it arms by itself); returns its states."""
    out = np.empty_like(run.states)
    vehicle = as_session_vehicle(vehicle)
    for i, command in enumerate(run.commands):
        vehicle.set_armed(True if run.armed is None else run.armed[i])
        out[i] = vehicle.step(command)
        if on_step is not None:
            on_step(i, out[i])
    return out


class OperatorSession:
    """One operator session: controls -> command -> vehicle -> state -> recorder.

    The vehicle is armed only while the operator has it armed (``m``): the controls start
    disarmed, and every step first brings the vehicle's arming in line with them.  If the
    vehicle refuses to arm (a board that does not answer), the controls fall back to
    disarmed and :attr:`events` says why."""

    def __init__(self, vehicle: SessionVehicle, controls: OperatorControls,
                 recorder: Recorder | None = None, autopilot=None, failsafe_settings=None,
                 arming_check: int | None = None):
        self.vehicle = as_session_vehicle(vehicle)  # a bare model through ModelVehicle
        # the vehicle failsafes and pre-arm checks: sim.operator.failsafe, the one implementation
        # (mavlink serve's too), on the board's reports (vehicle.health()); ArduSub's
        # defaults as sim.operator.failsafe declares them unless given
        self.failsafe_settings = failsafe_settings if failsafe_settings is not None \
            else HealthSettings()
        self.health_failsafes = HealthFailsafes(self.failsafe_settings)
        self.arming_check = ARMING_CHECK_ALL if arming_check is None else int(arming_check)
        self.surfacing = False  # the "surface" action runs (sim.operator.failsafe.surface_command)
        # (vehicle time, sim.operator.failsafe.FailsafeEvent) of every failsafe event, in order
        self.failsafe_events: list = []
        self.controls = controls
        self.recorder = recorder
        # sim.control.autopilot.Autopilot: with one, h/j/k and SPACE engage its modes (controls.assist)
        self.autopilot = autopilot
        if autopilot is not None:
            controls.settings.assist = True
        self.assist_mode: str | None = None  # the mode the autopilot runs now
        self.state = np.zeros(N_STATE)  # SI, sim.core.states.STATE_NAMES order
        # what the session knows of the state (sim.model.estimation): measured, estimated, unknown
        self.estimate = self.vehicle.estimate()
        self.command = controls.command()
        self.steps = 0
        self.ever_armed = False
        self.events: list[str] = []
        self._pending_key = ""

    @property
    def session_time_s(self) -> float:
        return self.steps * float(self.vehicle.dt)

    def press(self, key: str, now_s: float) -> None:
        est = self.estimate
        if ALIASES.get(key, key) == "space" and self.controls.armed and self._open_loop_brake(now_s):
            self._pending_key = "space"
            return
        self.controls.press(key, now_s,
                            surge_speed=float(self.state[IU]) if est.valid(IU) else 0.0,
                            yaw_rate=float(self.state[IR]) if est.valid(IR) else 0.0)
        self._pending_key = self.controls.last_key

    def _open_loop_brake(self, now_s: float) -> bool:
        """SPACE where the auto-brake cannot run (no speed estimate, no depth): the reversed
        wave for the min-time duration predicted from the last command, then flat fins
        (``sim.control.modes.OpenLoopBrake``); says so.  False: the closed-loop brake can run."""

        problem = mode_problem("auto_brake", self.estimate, "auto-brake")
        if problem is None:
            return False
        pilot = self.autopilot
        if pilot is None:  # no model to predict with: the manual brake watches the speed
            if self.estimate.valid(IU):
                return False
            self.controls.neutral()
            self.events.append(f"brake: {problem}; no model to time a blind brake: flat fins")
            return True
        right, left = self.controls.wave_freqs()
        amplitude = self.controls.amplitude_deg
        if self.assist_mode is not None:  # the autopilot was driving: brake what it sent
            right, left = pilot.command.right.freq_hz, pilot.command.left.freq_hz
            amplitude = 0.5 * (pilot.command.right.amplitude_deg + pilot.command.left.amplitude_deg)
            pilot.disengage()
            self.assist_mode = None
        plan = OpenLoopBrake.plan(pilot.brake_predictor, 0.5 * (right + left), amplitude,
                                  pilot.params, pilot.chart)
        self.controls.start_timed_brake(now_s, plan.freq_hz, plan.duration_s)
        self.events.append(
            f"brake OPEN LOOP ({problem}): reversed wave {abs(plan.freq_hz):g} Hz for "
            f"{plan.duration_s:.2f} s, predicted from {plan.from_speed_m_s:.2f} m/s, then flat fins"
            if plan.duration_s > 0 else f"brake: {problem}; the fins were not driving: flat fins")
        return True

    def _sync_arming(self) -> None:
        wanted = self.controls.armed
        if wanted and not self.vehicle.armed:
            # ArduSub's pre-arm checks (sim.operator.failsafe.prearm_failure): refused with the first
            # failing one's "PreArm: ..." line, and the session stays disarmed
            why = self.vehicle.prearm_failure(self.failsafe_settings.batt_low_volt,
                                              self.arming_check)
            if why is not None:
                self.controls.armed = False
                self.controls.assist = None
                self.controls.neutral()
                self.events.append(why)
                return
        if wanted and not self.vehicle.armed:
            self.surfacing = False  # a new arm: the operator's again
        if self.vehicle.set_armed(wanted) != wanted:
            self.controls.armed = False
            why = self.vehicle.link_error
            self.events.append("the vehicle did not arm" + (f": {why}" if why else ""))
        self.ever_armed |= self.controls.armed

    def _assist(self, now: float) -> None:
        """Bring the autopilot in line with the operator: engage (if the estimate has what
        the mode needs, ``sim.control.modes``), disengage, drop a mode whose source went stale (to
        manual with neutral sticks, saying why), nudge."""
        import math

        pilot, wanted = self.autopilot, self.controls.assist if self.controls.armed else None
        if self.assist_mode is not None and wanted == self.assist_mode:
            problem = mode_problem(self.assist_mode, self.estimate)
            if problem is None and self.assist_mode == "auto_brake" and \
                    getattr(pilot, "_brake_phase", None) == "hold" and \
                    not self.estimate.fresh("position"):
                problem = "stopped; no position source to hold the point"
            if problem is not None:
                label = MODES[self.assist_mode].label
                pilot.disengage()
                self.assist_mode = None
                self.controls.assist = None
                self.controls.neutral()
                self.events.append(f"{label} off: {problem} -- manual, neutral sticks")
                wanted = None
        if wanted != self.assist_mode:
            if wanted is None:
                pilot.disengage()
            else:
                problem = mode_problem(wanted, self.estimate)
                if problem is not None:
                    self.events.append(f"refused: {problem}")
                    self.controls.assist = self.assist_mode  # what ran before goes on
                    wanted = self.assist_mode
                else:
                    speed = max(float(self.state[IU]), 0.0)
                    setpoints = ({"speed_m_s": speed} if wanted in ("heading_hold", "depth_hold")
                                 else {})
                    pilot.engage(wanted, self.state, now, **setpoints)
                    self.events.append(f"assist: {wanted.replace('_', ' ')}")
            self.assist_mode = wanted
        nudges, self.controls.nudges = self.controls.nudges, []
        if pilot.mode is None:
            return
        for what, amount in nudges:  # through the autopilot's set-point interface
            if what == "heading":
                pilot.turn_heading(math.radians(amount))
            elif what == "speed":
                pilot.set_speed(pilot.speed_target + amount, 0.0, 0.3, cruise=False)
            elif what == "depth":
                pilot.change_depth(amount)
            else:  # the held point, moved along the body's axes
                ahead, left = (amount, 0.0) if what == "x" else (0.0, amount)
                pilot.move_point(ahead, left, float(self.state[IPSI]))

    # --- the vehicle failsafes (sim.operator.failsafe) ----------------------------------------------
    def _failsafe_tick(self, now: float) -> None:
        """This step's failsafe events (sim.operator.failsafe.HealthFailsafes on the board's last
        reports) and their actions: warn (an event line), disarm (flat fins, disarmed now),
        surface (sim.operator.failsafe.surface_command until surfaced, then disarmed)."""

        try:
            health = self.vehicle.health()
        except InputError:
            health = Health()  # unknown, never "fine": the pre-arm check refuses then
        est = self.estimate
        tilt = tilt_error_deg(float(est.mean[IPHI]), float(est.mean[ITHETA])) if (
            est.valid(IPHI) and est.valid(ITHETA)) else None
        depth_fresh = None
        if not self.vehicle.in_process and est.ages_s.get("depth") is not None:
            depth_fresh = est.fresh("depth")  # the in-process model's depth never goes stale
        armed = self.controls.armed
        for ev in self.health_failsafes.tick(now, health, armed, tilt,
                                             armed and self.assist_mode is not None,
                                             depth_fresh):
            self.failsafe_events.append((now, ev))
            if ev.action == "surface" and self.controls.armed:
                self.events.append(f"FAILSAFE {ev.text}: surfacing")
                self._drop_assist()
                self.surfacing = True
            elif ev.action == "disarm" and self.controls.armed:
                self.events.append(f"FAILSAFE {ev.text}: disarmed, flat fins")
                self._failsafe_disarm()
            elif ev.kind == "leak_cleared":
                self.events.append(ev.text)
            else:  # a warning (or an action that needs the vehicle armed, and it is not)
                self.events.append(f"FAILSAFE {ev.text}")

    def _drop_assist(self) -> None:
        if self.autopilot is not None and self.assist_mode is not None:
            self.autopilot.disengage()
        self.assist_mode = None
        self.controls.assist = None
        self.controls.neutral()

    def _failsafe_disarm(self) -> None:
        """Disarmed now, flat fins (the vehicle told at once, not on the next key)."""
        self._drop_assist()
        self.surfacing = False
        self.controls.armed = False
        self._sync_arming()

    def _surface_command(self) -> FinCommand:
        """The "surface" action: the climbing wave while the measured depth is deeper than
        sim.operator.failsafe's limit; at the surface, or with no depth measured, flat fins and
        disarmed (sim.operator.failsafe.surface_command says why)."""

        est = self.estimate
        depth = -float(est.mean[IZ]) if est.valid(IZ) and (
            self.vehicle.in_process or est.fresh("depth")) else None
        command = surface_command(depth)
        if command is None:
            self.events.append("surface: " + ("at the surface" if depth is not None
                                              else "no depth measured") + ", disarmed")
            self._failsafe_disarm()
            return self.controls.command()
        return command

    def failsafe_banner(self) -> str | None:
        """The failsafes active now, for the screen's banner (None: none)."""
        active = sorted(self.health_failsafes.active)
        surfacing = self.surfacing and self.controls.armed
        if not active and not surfacing:
            return None
        words = [a.replace("_", " ") for a in active] + (["surfacing"] if surfacing else [])
        return "FAILSAFE: " + ", ".join(words)

    def assist_text(self) -> str:
        """The autopilot's mode and set-points, for the screen."""
        import math

        pilot = self.autopilot
        if pilot is None or pilot.mode is None:
            return "manual"
        if pilot.mode == "station_keep" or getattr(pilot, "station", False):
            x, y = pilot.position_target
            return (f"{pilot.mode.replace('_', ' ')}: X {x:+.2f} m, Y {y:+.2f} m, ψ "
                    f"{math.degrees(pilot.heading_target) % 360:.0f}°, depth {pilot.depth_target:.2f} m")
        return (f"{pilot.mode.replace('_', ' ')}: ψ {math.degrees(pilot.heading_target) % 360:.0f}°,"
                f" depth {pilot.depth_target:.2f} m, speed {pilot.speed_target:.2f} m/s")

    def step(self) -> np.ndarray:
        now = self.vehicle.time
        est = self.estimate
        self.controls.update(now, float(self.state[IU]) if est.valid(IU) else 0.0,
                             float(self.state[IR]) if est.valid(IR) else 0.0)
        why = self.vehicle.board_disarmed()
        if why is not None and self.controls.armed:
            # the board's own fresh status says disarmed (a restart, a failsafe): so are we --
            # the banner must never say ARMED over a disarmed board, nor re-arm it unasked
            self.controls.armed = False
            self.controls.assist = None
            self.events.append(f"the board is disarmed ({why}): press m to arm")
        self._failsafe_tick(now)
        self._sync_arming()
        if self.autopilot is not None:
            self._assist(now)
        if self.surfacing and self.controls.armed:
            self.command = self._surface_command()
        elif self.assist_mode is not None:  # armed, assisted: the autopilot sets the fins
            self.command = self.autopilot.update(now, self.state)
        else:
            self.command = self.controls.command()
        self.state = self.vehicle.step(self.command)
        self.estimate = self.vehicle.estimate()
        self.steps += 1
        if self.recorder is not None:
            known = self.estimate.all_known and not self.estimate.sigma.any()
            self.recorder.write(self.vehicle.time,
                                self.state if known else self.estimate.state_or_nan(),
                                self.command, self.controls.armed, self._pending_key,
                                self.session_time_s, None if known else self.estimate.sigma)
        self._pending_key = ""
        return self.state


_STATE_KEYS = STATE_NAMES


def session_summary(session: OperatorSession, wall_s: float, pacer: Pacer | None = None,
                    record: str | Path | None = None, stopped_by: str | None = None,
                    stop_problem: str | None = None) -> dict:
    """What a session did, for the CLI's table or JSON: time, final state, arming (a session
    that never armed says so), the link's last word and the pacing figures."""
    state = session.estimate.state_or_nan()  # unknown components: None, never 0
    vehicle = session.vehicle
    out = {
        "target": vehicle.target,
        "sim_time_s": vehicle.time,
        "session_time_s": session.session_time_s,
        "wall_time_s": wall_s,
        "final_state": dict(zip(_STATE_KEYS, (None if math.isnan(v) else float(v)
                                              for v in state), strict=True)),
        "final_heading_deg": None if math.isnan(state[IPSI]) else math.degrees(float(state[IPSI])),
        "armed": session.controls.armed,
        "arming": "armed during the session" if session.ever_armed else
                  "never armed (nothing moved: press m to arm)",
        "stopped_by": stopped_by or ("q" if session.controls.quit else "end of script"),
        "safe_stop": "confirmed: flat fins, disarmed" if stop_problem is None else
                     f"NOT CONFIRMED: {stop_problem}",
        "events": list(session.events),
        "failsafes": [{"time_s": at, "kind": ev.kind, "action": ev.action, "text": ev.text}
                      for at, ev in session.failsafe_events],
        "log": str(record) if record else None,
    }
    link = vehicle.link_state()
    if link is not None:  # a bare model has no link
        out["link"] = link.text()
    if pacer is not None:
        out.update(realtime_factor=pacer.realtime_factor(),
                   lateness_p50_ms=1e3 * pacer.lateness_percentile(50),
                   lateness_p99_ms=1e3 * pacer.lateness_percentile(99),
                   dropped_steps=pacer.dropped)
    return out


def parse_key_script(path: str | Path) -> list[tuple[float, str]]:
    """Lines ``SECONDS KEY`` (``#`` comments allowed); KEY is a character or a name
    (space, up, down, left, right) of :data:`sim.operator.controls.KNOWN_KEYS`."""

    path = Path(path)
    lines = read_text(path, "key script").splitlines()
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
        if at > MAX_DURATION_S:
            raise InputError(f"{path}:{number}: time {at:g} s is beyond the longest session "
                             f"({MAX_DURATION_S:g} s)")
        if events and at < events[-1][0]:
            raise InputError(f"{path}:{number}: times must not decrease")
        if ALIASES.get(parts[1], parts[1]) not in KNOWN_KEYS:
            raise InputError(f"{path}:{number}: unknown key {parts[1]!r} (keys: "
                             f"{' '.join(sorted(KNOWN_KEYS))})")
        events.append((at, parts[1]))
    return events


class InputSink(Protocol):
    """What an input device feeds: the one input interface of :class:`PhysicsLoop`."""

    def key(self, name: str) -> None: ...

    def axis(self, name: str, value: float) -> None: ...

    @property
    def armed(self) -> bool: ...

    def event(self, text: str) -> None: ...


class InputDevice(Protocol):
    """A source of operator input: a terminal keyboard, a gamepad, a key script, a ground
    station's pilot input.  :class:`PhysicsLoop` calls :meth:`poll` at the start of every
    step with the session's clock (steps × dt); the device feeds what it has to ``sink``
    and must not block.  ``realtime``: its input comes from the world (a person, a socket),
    so the loop must be paced to the wall clock; a key script is not, and runs as fast as
    the model steps."""

    realtime: bool

    def poll(self, now_s: float, sink: InputSink) -> None: ...

    def close(self) -> None: ...


class KeyScript:
    """The keys of :func:`parse_key_script` as an input device: each key is fed at the first
    step whose session time has reached it."""

    realtime = False

    def __init__(self, events: Iterable[tuple[float, str]]):
        self.events = list(events)
        self.index = 0

    def poll(self, now_s: float, sink: InputSink) -> None:
        while self.index < len(self.events) and self.events[self.index][0] <= now_s + 1e-12:
            sink.key(self.events[self.index][1])
            self.index += 1

    def close(self) -> None:
        pass


def run_scripted(session: OperatorSession, events: Iterable[tuple[float, str]],
                 duration_s: float, pacer: Pacer | None = None,
                 on_step: Callable[[OperatorSession], None] | None = None) -> None:
    """Run a key script until ``duration_s`` of session time: the same :class:`PhysicsLoop`
    as a live session, fed by a :class:`KeyScript`, in this thread, unpaced (simulated time)
    or paced to the wall clock if ``pacer``."""
    PhysicsLoop(session, pacer, [KeyScript(events)]).run(duration_s, on_step)


class PhysicsLoop:
    """A session's physics loop, live and headless alike.

    Every input device feeds it through one interface (:class:`InputSink`: :meth:`key`,
    :meth:`axis`, and what a device may read back, :attr:`armed`, or say, :meth:`event`):
    each step first polls the devices (:class:`InputDevice`), then applies what they and any
    other thread fed, then steps the session.  With a ``pacer`` the steps are locked to the
    wall clock (:class:`Pacer`); without one the loop runs on the session's own clock (steps
    × dt) as fast as the model steps -- deterministic, so a key script's run is the same on
    every machine; a device whose input comes from the world (``realtime``) needs a pacer.

    :meth:`run` runs it in the calling thread (a headless run), :meth:`start` in a thread of
    its own (the live screen draws from the main thread; :meth:`snapshot` is what it draws,
    taken under the lock).  The track keeps ``track_hz`` points a second (a ring of
    65,536)."""

    def __init__(self, session: OperatorSession, pacer: Pacer | None = None,
                 devices: Iterable[InputDevice] = (), track_hz: float = 10.0):
        import threading
        from collections import deque

        self.session = session
        self.pacer = pacer
        self.devices = list(devices)
        live = [type(d).__name__ for d in self.devices if getattr(d, "realtime", False)]
        if live and pacer is None:
            raise ValueError(f"{live[0]} feeds input from the world: the loop needs a pacer")
        self._pending: deque[tuple[str, str, float]] = deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._track = np.zeros((1 << 16, 2))
        self._track_len = 0
        self._decimate = max(1, int(round(1.0 / (float(session.vehicle.dt) * track_hz))))
        self._thread = threading.Thread(target=self.run, name="squidctl-physics", daemon=True)

    # --- the input interface (InputSink) -------------------------------------------------
    def key(self, name: str) -> None:
        with self._lock:
            self._pending.append(("key", name, 1.0))

    def axis(self, name: str, value: float) -> None:
        with self._lock:
            self._pending.append(("axis", name, value))

    @property
    def armed(self) -> bool:
        """Whether the operator's controls are armed after the last step (a vehicle that
        refused to arm reads False): a device that was asked to arm answers from this."""
        return self.session.controls.armed

    def event(self, text: str) -> None:
        self.session.events.append(text)

    # --- running -------------------------------------------------------------------------
    def run(self, duration_s: float | None = None,
            on_step: Callable[[OperatorSession], None] | None = None) -> None:
        """Step until q, :meth:`stop` or ``duration_s`` of session time."""
        session, pacer = self.session, self.pacer
        if pacer is not None:
            pacer.start()
        steps = 0
        while not self._stop.is_set() and not session.controls.quit:
            if duration_s is not None and session.session_time_s >= duration_s - 1e-12:
                break
            if pacer is not None:
                pacer.wait()
            now = session.session_time_s
            for device in self.devices:
                device.poll(now, self)
            with self._lock:
                while self._pending:
                    kind, name, value = self._pending.popleft()
                    if kind == "key":
                        # stamped with the vehicle's clock, the one the controls' update()
                        # reads (a held key's timeout on a board's own clock)
                        session.press(name, session.vehicle.time)
                    else:
                        session.controls.axis(name, value)
            if session.controls.quit:
                break
            # the step itself runs outside the lock: a board that has gone silent makes a
            # lockstep step wait (up to its timeout), and the screen must keep drawing
            state = session.step()
            if steps % self._decimate == 0:
                with self._lock:
                    self._track[self._track_len % len(self._track)] = state[IX], state[IY]
                    self._track_len += 1
            steps += 1
            if on_step is not None:
                on_step(session)

    def start(self) -> None:
        """:meth:`run` (no end of its own) in the physics thread."""
        self._thread.start()

    @property
    def running(self) -> bool:
        return self._thread.is_alive() and not self._stop.is_set()

    def request_stop(self) -> None:
        """Ends :meth:`run` after the step under way; thread-safe, and what a signal handler
        calls (it waits for nothing)."""
        self._stop.set()

    def stop(self, timeout: float = 2.0) -> None:
        """:meth:`request_stop`, then wait for the physics thread if there is one."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def final_step(self) -> None:
        """After :meth:`stop`: one last step disarmed, flat fins (recorded as such)."""
        self.session.controls.armed = False
        self.session.step()

    def snapshot(self) -> tuple[np.ndarray, FinCommand, OperatorControls, np.ndarray]:
        """(state, command, controls, track xy) as one consistent picture."""
        import copy

        with self._lock:
            n = min(self._track_len, len(self._track))
            return (self.session.state.copy(), self.session.command,
                    copy.copy(self.session.controls), self._track[:n].copy())
