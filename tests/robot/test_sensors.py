"""Sensors: the MS5837 compensation against its datasheets' worked examples and on a fake
SMBus; the BNO055 through Adafruit's driver on a fake I²C bus; and what the board sends
with and without them."""

from __future__ import annotations

import math
import time

import pytest

from protocols.board.sensors.ms5837 import MS5837, compensate
from tests.support.fakes import FakeBNO055Bus, FakeMS5837Bus

PROM_30BA = [0, 34982, 36352, 20328, 22354, 26646, 26146]
PROM_02BA = [0, 46372, 43981, 29059, 27842, 31553, 28165]


def test_ms5837_30ba_datasheet_worked_example():
    r = compensate(PROM_30BA, 4958179, 6815414, "30BA", second_order=False)
    assert r.temperature_c == 19.81 and r.pressure_mbar == pytest.approx(3999.8)  # TEMP 1981, P 39998


def test_ms5837_02ba_datasheet_worked_example():
    r = compensate(PROM_02BA, 6465444, 8077636, "02BA", second_order=False)
    assert r.temperature_c == 20.00 and r.pressure_mbar == pytest.approx(1100.02)  # TEMP 2000, P 110002


def test_ms5837_second_order_in_cold_water():
    """At 7 °C the datasheet's second-order terms lower the temperature ~0.6 °C and move the
    pressure by well under a millibar; at 19.8 °C they round to nothing."""
    first = compensate(PROM_30BA, 4958179, 6415414, "30BA", second_order=False)
    second = compensate(PROM_30BA, 4958179, 6415414, "30BA")
    assert first.temperature_c == pytest.approx(7.35, abs=0.01)
    assert 0.3 < first.temperature_c - second.temperature_c < 1.0
    assert abs(second.pressure_mbar - first.pressure_mbar) < 2.0
    warm = compensate(PROM_30BA, 4958179, 6815414, "30BA")
    assert warm == compensate(PROM_30BA, 4958179, 6815414, "30BA", second_order=False)


def test_ms5837_on_the_bus_and_its_prom_crc():
    bus = FakeMS5837Bus(PROM_30BA, 4958179, 6815414)
    sensor = MS5837(bus, sleep=lambda s: None).init()
    r = sensor.read()
    assert r == compensate(PROM_30BA, 4958179, 6815414, "30BA")
    assert bus.commands == [0x1E, 0x4A, 0x5A]  # reset, D1 and D2 at OSR 8192
    assert sensor.depth_m(r) == 0.0  # the first reading is the surface
    deeper = type(r)(r.pressure_mbar + 97.8, r.temperature_c)  # +97.8 mbar ≈ 1 m of fresh water
    assert sensor.depth_m(deeper) == pytest.approx(1.0, rel=2e-3)
    bus.prom[3] ^= 0x0100  # one bit of the factory calibration
    from sim.core.errors import InputError

    with pytest.raises(InputError, match="CRC"):
        MS5837(bus, sleep=lambda s: None).init()


@pytest.fixture(scope="module")
def imu():
    from protocols.board.sensors.bno055 import BNO055

    bus = FakeBNO055Bus()
    return bus, BNO055(bus).init()  # Adafruit's init: reset, NDOF mode (about 0.8 s)


def test_bno055_through_adafruits_driver(imu):
    bus, sensor = imu
    assert bus.regs[0x28][0x3D] & 0x0F == 0x0C  # NDOF fusion mode written by the driver
    bus.set_euler(270.0, 5.0, -10.0)
    bus.set_gyro(0.1, -0.2, 0.3)
    roll, pitch, yaw, p, q, r = sensor.read()
    assert roll == pytest.approx(math.radians(5.0)) and pitch == pytest.approx(math.radians(-10.0))
    assert yaw == pytest.approx(-math.pi / 2)  # 270° heading is west: −90° in ±π
    assert (p, q, r) == pytest.approx((0.1, -0.2, 0.3), abs=2e-3)


def test_board_sends_measured_state_only_while_fresh(imu):
    from protocols.board.runtime import ServedBoard
    from protocols.board.sensors import MSG_SCALED_PRESSURE, SensorSet
    from protocols.wire import codec
    from protocols.wire import messages as m
    from tests.support.boards import Sink

    bus, sensor = imu
    bus.set_euler(90.0, 0.0, 0.0)
    depth = MS5837(FakeMS5837Bus(PROM_30BA, 4958179, 6815414), sleep=lambda s: None).init()
    sensors = SensorSet(depth, sensor, max_age_s=0.3)
    link = Sink()
    board = ServedBoard(link, sensors=sensors)
    sensors.poll()
    board.send_telemetry()
    board.send_heartbeat()
    got = link.sent()
    att = [x for x in got if isinstance(x, m.Attitude)]
    press = [x for x in got if isinstance(x, m.RawMessage) and x.msg_id == MSG_SCALED_PRESSURE]
    assert len(att) == 1 and att[0].yaw == pytest.approx(math.pi / 2)
    assert len(press) == 1 and press[0].fields["press_abs"] == pytest.approx(3999.8, abs=1.0)
    # BOARD_INFO says which sensors the board has (flags 4 depth, 8 IMU): its last payload
    # byte, read from the frame (the codec's BoardInfo keeps only flags 1 and 2)
    data = bytes(link.written)
    i = next(i for i in range(len(data) - 10) if data[i] == 0xFD
             and int.from_bytes(data[i + 7:i + 10], "little") == codec.MSG_BOARD_INFO)
    payload = data[i + 10:i + 10 + data[i + 1]] + bytes(22)
    assert payload[21] == 4 | 8
    # stale readings are not sent as current
    time.sleep(0.35)
    link.written.clear()
    board.send_telemetry()
    names = {type(x).__name__ for x in link.sent()}
    assert "Attitude" not in names and not any(
        isinstance(x, m.RawMessage) and x.msg_id == MSG_SCALED_PRESSURE for x in link.sent())


@pytest.mark.parametrize("text, words", [
    ("depth=ms5837:99", "cannot open I²C bus 99"),
    ("imu=bno055:99", "cannot open I²C bus 99"),
    ("depth=bar30:1", "known sensors are"),
    ("depth=ms5837:x", "ROLE=KIND:BUS"),
    ("battery=ina219:99", "cannot open I²C bus 99"),
    ("leak=gpio:17:sideways", "level is high or low"),
    ("leak=gpio:x", "ROLE=KIND:BUS"),
])
def test_sensor_specs_fail_in_one_line(text, words):
    from protocols.board.sensors import open_sensors
    from sim.core.errors import InputError

    with pytest.raises(InputError, match=words):
        open_sensors(text)


def test_bno055_die_temperature_is_the_enclosure_input(imu):
    """The chip's TEMP register (0x34, a signed byte, 1 °C a count) through Adafruit's
    ``temperature``: SCALED_PRESSURE2 with the temperature and press_abs NaN (no enclosure
    barometer), which the client reads as a temperature and an unknown pressure."""
    from protocols.board.runtime import ServedBoard
    from protocols.board.sensors import MSG_SCALED_PRESSURE2, SensorSet
    from protocols.client.vehicle import BoardVehicle
    from protocols.links.transport import LoopPair

    bus, sensor = imu
    bus.set_euler(0.0, 0.0, 0.0)
    bus.regs[0x28][0x34] = 0xFD  # -3 °C: the driver reads it signed
    assert sensor.temperature_c() == -3.0
    bus.regs[0x28][0x34] = 41
    sensors = SensorSet(imu=sensor)
    pair = LoopPair()
    board = ServedBoard(pair.b, sensors=sensors)
    client = BoardVehicle(pair.a, check_model=False)
    try:
        sensors.poll()
        board.send_telemetry()
        deadline = time.monotonic() + 2.0
        while client.health().enclosure_temperature_c is None and time.monotonic() < deadline:
            time.sleep(0.01)
        h = client.health()
        assert h.enclosure_temperature_c == 41.0 and h.enclosure_pressure_pa is None
        frame = client._health_frames[MSG_SCALED_PRESSURE2][1]
        assert frame["temperature"] == 4100 and math.isnan(frame["press_abs"])
        # the battery and leak inputs of a board without them: absent, not "fine"
        assert sensors.failsafe_inputs() == {}
    finally:
        client.close()
        pair.close()
