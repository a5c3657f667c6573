"""MAV_CMD_DO_MOTOR_TEST from a pymavlink station (ArduSub's motors.cpp): against a board
that measures like the real one, the one output moves to its angle, every other servo holds
neutral, and 0.5 s without the keepalive puts it back at neutral and disarms."""

from __future__ import annotations

import time

import pytest

from protocols.client.vehicle import in_process_sensor_board
from tests.support.ground import mavutil, start_bridge, stop_bridge

pytestmark = pytest.mark.slow  # sensor-level boards and bridges on the wall clock (tests/conftest.py)


def _motor_test(client, output, throttle_type, value, test_type=2):
    client.conn.mav.command_long_send(1, 1, 209, 0, output, throttle_type, value, 1, 0,
                                      test_type, 0)


def _ack(client, timeout=2.0):
    return client.ack(209, timeout)


def _texts(client):
    client.pump()
    return [m.text for _, m in client.seen if m.get_type() == "STATUSTEXT"]


def _keepalive_then_stop(served, output, pwm, seconds=0.8):
    """DO_MOTOR_TEST at 5 Hz for ``seconds``; the angle the board drives on that servo then;
    the time from the last keepalive to that servo at neutral (< 0.5 deg)."""
    c, board = served.client, served.bridge.vehicle.emulator
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        _motor_test(c, output, 1, pwm)
        last = time.monotonic()
        c.heartbeat()
        time.sleep(0.2)
        c.pump()
    driven = board.ray_angles_deg().copy()
    while time.monotonic() - last < 2.0:
        if abs(board.ray_angles_deg()[output - 1]) < 0.5:
            return driven, time.monotonic() - last
        time.sleep(0.005)
    raise AssertionError("the output never went back to neutral")


def test_motor_test_drives_one_ray_and_goes_neutral_after_the_keepalive_stops():
    mu = mavutil()
    served = start_bridge(vehicle=in_process_sensor_board())
    served.bridge.motor_test_cooldown_s = 0.0  # three runs in one test; the cooldown below
    try:
        c = served.client
        _motor_test(c, 5, 1, 1700)
        assert _ack(c).result == mu.mavlink.MAV_RESULT_DENIED  # disarmed: ArduSub's rule
        assert "Arm motors before testing motors." in _texts(c)
        times = []
        for output, pwm, angle in ((5, 1700, 15.0), (20, 1300, -15.0), (35, 1900, 30.0)):
            assert c.arm().result == mu.mavlink.MAV_RESULT_ACCEPTED
            _motor_test(c, output, 1, pwm)
            assert _ack(c).result == mu.mavlink.MAV_RESULT_ACCEPTED
            driven, dt = _keepalive_then_stop(served, output, pwm)
            assert abs(driven[output - 1] - angle) < 0.2, driven
            others = [a for i, a in enumerate(driven) if i != output - 1]
            assert max(abs(a) for a in others) < 0.01  # every other servo at neutral
            assert 0.5 <= dt <= 0.6, dt
            times.append(dt)
            c.wait("STATUSTEXT", 2.0, lambda m: "Motor test timed out!" in m.text)
            c.wait("HEARTBEAT", 2.0, lambda m: not m.base_mode & 128)  # disarmed, as ArduSub
            assert not served.bridge.armed
        print("keepalive -> neutral:", ", ".join(f"{t:.3f} s" for t in times))
        served.bridge.motor_test_cooldown_s = 10.0  # ArduSub's cooldown after a timeout
        assert c.arm().result == mu.mavlink.MAV_RESULT_ACCEPTED
        _motor_test(c, 5, 1, 1700)
        assert _ack(c).result == mu.mavlink.MAV_RESULT_DENIED
        assert "10 second cooldown required after motor test" in _texts(c)
    finally:
        stop_bridge(served)


def test_motor_test_refuses_unsafe_values_and_the_simulator_with_a_reason():
    mu = mavutil()
    served = start_bridge(vehicle=in_process_sensor_board())
    try:
        c, b = served.client, served.bridge
        board = b.vehicle.emulator
        assert c.arm().result == mu.mavlink.MAV_RESULT_ACCEPTED
        for args, reason in (((5, 1, 2000), "PWM 2000 outside 1100-1900"),
                             ((5, 0, 120), "120% outside 0-100%"),
                             ((37, 1, 1500), "no ballast piston test"),
                             ((40, 1, 1500), "no output 40"),
                             ((5, 2, 50), "bad throttle type 2.00"),
                             ((5, 1, 1600, 1), "bad test type 1.00")):
            _motor_test(c, *args)
            assert _ack(c).result == mu.mavlink.MAV_RESULT_DENIED, args
            assert any(reason in t for t in _texts(c)), (reason, _texts(c))
        assert b.motor_test is None and max(abs(board.ray_angles_deg())) < 0.01
        # a bad value during a running test ends it at once: neutral, disarmed
        _motor_test(c, 3, 0, 75)  # 75 % = 1700 µs = +15°
        assert _ack(c).result == mu.mavlink.MAV_RESULT_ACCEPTED
        time.sleep(0.2)
        assert abs(board.ray_angles_deg()[2] - 15.0) < 0.2
        _motor_test(c, 3, 1, 2500)
        assert _ack(c).result == mu.mavlink.MAV_RESULT_DENIED
        time.sleep(0.2)
        assert max(abs(board.ray_angles_deg())) < 0.5 and not b.armed
    finally:
        stop_bridge(served)
    served = start_bridge()  # the in-process model: no servos to test
    try:
        c = served.client
        assert c.arm().result == mu.mavlink.MAV_RESULT_ACCEPTED
        _motor_test(c, 5, 1, 1600)
        assert _ack(c).result == mu.mavlink.MAV_RESULT_DENIED
        assert any("the simulator has no servos" in t for t in _texts(c))
    finally:
        stop_bridge(served)
