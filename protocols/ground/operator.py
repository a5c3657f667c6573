"""A vehicle as an operator session sees it: ``step(command) -> state``, arming that follows
the operator, and the link's true state.

:class:`SteppedVehicle` wraps any vehicle of :mod:`protocols.client.vehicle` (the in-process model,
the board emulator, the real board) for :class:`sim.operator.realtime.OperatorSession`: it implements
the session's interface, :class:`sim.operator.realtime.SessionVehicle`, over the link-level
:class:`protocols.client.vehicle.Vehicle`, asking the vehicle what it is (its clock, its in-process
model) rather than which class:

* **disarmed at start**: opening it reboots the vehicle (the board boots disarmed) and never
  arms it; :meth:`set_armed` arms or disarms the vehicle when the operator does (``m``, the
  gamepad's Start, a replayed log's ``armed`` column);
* **lockstep or own clock**: in-process and against the emulator the model advances one step
  per call, so a run is deterministic on every target; a real board (or ``board emulate
  --no-lockstep``) keeps its own clock, so each call sends the command and returns the latest
  telemetry, and the session must be paced to the wall clock;
* **a silent board is never a stalled machine**: a lockstep step waits at most
  ``step_timeout_s`` for the board; when the board is silent the step returns the last state
  it had, :meth:`link_state` says LINK LOST with the seconds of silence, and the screen shows
  that instead of "BEHIND REAL TIME".
"""

from __future__ import annotations

import time

import numpy as np

from protocols.client.vehicle import (
    OPERATOR_COMMAND_TTL_S,
    STALE_AFTER_S,
    Clock,
    LinkState,
    Vehicle,
    connect,
)
from protocols.ground.gcs_params import teleop_failsafe_settings
from protocols.ground.tlog import TlogWriter
from protocols.links.transport import scheme_for
from sim.control.autopilot import Autopilot
from sim.core.commands import FinCommand
from sim.core.errors import InputError
from sim.core.states import N_STATE
from sim.model.envelope import envelope_for
from sim.model.params import load_control_gains, resolve_params
from sim.operator.controls import ControlSettings, OperatorControls
from sim.operator.failsafe import ArmingInputs, prearm_failure
from sim.operator.realtime import (
    KeyScript,
    OperatorSession,
    Pacer,
    PhysicsLoop,
    Recorder,
    session_summary,
)


class SteppedVehicle:
    """``step(command) -> state`` over a protocols vehicle (see the module docstring): a
    :class:`sim.operator.realtime.SessionVehicle`."""

    def __init__(self, vehicle: Vehicle, params, step_timeout_s: float = 0.25):
        self.vehicle = vehicle
        self.params = params
        self.dt = float(vehicle.dt)
        # the in-process model: its state is the truth, and it is what warm_up compiles
        self.in_process = vehicle.model is not None
        self.target = "sim" if self.in_process else "board"  # the session summary's name
        self.step_timeout_s = step_timeout_s
        self.lockstep = vehicle.clock().steppable
        self.armed = False
        self.ever_armed = False
        self.link_error: str | None = None  # the last link failure, None while the link is up
        vehicle.reboot()  # at rest and disarmed: nothing moves until the operator arms
        self._state = np.zeros(N_STATE)
        self._armed_at: float | None = None  # monotonic time of our last arm
        self._time = 0.0

    # --- arming ---------------------------------------------------------------------------
    def set_armed(self, armed: bool) -> bool:
        """Arm or disarm the vehicle if that is a change; returns whether it is armed now
        (False if the board refused or did not answer: the operator sees it on screen)."""
        if bool(armed) == self.armed:
            return self.armed
        try:
            if armed:
                self.armed = bool(self.vehicle.arm())
                self.ever_armed |= self.armed
                self._armed_at = time.monotonic()
            else:
                self.armed = False  # whatever the board says: we stop commanding motion
                self.vehicle.disarm()
        except InputError as exc:
            self.link_error = str(exc)
            self.armed = False
        return self.armed

    # --- the failsafe inputs and pre-arm checks (sim.operator.failsafe) ------------------------------
    def health(self):
        """The board's failsafe inputs now (``sim.operator.failsafe.Health``; the in-process model
        has none: all unknown)."""
        return self.vehicle.health()

    def prearm_failure(self, batt_low_volt: float, arming_check: int,
                       mode_problem: str | None = None) -> str | None:
        """ArduSub's pre-arm checks on this vehicle now (``sim.operator.failsafe.prearm_failure``,
        as ``mavlink serve`` runs them): the first failing one's "PreArm: ..." line, or
        None.  The board answering and fresh (its last frame within the link's stale
        limit), no leak, its servo driver healthy and a servo calibration loaded (what the
        board's status and BOARD_INFO say; a vehicle that cannot say is refused), the
        battery above ``batt_low_volt``; teleop arms in manual, so no mode's sensors are
        checked here (an assist key refuses on its own, with why)."""

        silent = self.vehicle.silent_s()
        fresh = silent is not None and silent <= STALE_AFTER_S
        problem = None
        if not fresh:
            problem = "no status yet" if silent is None else f"silent {silent:.1f} s"
        try:
            health = self.health()
            # (driver healthy, calibration loaded): None where the board does not say (not
            # known, refused); the in-process model has no servos to fail (True, True)
            driver_ok, calibrated = self.vehicle.servo_health()
        except InputError as exc:
            return f"PreArm: Board not answering: {exc}"
        return prearm_failure(ArmingInputs(fresh, problem, health, mode_problem, batt_low_volt,
                                           driver_ok, calibrated), int(arming_check))

    # --- stepping -------------------------------------------------------------------------
    def step(self, command):
        try:
            self.vehicle.set_command(command)
            if self.lockstep:
                self._state = self.vehicle.advance(1, timeout=self.step_timeout_s)
            else:
                self._state = self.vehicle.state
            self.link_error = None
        except InputError as exc:  # LinkLostError above all: the board went silent
            # keep the last state (the link state says how old it is); never crash the loop
            self.link_error = str(exc)
        return self._state

    @property
    def time(self) -> float:
        """The vehicle's clock: in lockstep the model's; on a board's own clock, its latest
        time stamp advanced by the time since it arrived (never backwards), so a session's
        rows do not repeat the 10 Hz status time."""
        if self.lockstep:
            return self.vehicle.time
        t = self.vehicle.board_time_now()  # None: no frame with a time stamp yet
        self._time = max(self._time, self.vehicle.time if t is None else t)
        return self._time

    def estimate(self):
        """What is known of the state now (``sim.model.estimation.Estimate``)."""
        return self.vehicle.estimate()

    def board_disarmed(self) -> str | None:
        """Why the board is disarmed while we hold it armed (its fresh status says so: it
        restarted, or a failsafe or another controller disarmed it), else None; then we are
        disarmed too, so that nothing re-arms it unasked.  A status older than our arm (the
        first half second after it) does not count."""
        if not self.armed or self._armed_at is None or time.monotonic() - self._armed_at < 0.5:
            return None
        link = self.vehicle.link_state()
        if link.armed is False:
            self.armed = False
            return f"failsafe {link.failsafe}" if link.failsafe else "board status"
        return None

    def warm_up(self) -> None:
        """Load the compiled model before a paced clock starts, so the first paced steps are
        not late.  Only the in-process model compiles here; a board (or the emulator's
        process) does not, and a real board must not swim a warm-up stroke."""

        if self.vehicle.clock() is not Clock.STEPPED:
            return
        self.step(FinCommand.both(1.0))
        self.reset()

    def reset(self) -> None:
        """Back to rest at the origin, disarmed."""
        self.vehicle.reboot()
        self.armed = False
        self._state = np.zeros(N_STATE)
        self._time = 0.0

    def link_state(self) -> LinkState:
        return self.vehicle.link_state()

    def safe_stop(self) -> str | None:
        """Flat fins and disarmed, whatever state the session ended in; closes the vehicle.
        Returns None when the vehicle confirmed it, else why it could not (a dead link)."""
        problem = None
        try:
            self.vehicle.all_stop()
            self.vehicle.disarm()
        except InputError as exc:
            problem = str(exc)
        finally:
            self.armed = False
            self.vehicle.close()
        return problem


def open_stepped(target: str, rate_hz: float, params, chart="ch4", baud: int = 115200,
                 dt: float | None = None, signing=None, current=None,
                 tlog=None) -> SteppedVehicle:
    """The vehicle behind ``target`` (``sim``, ``loop://``, a board URL), stepping at
    ``1/rate_hz`` (or ``dt``); ``current``: an ocean current for the in-process model;
    ``tlog``: a path to record the board link to (a pymavlink telemetry log)."""
    dt = 1.0 / rate_hz if dt is None else dt
    if tlog is not None:
        check_tlog_target(target)
    vehicle = connect(target, baud=baud, params=params, chart=chart, dt=dt, signing=signing,
                      current=current,
                      command_ttl_s=OPERATOR_COMMAND_TTL_S)
    try:
        if tlog is not None:  # from the first frame on: the reboot below is in the log

            vehicle.record_to(TlogWriter(tlog))
        return SteppedVehicle(vehicle, params)
    except BaseException:
        vehicle.close()
        raise


def check_tlog_target(target: str) -> None:
    """``--tlog`` records a board link: refused where there is none (the in-process model)."""

    if scheme_for(target).name == "sim":
        raise InputError("--tlog records the link to a board: --target sim has none "
                         "(use loop://, board emulate or a board)")


def open_session(target: str, rate_hz: float, params_file=None, chart="ch4", baud: int = 115200,
                 record=None, dt: float | None = None, current=None, assist: bool = True,
                 tlog=None, failsafe_params=None):
    """(vehicle, session) for ``target``: the operator's controls from the vehicle's command
    envelope, disarmed; the autopilot (h/j/k, SPACE's auto-brake) on the vehicle's model and
    the parameter file's [control] gains; a recorder if asked.  ``current``: (vx, vy, vz) m/s
    for the in-process model; ``failsafe_params``: a QGC/Mission Planner parameter file of the
    vehicle failsafes' settings and ARMING_CHECK (``protocols.ground.gcs_params``)."""

    params = resolve_params(params_file)
    failsafe_settings = arming_check = None
    if failsafe_params is not None:  # a bad file fails before the vehicle is opened

        failsafe_settings, arming_check = teleop_failsafe_settings(failsafe_params, params)
    vehicle = open_stepped(target, rate_hz, params, chart, baud, dt=dt, current=current,
                           tlog=tlog)
    try:
        controls = OperatorControls(ControlSettings.for_envelope(envelope_for(params)),
                                    bg_m=params.bg_m)
        autopilot = None
        if assist:

            # warmed before the clock starts: its first engage compiles (~1.8 s)
            autopilot = Autopilot(params, chart, load_control_gains(params_file)).warm_up()
        recorder = Recorder(record) if record else None
    except BaseException:
        vehicle.safe_stop()
        raise
    return vehicle, OperatorSession(vehicle, controls, recorder, autopilot,
                                    failsafe_settings=failsafe_settings,
                                    arming_check=arming_check)


class TeleopRun:
    """One teleop session from start to safe stop, live or headless: the
    :class:`sim.operator.realtime.PhysicsLoop` over ``session`` fed by ``devices``, then the same
    ending whatever ended it (q, the end of a script, a signal, an error): one last step
    disarmed with flat fins when it was cut short or live, the log completed (or left as
    ``LOG.partial`` after an error), the vehicle told to stop, the devices closed, and
    :func:`sim.operator.realtime.session_summary`.

    The loop is paced to the wall clock when asked, when a device feeds input from the world
    (a keyboard, a gamepad, a ground station) and when the vehicle keeps its own clock;
    otherwise it runs on the session's clock, as fast as the model steps."""

    def __init__(self, vehicle: SteppedVehicle, session, devices=(), rate_hz: float = 100.0,
                 paced: bool = False):
        self.vehicle = vehicle
        self.session = session
        self.devices = list(devices)
        self.paced = (paced or not vehicle.lockstep
                      or any(getattr(d, "realtime", False) for d in self.devices))
        self.pacer = Pacer(rate_hz) if self.paced else None
        self.loop = PhysicsLoop(session, self.pacer, self.devices)
        self.stopped_by: str | None = None

    def request_stop(self, why: str) -> None:
        """End the run in order (what a signal handler calls; it waits for nothing)."""
        if self.stopped_by is None:
            self.stopped_by = why
        self.loop.request_stop()

    def run(self, duration_s: float | None = None, front=None, record=None) -> dict:
        """Headless (``front`` None): the loop in this thread until ``duration_s`` of session
        time or q.  Live: the loop in its own thread while ``front(loop)`` (a screen) runs
        here; the run ends when ``front`` returns.  Returns the session summary."""
        import time

        finished = False
        started = time.perf_counter()
        try:
            if self.paced:
                self.vehicle.warm_up()
            if front is None:
                self.loop.run(duration_s)
            else:
                self.loop.start()
                front(self.loop)
            finished = True
        except KeyboardInterrupt:
            self.request_stop("SIGINT")
            finished = True
        finally:
            self.loop.stop()
            problem = None
            try:
                if front is not None or self.stopped_by is not None:
                    self.loop.final_step()  # disarmed, flat fins, recorded as the last step
            finally:
                recorder = self.session.recorder
                if recorder is not None:  # a session that failed leaves LOG.partial only
                    recorder.close() if finished else recorder.abort()
                problem = self.vehicle.safe_stop()
                for device in self.devices:
                    device.close()
        stopped_by = self.stopped_by
        if stopped_by is None and front is None and not self.session.controls.quit and not any(
                isinstance(d, KeyScript) for d in self.devices):
            stopped_by = "end of --duration"  # headless with no script (a ground station's run)
        summary = session_summary(self.session, time.perf_counter() - started, self.pacer,
                                  record, stopped_by, problem)
        for device in self.devices:
            describe = getattr(device, "summary", None)
            if describe is not None:
                summary.update(describe())
        return summary
