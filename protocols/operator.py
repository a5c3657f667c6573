"""A vehicle as an operator session sees it: ``step(command) -> state``, arming that follows
the operator, and the link's true state.

:class:`SteppedVehicle` wraps any vehicle of :mod:`protocols.vehicle` (the in-process model,
the board emulator, the real board) for :class:`sim.realtime.OperatorSession`:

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

import numpy as np

from sim.errors import InputError

from .vehicle import LinkState, connect


class SteppedVehicle:
    """``step(command) -> state`` over a protocols vehicle (see the module docstring)."""

    def __init__(self, vehicle, params, step_timeout_s: float = 0.25):
        self.vehicle = vehicle
        self.params = params
        self.dt = float(vehicle.dt)
        self.target = getattr(vehicle, "kind", "board")
        self.step_timeout_s = step_timeout_s
        self.lockstep = vehicle.supports_lockstep()
        self.armed = False
        self.ever_armed = False
        self.link_error: str | None = None  # the last link failure, None while the link is up
        vehicle.reboot()  # at rest and disarmed: nothing moves until the operator arms
        self._state = np.zeros(12)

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
            else:
                self.armed = False  # whatever the board says: we stop commanding motion
                self.vehicle.disarm()
        except InputError as exc:
            self.link_error = str(exc)
            self.armed = False
        return self.armed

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
        return self.vehicle.time

    def reset(self) -> None:
        """Back to rest at the origin, disarmed."""
        self.vehicle.reboot()
        self.armed = False
        self._state = np.zeros(12)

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
                 dt: float | None = None, signing=None, current=None) -> SteppedVehicle:
    """The vehicle behind ``target`` (``sim``, ``loop://``, a board URL), stepping at
    ``1/rate_hz`` (or ``dt``); ``current``: an ocean current for the in-process model."""
    dt = 1.0 / rate_hz if dt is None else dt
    vehicle = connect(target, baud=baud, params=params, chart=chart, dt=dt, signing=signing,
                      current=current)
    try:
        return SteppedVehicle(vehicle, params)
    except BaseException:
        vehicle.close()
        raise
