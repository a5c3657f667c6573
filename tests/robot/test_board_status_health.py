"""The board's own status reports its failsafe inputs, and the pre-arm checks read them.

* ``board serve`` on real drivers over fake buses (Adafruit's PCA9685 and INA219 drivers on a
  fake I²C bus, the leak detector through gpiozero's MockFactory): SQUID_BOARD_STATUS's
  supply_voltage is the INA219's, SQUID_FAULT_LEAK follows the GPIO, SQUID_FAULT_SERVO_DRIVER
  is set while the PCA9685 stops answering on the bus (and the board disarms), BOARD_INFO
  says the default map is not a calibration -- and teleop's pre-arm check refuses with each,
  in ArduSub's order, ARMING_CHECK relaxing them;
* ``board serve --servos sim --sensors sim:FILE`` with a leak, a sagging battery and a servo
  dropout injected: the status bits, ``squidctl board status`` showing them, the refusal;
* the emulator's sensor-level board through ``mavlink serve``'s pre-arm check as the faults'
  windows pass: Leak, then the servo driver, then the battery."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from protocols.wire import messages as m
from tests.support.fakes import FakeI2CBus, FakeINA219Bus

pytest.importorskip("adafruit_pca9685")
pytest.importorskip("adafruit_ina219")
pytest.importorskip("gpiozero")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _until(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def test_codec_keeps_the_new_fault_bits_and_the_calibration_flag():
    from protocols.wire import codec

    enc = codec.Encoder()
    frames = enc.encode(m.BoardStatus(supply_voltage_v=6.5,
                                      faults=m.Fault.LEAK | m.Fault.SERVO_DRIVER)) \
        + enc.encode(m.BoardInfo(calibrated=True))
    status, info = [r.msg for r in codec.Parser().feed(frames)]
    assert status.faults == m.Fault.LEAK | m.Fault.SERVO_DRIVER and status.supply_voltage_v == 6.5
    assert info.calibrated is True


def test_board_serve_reports_battery_leak_and_driver_health_and_teleop_refuses_with_each():
    from gpiozero.pins.mock import MockFactory

    from protocols.board.runtime import BoardRuntime
    from protocols.board.sensors import SensorSet
    from protocols.board.sensors.ina219 import INA219Battery
    from protocols.board.sensors.leak import LeakDetector
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.pca9685 import PCA9685Driver
    from protocols.client.vehicle import connect
    from protocols.ground.operator import SteppedVehicle
    from protocols.links.board_server import SessionServerLink
    from sim.core.commands import FinCommand
    from sim.model.params import load_preset
    from sim.operator.failsafe import ARMING_CHECK_ALL, ARMING_CHECK_BATTERY

    ina = FakeINA219Bus()
    ina.set_supply(7.6, 0.8)
    factory = MockFactory()
    sensors = SensorSet(battery=INA219Battery(ina).init(), leak=LeakDetector(5, pin_factory=factory))
    pwm_bus = FakeI2CBus()
    driver = PCA9685Driver(Calibration.default(), 1, (0x40, 0x41, 0x42), i2c=pwm_bus)
    link = SessionServerLink("127.0.0.1", 0)
    runtime = BoardRuntime(link, driver, rate_hz=50.0, sensors=sensors).start()
    board = None
    try:
        board = connect(link.url)
        vehicle = SteppedVehicle(board, load_preset())

        def prearm(check=ARMING_CHECK_ALL):
            return vehicle.prearm_failure(7.0, check)

        st = _until(lambda: (s := board.status()).supply_voltage_v is not None and s, 2.0,
                    "a status with the INA219's supply")
        assert st.supply_voltage_v == pytest.approx(7.6, abs=0.01)  # the battery monitor's
        assert m.Fault.LEAK not in st.faults and m.Fault.SERVO_DRIVER not in st.faults
        assert board.servo_health() == (True, False)  # healthy; the default map: no calibration

        factory.pin(5).drive_high()  # water on the probe
        _until(lambda: m.Fault.LEAK in board.status().faults, 1.0, "SQUID_FAULT_LEAK")
        _until(lambda: board.health().leak, 1.0, "the LEAK report")
        assert prearm() == "PreArm: Leak Detected"  # the first failing check, ArduSub's order
        factory.pin(5).drive_low()
        _until(lambda: m.Fault.LEAK not in board.status().faults and board.health().leak is False,
               1.0, "dry again")
        assert prearm() == "PreArm: Servo calibration not loaded"

        # the fins moving (armed past the pre-arm check, as `board wave` does), then the
        # first PCA9685 stops answering: every update fails, the board disarms and says so
        assert board.arm()
        board.set_command(FinCommand.both(1.0, 30.0))
        _until(lambda: board.status().max_ray_angle_deg > 5.0, 1.0, "the fins moving")
        regs = pwm_bus.regs.pop(0x40)
        st = _until(lambda: (s := board.status()) and m.Fault.SERVO_DRIVER in s.faults and s,
                    1.0, "SQUID_FAULT_SERVO_DRIVER")
        _until(lambda: not board.status().armed, 1.0, "the board disarmed")
        assert any("Remote I/O error" in e for e in runtime.errors), runtime.errors
        assert prearm() == "PreArm: Servo driver unhealthy"
        # ARMING_CHECK without the system bit skips the servo checks, keeps the battery's
        ina.set_supply(6.6, 0.8)
        _until(lambda: (board.health().voltage_v or 9.0) < 6.7, 1.0, "the sag reported")
        assert board.status().supply_voltage_v == pytest.approx(6.6, abs=0.01)
        assert prearm(ARMING_CHECK_BATTERY) == "PreArm: Battery 1 6.60V below arming 7.00V"
        assert prearm(0) is None

        pwm_bus.regs[0x40] = regs  # the board answers again: the next update goes through
        _until(lambda: m.Fault.SERVO_DRIVER not in board.status().faults, 1.0, "healthy again")
        assert prearm() == "PreArm: Servo calibration not loaded"
    finally:
        if board is not None:
            board.close()
        runtime.stop()
        link.close()


def test_a_calibration_file_is_reported_loaded(tmp_path):
    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.pca9685 import PCA9685Driver
    from tests.support.boards import Sink

    path = tmp_path / "servos.toml"
    Calibration.default().save(path)
    for cal, loaded in ((Calibration.default(), False), (Calibration.load(path), True)):
        runtime = BoardRuntime(Sink(), PCA9685Driver(cal, 1, i2c=FakeI2CBus()), rate_hz=50.0)
        assert runtime.core.board_info().calibrated is loaded
        link = runtime.core.link
        runtime.core.send_heartbeat()
        info = [x for x in link.sent() if isinstance(x, m.BoardInfo)]
        assert [i.calibrated for i in info] == [loaded]  # the frame board serve builds itself
        # a board that has not written its servos yet cannot say its driver is healthy
        assert m.Fault.SERVO_DRIVER in runtime.core.status().faults


FAULTS_TOML = """
[[fault]]
sensor = "leak"
kind = "detected"
start_s = 0.0
duration_s = 600.0
[[fault]]
sensor = "battery"
kind = "bias"
bias = -1.5
start_s = 0.0
duration_s = 600.0
[[fault]]
sensor = "servo"
kind = "dropout"
start_s = 0.3
duration_s = 600.0
"""


def test_board_serve_sim_with_injected_faults_and_board_status_showing_them(tmp_path, cli):
    from protocols.client.vehicle import connect
    from protocols.ground.operator import SteppedVehicle
    from sim.model.params import load_preset

    faults = tmp_path / "faults.toml"
    faults.write_text(FAULTS_TOML)
    proc = subprocess.Popen([sys.executable, "-m", "squidctl", "board", "serve", "--listen",
                             "socket://127.0.0.1:0", "--servos", "sim", "--sensors",
                             f"sim:{faults}", "--duration", "20", "--format", "json"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("socket://"), proc.stderr.read()
        r = cli("board", "status", "--target", url, "--format", "json")
        assert r.exit_code == 0, r.stderr
        data = json.loads(r.stdout)
        assert set(data["faults"]) >= {"leak", "servo_driver"}, data
        assert data["leak"] is True and data["servo_driver_healthy"] is False
        assert data["calibration_loaded"] is True  # simulated servos: nothing to calibrate
        # the pack sagged by 1.5 V (8.4 V full): the status's supply is the battery's reading
        assert 6.7 < data["battery"]["voltage_v"] < 7.0
        assert abs(data["supply_voltage_v"] - data["battery"]["voltage_v"]) < 0.1
        assert data["enclosure"]["temperature_c"] == 25.0
        assert data["enclosure"]["pressure_hpa"] == pytest.approx(1013.25, abs=1.5)
        r = cli("board", "status", "--target", url)
        assert r.exit_code == 0, r.stderr
        rows = {line.split("│")[1].strip(): line.split("│")[2].strip()
                for line in r.stdout.splitlines() if line.count("│") == 3}
        assert rows["leak"] == "WATER DETECTED" and rows["servo driver"] == "UNHEALTHY"
        assert rows["servo calibration"] == "loaded" and rows["faults"] == "leak, servo_driver"
        assert rows["battery [V / A / % left]"].startswith("6.")
        with connect(url) as board:
            vehicle = SteppedVehicle(board, load_preset())  # it reboots the board: faults
            board.failsafe_inputs()                         # from board time 0 again
            refusal = vehicle.prearm_failure(7.0, 1)
            assert board.status().time_boot_ms > 300  # past the servo dropout's start, too
        assert refusal == "PreArm: Leak Detected"  # the first of the three
    finally:
        proc.terminate()  # SIGTERM: neutral (refused by the dead driver: said), then exit
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    summary = json.loads(out[out.index("{"):])
    assert any("simulated servo dropout" in e for e in summary["errors"]), summary["errors"]


def test_mavlink_serve_refuses_with_each_fault_as_its_window_passes():
    import socket

    from protocols.board.sensors.simulated import SensorConfig
    from protocols.client.vehicle import SimVehicle, in_process_sensor_board
    from protocols.ground.gcs_bridge import GcsBridge, GcsLink

    config = SensorConfig.load(fault=[
        {"sensor": "leak", "kind": "detected", "start_s": 0.0, "duration_s": 1.0},
        {"sensor": "servo", "kind": "dropout", "start_s": 0.0, "duration_s": 2.2},
        {"sensor": "battery", "kind": "bias", "bias": -1.5, "start_s": 0.0, "duration_s": 60.0}])
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    vehicle = in_process_sensor_board(config)
    bridge = GcsBridge(vehicle, GcsLink(f"udpout:127.0.0.1:{port}"))
    board = vehicle.emulator
    try:
        seen = []
        deadline = time.monotonic() + 6.0
        while board.model_time_s < 2.8 and time.monotonic() < deadline:
            text = bridge.prearm_failure()
            if not seen or seen[-1][0] != text:
                seen.append((text, round(board.model_time_s, 2)))
            time.sleep(0.05)
        texts = [t for t, _ in seen]
        assert texts[0] == "PreArm: Leak Detected", seen
        assert texts[1] == "PreArm: Servo driver unhealthy", seen
        assert texts[-1].startswith("PreArm: Battery 1 ") and len(texts) == 3, seen
        assert all(len(t) <= 50 for t in texts)  # one STATUSTEXT each
        # each refusal changes when its window ends on the board's clock, within a report
        # period or two (leak and status at 10 Hz) and this loop's 50 ms
        assert 1.0 <= seen[1][1] <= 1.4 and 2.2 <= seen[2][1] <= 2.6, seen
        st = vehicle.status()
        assert m.Fault.SERVO_DRIVER not in st.faults and st.supply_voltage_v < 7.0
    finally:
        bridge.close()
        vehicle.close()
    # the in-process model: no servos, nothing to refuse on them
    assert SimVehicle().servo_health() == (True, True)
