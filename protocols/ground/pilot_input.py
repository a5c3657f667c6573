"""A ground station's pilot input (MAVLink MANUAL_CONTROL over UDP) as an operator input device.

:class:`MavlinkPilot` is an input device of :class:`sim.operator.realtime.PhysicsLoop` (the
``sim.operator.realtime.InputDevice`` protocol): at each step the loop polls it, and it feeds what the
ground station sent into the same ``key()``/``axis()`` the terminal keyboard and the gamepad
feed, so ``squidctl teleop --pilot udpin:127.0.0.1:14550`` drives the session's vehicle from
QGroundControl's or MAVProxy's joystick, beside the keyboard, live or headless.

The meaning is the ground-station bridge's (:mod:`protocols.ground.gcs_core`, ArduSub's
conventions):

* ``x`` (±1000) -> the ``surge`` axis (x/1000 of the operator's surge limit, signed);
  inside the neutral band (±50) ``x`` and ``r`` count as centred (0);
* ``r`` (±1000, > 0 turns right) -> the ``turn`` axis, −r/1000 (the controls' turn > 0 turns
  left, the model's r > 0);
* ``z`` (0..1000, 500 neutral) -> the ``depth`` axis, (500 − z)/500 (below 500 goes deeper:
  θc > 0 descends, Fig. 4.7);
* ``y`` has no actuator on Model-4 and is ignored; INT16_MAX marks an axis the sender does
  not drive (MAVLink's "invalid") and counts as neutral;
* buttons, edge-triggered (gcs_core.PilotSettings's layout): brake -> SPACE, stop -> x,
  disarm, arm.  After a brake or a stop the sticks must come back to neutral before they
  drive again, so a held stick does not restart the vehicle by surprise.

Arming: only the operator's ``m`` or the ground station's arm (COMMAND_LONG
MAV_CMD_COMPONENT_ARM_DISARM, answered with COMMAND_ACK once the session has armed or refused,
or the arm button) arms; stick input never does, and the session starts disarmed.

Stale input: a MANUAL_CONTROL frame older than :data:`STALE_AFTER_S` (0.5 s) is never applied
-- its age is counted from the kernel's receive time of the datagram (SO_TIMESTAMP), so a
frame that waited in the socket while the loop was held up is dropped, not acted on late --
and 0.5 s after the last fresh frame the sticks go back to zero (one ``axis`` of 0 each, an
event on the session's screen).  Axes are fed only when they change, so a ground station
streaming centred sticks does not undo the keyboard's latched steps.

A HEARTBEAT goes out at 1 Hz (MAV_TYPE_SUBMARINE, ArduSub's MANUAL, the armed flag) to the
ground station (``udpout:HOST:PORT``) or to the last sender (``udpin:HOST:PORT``), so it sees a
vehicle to send its joystick to.
"""

from __future__ import annotations

import time

from protocols.ground import gcs_core as core
from protocols.ground.gcs_bridge import (
    CUSTOM_MODE_MANUAL,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    MAV_STATE_ACTIVE,
    MAV_STATE_STANDBY,
    MAV_TYPE_SUBMARINE,
    MODE_FLAG_CUSTOM,
    MODE_FLAG_MANUAL_INPUT,
    MODE_FLAG_SAFETY_ARMED,
)
from protocols.links.transport import GcsLink, parse_gcs_url
from protocols.wire.dialect import load

STALE_AFTER_S = 0.5  # a pilot frame older than this is never applied; then the sticks go to 0
HEARTBEAT_PERIOD_S = 1.0
PILOT_KINDS = ("udpin", "udpout")  # of protocols.links.transport.GCS_SCHEMES: datagrams only


def parse_pilot_url(url: str) -> tuple[str, str, int]:
    """('udpin' | 'udpout', host, port) of a --pilot URL; InputError if malformed.  An omitted
    host is 127.0.0.1; port 0 (udpin) picks a free port (the --gcs parser's rules)."""
    return parse_gcs_url(url, flag="--pilot", kinds=PILOT_KINDS)


class _Writer:
    """What pymavlink's MAVLink object writes to: the ground station, if we know where."""

    def __init__(self, pilot: MavlinkPilot):
        self.pilot = pilot

    def write(self, data: bytes) -> None:
        self.pilot.link.write(bytes(data))  # nobody listening yet: a heartbeat lost, never the loop


class MavlinkPilot:
    """MANUAL_CONTROL from a ground station as a ``sim.operator.realtime.InputDevice`` (see the module
    docstring).  ``clock``: wall-clock seconds (``time.time``, the kernel's receive times are
    on it); tests pass another to age frames without waiting."""

    realtime = True

    def __init__(self, url: str, system_id: int = 1, component_id: int = 1,
                 settings: core.PilotSettings | None = None, clock=time.time):

        # the kernel stamps each datagram on arrival: a frame's age is known even when the
        # loop read it late (without the option, a frame is as old as its reading)
        self.link = GcsLink(url, flag="--pilot", kinds=PILOT_KINDS, timestamps=True)
        self.system_id = system_id
        self.component_id = component_id
        self.settings = settings or core.PilotSettings()
        self.clock = clock
        self.url = self.link.where
        self.mav = load().MAVLink(_Writer(self), srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True  # a bad frame is dropped, never raised
        self._buttons = core.PilotButtons(self.settings)  # edge-triggered, brake/stop latch
        self._fed = {"surge": 0.0, "turn": 0.0, "depth": 0.0}  # what the controls were given
        self._last_fresh: float | None = None  # receive time of the last frame applied
        self._stale = True  # no fresh input: the sticks are at zero
        self._arm_ack = False  # an arm command waits for the session's answer
        self._next_heartbeat = 0.0
        self.manual_controls = 0  # frames applied
        self.stale_frames = 0  # frames dropped for their age
        self.timeouts = 0  # times the sticks went to zero for want of input

    # --- reading --------------------------------------------------------------------------
    def _read(self) -> list[tuple[bytes, float]]:
        """Pending datagrams with their receive times (bounded: a flood must not starve the
        physics)."""
        return [(data, self.clock() if received is None else received)
                for data, received in self.link.read_stamped()]

    @property
    def sock(self):
        """The socket the ground station's frames arrive on (for a ``select``)."""
        return self.link.sock

    @property
    def peer(self) -> tuple[str, int] | None:
        return self.link.peer

    # --- sim.operator.realtime.InputDevice ---------------------------------------------------------
    def poll(self, now_s: float, sink) -> None:
        now = self.clock()
        if self._arm_ack:  # the step after the arm: the session armed, or refused
            self._arm_ack = False
            self.mav.command_ack_send(MAV_CMD_COMPONENT_ARM_DISARM,
                                      MAV_RESULT_ACCEPTED if sink.armed else MAV_RESULT_FAILED)
        for data, received in self._read():
            try:
                messages = self.mav.parse_buffer(data) or []
            except Exception:  # pymavlink raises on some malformed input even when robust
                continue
            for msg in messages:
                self._handle(msg, received, now, sink)
        if (not self._stale and self._last_fresh is not None
                and now - self._last_fresh > STALE_AFTER_S):
            self._stale = True
            self.timeouts += 1
            for name in ("surge", "turn", "depth"):
                self._feed(sink, name, 0.0)
            sink.event(f"pilot input: no MANUAL_CONTROL for {STALE_AFTER_S:g} s, sticks to zero")
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD_S
            armed = sink.armed
            self.mav.heartbeat_send(
                MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA,
                MODE_FLAG_CUSTOM | MODE_FLAG_MANUAL_INPUT | (MODE_FLAG_SAFETY_ARMED if armed else 0),
                CUSTOM_MODE_MANUAL, MAV_STATE_ACTIVE if armed else MAV_STATE_STANDBY, 3)

    def close(self) -> None:
        self.link.close()

    def summary(self) -> dict:
        """For the session summary."""
        return {"pilot": {"url": self.url, "manual_controls": self.manual_controls,
                          "stale_frames_dropped": self.stale_frames,
                          "sticks_zeroed_for_silence": self.timeouts}}

    # --- messages -------------------------------------------------------------------------
    def _handle(self, msg, received: float, now: float, sink) -> None:
        name = msg.get_type()
        if name == "MANUAL_CONTROL":
            if msg.target != self.system_id:  # as ArduSub: only input addressed to us drives
                return
            if now - received > STALE_AFTER_S:
                self.stale_frames += 1  # never applied: it says where the sticks were
                return
            self._manual_control(msg, sink)
            self.manual_controls += 1
            if self._stale:
                self._stale = False
                sink.event("pilot input: MANUAL_CONTROL from the ground station")
            self._last_fresh = received if self._last_fresh is None else max(self._last_fresh,
                                                                              received)
        elif name == "COMMAND_LONG":
            if msg.target_system not in (0, self.system_id) or msg.target_component not in (
                    0, self.component_id):
                return
            if msg.command != MAV_CMD_COMPONENT_ARM_DISARM:
                self.mav.command_ack_send(msg.command, MAV_RESULT_UNSUPPORTED)
            elif msg.param1 == 1.0:
                sink.key("arm")
                self._arm_ack = True  # answered at the next poll, after the step that armed
            elif msg.param1 == 0.0:
                sink.key("disarm")
                self.mav.command_ack_send(msg.command, MAV_RESULT_ACCEPTED)
            else:
                self.mav.command_ack_send(msg.command, MAV_RESULT_DENIED)

    def _manual_control(self, msg, sink) -> None:
        s = self.settings
        sample = core.input_from_manual_control(msg.x, msg.y, msg.z, msg.r, msg.buttons)
        for key in self._buttons.pressed(sample):
            sink.key(key)
        # the session's controls end their own brake: centred sticks release the latch
        if self._buttons.sticks_drive(sample):  # in the neutral band a stick is exactly 0
            self._feed(sink, "surge", 0.0 if abs(sample.x) < s.neutral_band else sample.x / 1000.0)
            self._feed(sink, "turn", 0.0 if abs(sample.r) < s.neutral_band else -sample.r / 1000.0)
        self._feed(sink, "depth", (500 - sample.z) / 500.0)

    def _feed(self, sink, name: str, value: float) -> None:
        if value != self._fed[name]:
            self._fed[name] = value
            sink.axis(name, value)
