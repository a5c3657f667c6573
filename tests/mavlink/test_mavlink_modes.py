"""ArduSub's modes over the wire (protocols.ground.gcs_bridge + sim.control.pilot_modes): a pymavlink ground
station switches MANUAL → ALT_HOLD / POSHOLD / GUIDED and the simulated squid holds, in real
time on 127.0.0.1."""

from __future__ import annotations

import time

import pytest

from tests.support.ground import mavutil

pytestmark = pytest.mark.slow  # bridges on the wall clock (tests/conftest.py)


def _set_mode(client, number):
    """DO_SET_MODE, resent as a ground station does (MAVLink's command protocol): on a loaded
    machine one UDP command can go unanswered within the first wait."""
    for attempt in range(3):
        client.conn.mav.command_long_send(1, 1, 176, 0, 1, number, 0, 0, 0, 0, 0)
        try:
            return client.wait("COMMAND_ACK", 2.0, lambda m: m.command == 176)
        except AssertionError:
            if attempt == 2:
                raise


def _position(client):
    client.pump()
    return client.wait("LOCAL_POSITION_NED", 2.0)


def test_alt_hold_is_accepted_shown_and_holds_depth(served):
    mu = mavutil()
    c = served.client
    assert _set_mode(c, 2).result == mu.mavlink.MAV_RESULT_ACCEPTED
    hb = c.wait("HEARTBEAT", 2.0, lambda m: m.custom_mode == 2)
    assert mu.mode_string_v10(hb) == "ALT_HOLD"  # what MAVProxy prints
    assert c.arm().result == mu.mavlink.MAV_RESULT_ACCEPTED
    p0 = _position(c)
    c.drive(6.0, x=1000)  # forward at full stick (0.2 m/s), throttle centred
    p1 = _position(c)
    assert p1.x - p0.x > 0.3
    assert abs(p1.z - p0.z) < 0.02  # NED z: the depth held
    c.drive(4.0, x=1000, z=1000)  # throttle up: the depth set-point rises at 0.04 m/s
    p2 = _position(c)
    assert p2.z < p1.z - 0.01  # 460 kg with heave added mass: the depth follows slowly


def test_poshold_holds_the_point(served):
    mu = mavutil()
    c = served.client
    assert _set_mode(c, 16).result == mu.mavlink.MAV_RESULT_ACCEPTED
    c.wait("HEARTBEAT", 2.0, lambda m: m.custom_mode == 16)
    assert c.arm().result == mu.mavlink.MAV_RESULT_ACCEPTED
    p0 = _position(c)
    c.drive(5.0)  # sticks centred
    p1 = _position(c)
    assert abs(p1.x - p0.x) < 0.02 and abs(p1.y - p0.y) < 0.02 and abs(p1.z - p0.z) < 0.02


def test_guided_goes_to_a_position_target(served):
    mu = mavutil()
    c = served.client
    assert _set_mode(c, 4).result == mu.mavlink.MAV_RESULT_ACCEPTED
    assert c.arm().result == mu.mavlink.MAV_RESULT_ACCEPTED
    c.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b110111111000, 1.0, 0.0, 0.1,
                                                  0, 0, 0, 0, 0, 0, 0, 0)
    c.drive(14.0)
    p = _position(c)
    assert abs(p.x - 1.0) < 0.1 and abs(p.y) < 0.1 and abs(p.z - 0.1) < 0.03


def test_unavailable_modes_are_denied_with_a_reason(served):
    mu = mavutil()
    c = served.client
    assert _set_mode(c, 1).result == mu.mavlink.MAV_RESULT_DENIED  # ACRO
    # the STATUSTEXT goes out just before the ACK (pymavlink keeps the last of each type)
    text = c.conn.messages.get("STATUSTEXT")
    assert text is not None and "ACRO is not available" in text.text
    hb = c.wait("HEARTBEAT", 2.0)
    assert mu.mode_string_v10(hb) == "MANUAL"
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:  # a position target outside GUIDED is refused
        c.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b110111111000, 1.0, 0.0, 0.0,
                                                      0, 0, 0, 0, 0, 0, 0, 0)
        time.sleep(0.2)
    c.wait("STATUSTEXT", 2.0, lambda m: "GUIDED" in m.text)
