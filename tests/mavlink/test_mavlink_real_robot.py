"""``mavlink serve`` against boards that measure like the real one (issue 23): a pymavlink
ground station asks for ArduSub's modes; a mode is accepted only where the board measures what
it needs, refused with COMMAND_ACK DENIED and a STATUSTEXT saying why otherwise, and dropped
to MANUAL when its source goes stale.  Telemetry carries only what is measured or estimated."""

from __future__ import annotations

import threading
import time

import pytest

from protocols.board.sensors.simulated import SensorConfig
from protocols.client.vehicle import in_process_sensor_board
from tests.support.ground import mavutil, start_bridge, stop_bridge

pytestmark = pytest.mark.slow  # sensor-level boards and bridges on the wall clock (tests/conftest.py)


def _set_mode(client, number):
    """DO_SET_MODE, resent as a station does; every frame seen meanwhile is kept (the
    STATUSTEXT with the reason comes before the COMMAND_ACK)."""
    for attempt in range(3):
        client.conn.mav.command_long_send(1, 1, 176, 0, 1, number, 0, 0, 0, 0, 0)
        try:
            return client.ack(176, 2.0)
        except AssertionError:
            if attempt == 2:
                raise


def _statustext(client, needle: str, timeout: float = 3.0) -> str:
    for _, msg in client.seen:
        if msg.get_type() == "STATUSTEXT" and needle in msg.text:
            return msg.text
    msg = client.wait("STATUSTEXT", timeout, lambda m: needle in m.text)
    return msg.text


def test_a_board_with_an_imu_only_refuses_alt_hold_and_poshold_and_sends_no_depth():
    mu = mavutil()
    served = start_bridge(vehicle=in_process_sensor_board(SensorConfig.load(
        depth={"enabled": False})))
    try:
        c = served.client
        att = c.wait("ATTITUDE", 3.0)  # the IMU's attitude goes on to the station
        assert abs(att.roll) < 0.05
        ack = _set_mode(c, 2)  # ALT_HOLD
        assert ack.result == mu.mavlink.MAV_RESULT_DENIED
        assert "ALT_HOLD needs depth" in _statustext(c, "ALT_HOLD")
        assert _set_mode(c, 16).result == mu.mavlink.MAV_RESULT_DENIED  # POSHOLD
        assert "POSHOLD needs" in _statustext(c, "POSHOLD")
        assert _set_mode(c, 0).result == mu.mavlink.MAV_RESULT_ACCEPTED  # STABILIZE: attitude
        c.pump()
        time.sleep(1.0)
        c.pump()
        names = {m.get_type() for _, m in c.seen[-200:]}
        assert "GLOBAL_POSITION_INT" not in names and "LOCAL_POSITION_NED" not in names
        ekf = c.wait("EKF_STATUS_REPORT", 3.0)
        assert ekf.flags & 1 and not ekf.flags & 32  # attitude, no vertical position
        sys_status = c.wait("SYS_STATUS", 3.0)
        assert sys_status.onboard_control_sensors_present & 1  # gyro
        assert not sys_status.onboard_control_sensors_present & 8  # no pressure sensor
    finally:
        stop_bridge(served)


def test_alt_hold_holds_with_depth_and_drops_to_manual_when_the_depth_sensor_goes_silent():
    mu = mavutil()
    config = SensorConfig.load(fault=[{"sensor": "depth", "kind": "dropout", "start_s": 7.0,
                                       "duration_s": 5.0}])
    served = start_bridge(vehicle=in_process_sensor_board(config))
    try:
        c = served.client
        assert c.arm().result == mu.mavlink.MAV_RESULT_ACCEPTED
        assert _set_mode(c, 16).result == mu.mavlink.MAV_RESULT_DENIED  # no position source
        assert "POSHOLD needs a position" in _statustext(c, "POSHOLD")
        c.drive(2.0, x=800, z=150)  # swim and dive a little in MANUAL first
        board = served.bridge.vehicle.emulator
        assert _set_mode(c, 2).result == mu.mavlink.MAV_RESULT_ACCEPTED  # ALT_HOLD
        engaged = -board.state()[2]  # the truth, which neither the bridge nor we see
        gpi = c.wait("GLOBAL_POSITION_INT", 3.0)  # depth (relative_alt) is measured
        assert gpi.lat == 0 and gpi.lon == 0  # ... the position is not: no made-up place
        assert abs(-gpi.relative_alt / 1000.0 - engaged) < 0.02
        depths = []
        while board.model_time_s < 6.8:
            c.drive(0.2)  # neutral sticks, heartbeats
            depths.append(-board.state()[2])
        assert served.bridge.modes.mode == "ALT_HOLD"
        assert max(abs(d - engaged) for d in depths) < 0.05  # held where it engaged
        # the dropout starts at 7.0 s of board time: stale at 7.4, MANUAL within 0.5 s of that
        while served.bridge.modes.mode == "ALT_HOLD" and board.model_time_s < 10.0:
            c.drive(0.05)
        dropped_at = board.model_time_s
        c.drive(1.2)  # (drive keeps every frame in c.seen: the STATUSTEXT and a heartbeat)
        assert any(m.get_type() == "HEARTBEAT" and m.custom_mode == 19 for _, m in c.seen[-40:])
        text = _statustext(c, "MANUAL: ALT_HOLD needs depth")
        assert text.startswith("MANUAL: ALT_HOLD needs depth: the depth sensor")
        assert served.bridge.modes.mode == "MANUAL"
        print(f"depth silent from 7.0 s: MANUAL at {dropped_at:.2f} s of board time")
        assert 7.3 <= dropped_at <= 7.0 + 0.5 + 0.1  # the loop's tick and the drive's step
    finally:
        stop_bridge(served)


def test_board_serve_without_sensors_refuses_every_assisted_mode_and_sends_no_state():
    """``mavlink serve --target`` a ``board serve --servos sim`` (it measures nothing): MANUAL
    only, each other mode refused with the reason; no attitude, depth or position is sent."""
    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.client.vehicle import BoardVehicle
    from protocols.links.board_server import SessionServerLink
    from protocols.links.transport import open_link

    mu = mavutil()
    link = SessionServerLink("127.0.0.1", 0)
    runtime = BoardRuntime(link, SimDriver(Calibration.default()), rate_hz=50.0).start()
    served = start_bridge(vehicle=BoardVehicle(open_link(link.url), dt=0.01))
    try:
        c = served.client
        for number, name in ((2, "ALT_HOLD"), (16, "POSHOLD"), (0, "STABILIZE"), (4, "GUIDED")):
            assert _set_mode(c, number).result == mu.mavlink.MAV_RESULT_DENIED, name
            assert f"{name} needs attitude" in _statustext(c, name)
        c.drive(1.0)
        names = {m.get_type() for _, m in c.seen}
        assert not names & {"ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED",
                            "SCALED_PRESSURE"}, names
        assert "HEARTBEAT" in names and "SYS_STATUS" in names
    finally:
        stop_bridge(served)
        runtime.stop()
        link.close()


def test_a_stalled_bridge_loop_lets_the_board_flatten_the_fins():
    """ArduSub's main-loop failsafe: if ``mavlink serve``'s loop stops (stuck in a call, a
    debugger, a starved process), its board client stops streaming the last command, so the
    board's own command watchdog flattens the fins -- the client thread never swims on alone."""
    from protocols.client.vehicle import OPERATOR_COMMAND_TTL_S

    mu = mavutil()
    vehicle = in_process_sensor_board(command_ttl_s=OPERATOR_COMMAND_TTL_S)
    served = start_bridge(vehicle=vehicle)
    try:
        c = served.client
        board = vehicle.emulator
        assert c.arm().result == mu.mavlink.MAV_RESULT_ACCEPTED
        c.drive(1.0, x=800)
        assert board.active and abs(board.ray_angles_deg()).max() > 10.0
        stall = threading.Event()
        tick = served.bridge.tick

        def stuck_tick():
            if not stall.is_set():
                stall.set()
                time.sleep(2.0)  # the loop hangs for 2 s
            tick()

        served.bridge.tick = stuck_tick
        deadline = time.monotonic() + 5.0
        while not stall.is_set() and time.monotonic() < deadline:
            time.sleep(0.005)
        stalled_at = time.monotonic()
        while board.active and time.monotonic() < stalled_at + 1.5:
            time.sleep(0.01)
        tripped = time.monotonic() - stalled_at
        assert not board.active and board.failsafe.name == "COMMAND_TIMEOUT", board.failsafe
        print(f"loop stalled: the board's command watchdog after {tripped:.2f} s")
        assert tripped < OPERATOR_COMMAND_TTL_S + 0.5  # the ttl, then the board's threshold
        time.sleep(0.3)
        assert abs(board.ray_angles_deg()).max() < 0.5  # flat
    finally:
        stop_bridge(served)
