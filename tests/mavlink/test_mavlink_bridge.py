"""The MAVLink face end to end over UDP on 127.0.0.1: a pymavlink ground station drives the
simulated squid in real time (protocols.ground.gcs_bridge)."""

from __future__ import annotations

import math
import time

import pytest

from protocols.ground.gcs_bridge import DEFAULT_HOME
from protocols.ground.gcs_params import BRIDGE_PARAMS, VEHICLE_PARAM_IDS
from tests.support.ground import mavutil, start_bridge, stop_bridge

pytestmark = pytest.mark.slow  # bridges on the wall clock (tests/conftest.py)


def _position(client):
    client.pump()
    return client.wait("LOCAL_POSITION_NED", 2.0)


def test_heartbeat_is_an_ardusub_style_submarine_in_manual(served):
    mu = mavutil()
    c = served.client
    first = c.wait("HEARTBEAT", 2.0)
    t0 = time.monotonic()
    c.wait("HEARTBEAT", 2.0)
    c.wait("HEARTBEAT", 2.0)
    period = (time.monotonic() - t0) / 2
    assert first.type == mu.mavlink.MAV_TYPE_SUBMARINE
    assert first.autopilot == mu.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert mu.mode_string_v10(first) == "MANUAL"  # what MAVProxy prints for the mode
    assert not first.base_mode & mu.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert 0.85 < period < 1.15  # 1 Hz
    # the rest of the default telemetry arrives too
    for kind in ("SYS_STATUS", "ATTITUDE", "GLOBAL_POSITION_INT", "VFR_HUD", "SERVO_OUTPUT_RAW"):
        c.wait(kind, 2.0)


def test_arm_forward_yaw_and_depth(served):
    mu = mavutil()
    c = served.client
    ack = c.arm()
    assert ack.result == mu.mavlink.MAV_RESULT_ACCEPTED
    hb = c.wait("HEARTBEAT", 2.0, lambda m: m.base_mode & mu.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.system_status == mu.mavlink.MAV_STATE_ACTIVE

    # full forward: both fins at PILOT_MAX_HZ; LOCAL_POSITION_NED x (north = initial heading) grows
    p0 = _position(c)
    c.drive(2.0, x=1000)
    p1 = _position(c)
    assert p1.x - p0.x > 0.2, (p0, p1)
    assert p1.vx > 0.1
    assert abs(p1.y - p0.y) < 0.02  # straight: the two fins match
    # while running the fins beat: SERVO_OUTPUT_RAW shows rays away from 1500 µs
    servo = c.wait("SERVO_OUTPUT_RAW", 2.0, lambda m: m.port == 0)
    pwm = [getattr(servo, f"servo{i}_raw") for i in range(1, 17)]
    assert max(abs(v - 1500) for v in pwm) > 50

    # yaw right (r > 0) in place: opposite waves turn the vehicle clockwise, NED yaw grows
    a0 = c.wait("ATTITUDE", 2.0)
    c.drive(2.0, r=1000)
    a1 = c.wait("ATTITUDE", 2.0)
    turned = math.remainder(a1.yaw - a0.yaw, 2 * math.pi)
    assert turned > 0.2, (a0.yaw, a1.yaw)
    assert a1.yawspeed > 0.05

    # forward with z below 500: the centre of oscillation tilts the fins and it goes deeper
    p2 = _position(c)
    c.drive(3.0, x=1000, z=0)
    p3 = _position(c)
    assert p3.z - p2.z > 0.03, (p2.z, p3.z)  # NED z is down
    hud = c.wait("VFR_HUD", 2.0)
    assert hud.alt < 0 and abs(hud.alt + c.wait("LOCAL_POSITION_NED", 2.0).z) < 0.05
    gp = c.wait("GLOBAL_POSITION_INT", 2.0)
    assert gp.relative_alt < -20  # mm, below the surface


def test_manual_control_for_another_system_is_ignored(served):
    c = served.client
    c.arm()
    p0 = _position(c)
    c.drive(0.8, x=1000, target=42)
    c.drive(0.8, x=1000, target=0)  # a broadcast is not pilot input either
    p1 = _position(c)
    assert abs(p1.x - p0.x) < 0.01
    assert served.bridge.stats.ignored_targets >= 10 and served.bridge.stats.manual_controls == 0


def test_parameter_list_is_complete_and_param_set_round_trips(served):
    c = served.client
    c.conn.mav.param_request_list_send(1, 1)
    got = {}
    deadline = time.monotonic() + 5.0
    count = None
    while time.monotonic() < deadline and (count is None or len(got) < count):
        msg = c.wait("PARAM_VALUE", max(0.1, deadline - time.monotonic()))
        got[msg.param_id] = msg
        count = msg.param_count
    expected = set(VEHICLE_PARAM_IDS.values()) | {b.param_id for b in BRIDGE_PARAMS}
    assert set(got) == expected and count == len(expected)
    assert sorted(m.param_index for m in got.values()) == list(range(count))
    assert abs(got["BODY_MASS"].param_value - 62.8) < 1e-4  # Table 2.1, as float32

    # a coefficient of the model: the new value comes back and the model uses it
    c.conn.mav.param_set_send(1, 1, b"HYD_DRAG_X", 95.4, 9)
    echo = c.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "HYD_DRAG_X")
    assert echo.param_value == 95.40000152587891  # float32(95.4)
    assert served.bridge.vehicle.model.params.drag_x_kg_m == echo.param_value
    c.conn.mav.param_request_read_send(1, 1, b"HYD_DRAG_X", -1)
    assert c.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "HYD_DRAG_X").param_value == echo.param_value

    # a bridge setting, and a refused value: the old one comes back with a STATUSTEXT
    c.conn.mav.param_set_send(1, 1, b"FS_PILOT_TIMEOUT", 2.5, 9)
    assert c.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "FS_PILOT_TIMEOUT").param_value == 2.5
    assert served.bridge.failsafe.pilot_timeout_s == 2.5
    c.conn.mav.param_set_send(1, 1, b"BODY_MASS", -1.0, 9)
    refused = c.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "BODY_MASS")
    assert abs(refused.param_value - 62.8) < 1e-4
    c.wait("STATUSTEXT", 2.0)


def test_pilot_input_failsafe_fires_at_3_s_and_neutralises_the_fins(served):
    c = served.client
    c.arm()
    c.drive(1.0, x=1000)
    c.manual(x=1000)
    last_input = time.monotonic()  # the last pilot input, timed as it is sent
    for _ in range(200):  # GCS heartbeats go on: only the pilot's input stops
        c.heartbeat()
        time.sleep(0.02)  # read often: the arrival time is what is measured
        c.pump()
        hits = [(t, m) for t, m in c.seen if m.get_type() == "STATUSTEXT"
                and "lost manual control" in m.text]
        if hits:
            break
    assert hits, "no pilot-input failsafe STATUSTEXT"
    fired_after = hits[0][0] - last_input
    assert 2.8 <= fired_after <= 3.2, fired_after  # 3 s ± 0.2 s (ticks are 20 ms)
    # fins neutral: every ray at the centre (1500 µs), the wave stopped
    servo = c.wait("SERVO_OUTPUT_RAW", 2.0, lambda m: m.port == 0)
    assert all(getattr(servo, f"servo{i}_raw") == 1500 for i in range(1, 17))
    assert served.bridge.armed  # FS_PILOT_INPUT = 1: neutral, still armed (ArduSub's default)
    # input comes back: regained, and the sticks drive again
    c.drive(0.5, x=500)
    assert any(m.get_type() == "STATUSTEXT" and "regained" in m.text for _, m in c.seen)
    assert served.bridge.mapper.command().right.freq_hz == 1.0  # x = 500: half of 2 Hz


def test_gcs_heartbeat_failsafe_stops_after_5_s():
    s = start_bridge()
    try:
        c = s.client
        mu = mavutil()
        c.arm()
        s.bridge.failsafe.pilot_action = 0  # isolate the GCS failsafe
        c.drive(0.5, x=1000)
        c.heartbeat()
        last_heartbeat = time.monotonic()
        msg = c.wait("STATUSTEXT", 7.0, lambda m: "GCS heartbeat lost" in m.text)
        assert 4.8 <= time.monotonic() - last_heartbeat <= 5.2
        assert msg.severity == mu.mavlink.MAV_SEVERITY_CRITICAL
        hb = c.wait("HEARTBEAT", 2.0)
        assert not hb.base_mode & mu.mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # stopped: disarmed
    finally:
        stop_bridge(s)


def test_stream_rates_follow_request_data_stream_and_set_message_interval(served):
    c = served.client

    def rate(kind: str, seconds: float = 1.0) -> float:
        c.pump()
        t0 = time.monotonic()
        n = 0
        while time.monotonic() - t0 < seconds:
            if c.conn.recv_match(type=kind, blocking=True, timeout=0.1) is not None:
                n += 1
        return n / seconds

    assert 7 <= rate("ATTITUDE") <= 13  # default 10 Hz
    c.conn.mav.command_long_send(1, 1, 511, 0, 30, 50_000, 0, 0, 0, 0, 0)  # ATTITUDE every 50 ms
    assert c.wait("COMMAND_ACK", 2.0, lambda m: m.command == 511).result == 0
    assert 17 <= rate("ATTITUDE") <= 23
    c.conn.mav.request_data_stream_send(1, 1, 6, 1, 1)  # POSITION stream at 1 Hz
    assert 0.4 <= rate("LOCAL_POSITION_NED", 2.0) <= 1.6
    c.conn.mav.request_data_stream_send(1, 1, 10, 0, 0)  # EXTRA1 (ATTITUDE) off
    assert rate("ATTITUDE", 0.6) * 0.6 <= 1  # at most one already in flight


def test_signing_drops_unsigned_commands():
    key = bytes(range(32))
    s = start_bridge(signing_key=key, client_key=None)
    try:
        c = s.client
        c.conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        time.sleep(0.8)
        c.pump()
        assert "COMMAND_ACK" not in c.latest and not s.bridge.armed
        assert s.bridge.stats.bad_frames >= 1
        c.conn.setup_signing(key, sign_outgoing=True)
        assert c.arm().result == 0 and s.bridge.armed
        assert c.conn.mav.signing.goodsig_count > 0  # the bridge signs what it sends
    finally:
        stop_bridge(s)


def test_ground_station_housekeeping_is_answered(served):
    """What MAVProxy and QGC ask for on connecting: each gets an answer, none a timeout."""
    mu = mavutil()
    c = served.client
    c.conn.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE
    version = c.wait("AUTOPILOT_VERSION", 2.0)
    assert version.capabilities & mu.mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    c.conn.mav.command_long_send(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)  # HOME_POSITION
    home = c.wait("HOME_POSITION", 2.0)
    assert (home.latitude, home.longitude) == tuple(round(v * 1e7) for v in DEFAULT_HOME[:2])
    c.conn.mav.command_long_send(1, 1, 176, 0, 1, 1, 0, 0, 0, 0, 0)  # DO_SET_MODE ACRO: not offered
    assert c.wait("COMMAND_ACK", 2.0, lambda m: m.command == 176).result == mu.mavlink.MAV_RESULT_DENIED
    c.conn.mav.command_long_send(1, 1, 176, 0, 1, 19, 0, 0, 0, 0, 0)  # DO_SET_MODE MANUAL
    assert c.wait("COMMAND_ACK", 2.0, lambda m: m.command == 176).result == mu.mavlink.MAV_RESULT_ACCEPTED
    c.conn.mav.command_long_send(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0)  # a command we lack
    assert c.wait("COMMAND_ACK", 2.0, lambda m: m.command == 31000).result == mu.mavlink.MAV_RESULT_UNSUPPORTED
    c.conn.mav.mission_request_list_send(1, 1)
    assert c.wait("MISSION_COUNT", 2.0).count == 0
    request = [0] * 251
    request[0:2] = [7, 0]
    request[3] = 4  # OpenFileRO @PARAM/param.pck, as MAVProxy sends first
    c.conn.mav.file_transfer_protocol_send(0, 1, 1, request)
    nak = c.wait("FILE_TRANSFER_PROTOCOL", 2.0)
    assert nak.payload[0] == 8 and nak.payload[3] == 129 and nak.payload[5] == 4


def test_gamepad_buttons_arm_and_brake_over_the_wire(served):
    mu = mavutil()
    c = served.client
    s = served.bridge.pilot
    c.drive(0.3, buttons=1 << s.arm_button)  # held for several messages: arms once
    hb = c.wait("HEARTBEAT", 2.0, lambda m: m.base_mode & mu.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and [t for _, t in served.bridge.events].count("Armed") == 1
    c.drive(2.0, x=1000)
    moving = c.wait("LOCAL_POSITION_NED", 2.0)
    assert moving.vx > 0.2
    c.drive(0.2, x=1000, buttons=1 << s.brake_button)  # brake with the stick still forward
    assert served.bridge.mapper.command().right.freq_hz < 0  # waves reversed
    c.drive(2.5, x=1000)  # stick held: the brake runs to rest, then flat (no restart)
    stopped = c.wait("LOCAL_POSITION_NED", 2.0)
    assert abs(stopped.vx) < 0.05
    assert served.bridge.mapper.command().right.freq_hz == 0.0


def test_a_forged_timestamp_does_not_lock_the_ground_station_out():
    """One frame with a bad signature and the timestamp 2⁴⁸ − 100 (pymavlink records a new
    stream's timestamp before checking the signature): the real ground station, on the same
    stream with the right key, must still be heard."""
    key = bytes(range(32))
    s = start_bridge(signing_key=key, client_key=key)
    try:
        c = s.client
        signing = c.conn.mav.signing
        saved = signing.secret_key, signing.timestamp
        signing.secret_key, signing.timestamp = bytes(32), (1 << 48) - 100  # wrong key, far future
        c.conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        signing.secret_key, signing.timestamp = saved  # the real station again
        time.sleep(0.3)
        assert not s.bridge.armed
        assert c.arm().result == 0 and s.bridge.armed
    finally:
        stop_bridge(s)
