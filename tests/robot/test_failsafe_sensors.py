"""The board's real failsafe inputs (``board serve --sensors battery=ina219:BUS,leak=gpio:PIN``)
at the lowest layer: Adafruit's INA219 driver on a fake I²C bus (the chip's registers), the
leak detector through gpiozero on its MockFactory pins (the GPIO chip); then a board serving
them, heard by the client as the simulated board's (BATTERY_STATUS, NAMED_VALUE_INT "LEAK"),
and teleop refusing to arm on them with ArduSub's PreArm line."""

from __future__ import annotations

import time

import pytest

from tests.support.fakes import FakeINA219Bus

pytest.importorskip("adafruit_ina219")
gpiozero = pytest.importorskip("gpiozero")


def _ina(volts=7.4, amps=1.5, **kw):
    from protocols.board.sensors.ina219 import INA219Battery

    bus = FakeINA219Bus()
    bus.set_supply(volts, amps)
    t = [0.0]
    battery = INA219Battery(bus, clock=lambda: t[0], **kw).init()
    return bus, battery, t


def test_ina219_through_adafruits_driver_voltage_current_and_mah():
    bus, battery, t = _ina(7.4, 1.5, capacity_mah=3000.0)
    assert bus.words[0x05] == 4096  # the driver's 32 V / 2 A calibration reached the chip
    r = battery.read()
    assert r.voltage_v == pytest.approx(7.4, abs=0.005)  # bus + shunt: the pack's side
    assert r.current_a == pytest.approx(1.5, abs=0.001)
    assert r.consumed_mah == 0.0 and r.remaining_pct == 100
    t[0] = 36.0  # 36 s at 1.5 A: 15 mAh
    r = battery.read()
    assert r.consumed_mah == pytest.approx(15.0, rel=1e-3) and r.remaining_pct == 100
    bus.set_supply(6.5, 3.0)
    t[0] = 72.0
    r = battery.read()
    assert r.voltage_v == pytest.approx(6.5, abs=0.005)
    assert r.consumed_mah == pytest.approx(15.0 + 2.25 * 36 / 3.6, rel=1e-3)


def test_ina219_with_another_shunt_and_no_capacity_says_unknown():
    from protocols.board.sensors.ina219 import battery_status

    bus, battery, _ = _ina(7.4, 0.5, shunt_ohms=0.01)  # the chip sees 5 mV: 0.5 A × 0.01 Ω
    bus.set_supply(7.4, 0.5, shunt_ohms=0.01)
    r = battery.read()
    assert r.current_a == pytest.approx(0.5, abs=0.01) and r.remaining_pct is None
    fields = battery_status(r)
    assert fields["battery_remaining"] == -1 and fields["voltages"][0] == pytest.approx(7400, abs=5)


def test_no_ina219_on_the_bus_fails_in_one_line():
    from protocols.board.sensors.ina219 import INA219Battery
    from sim.core.errors import InputError

    with pytest.raises(InputError, match="no INA219 answers at 0x41"):
        INA219Battery(FakeINA219Bus(), address=0x41).init()


@pytest.mark.parametrize("level", ["high", "low"])
def test_leak_detector_on_a_gpio_with_its_active_level(level):
    from gpiozero.pins.mock import MockFactory

    from protocols.board.sensors.leak import LeakDetector

    factory = MockFactory()
    leak = LeakDetector(17, active_high=level == "high", pin_factory=factory).init()
    pin = factory.pin(17)
    assert leak.read() is False  # the pull resistor holds it dry
    (pin.drive_high if level == "high" else pin.drive_low)()
    assert leak.read() is True
    (pin.drive_low if level == "high" else pin.drive_high)()
    assert leak.read() is False
    leak.close()


def test_board_serve_reports_them_as_the_simulated_board_and_teleop_refuses_to_arm():
    from gpiozero.pins.mock import MockFactory

    from protocols.board.runtime import BoardRuntime
    from protocols.board.sensors import SensorSet
    from protocols.board.sensors.leak import LeakDetector
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.client.vehicle import connect
    from protocols.ground.operator import SteppedVehicle
    from protocols.links.board_server import SessionServerLink
    from sim.model.params import load_preset
    from sim.operator.controls import OperatorControls
    from sim.operator.realtime import OperatorSession, Pacer, run_scripted

    bus, battery, _ = _ina(7.6, 0.8)
    battery.clock = time.monotonic
    factory = MockFactory()
    sensors = SensorSet(battery=battery, leak=LeakDetector(5, pin_factory=factory))
    link = SessionServerLink("127.0.0.1", 0)
    runtime = BoardRuntime(link, SimDriver(Calibration.default()), rate_hz=50.0,
                           sensors=sensors).start()
    board = None
    try:
        board = connect(link.url)
        deadline = time.monotonic() + 3.0
        while board.health().voltage_v is None and time.monotonic() < deadline:
            time.sleep(0.05)
        h = board.health()
        assert h.voltage_v == pytest.approx(7.6, abs=0.01) and h.current_a == pytest.approx(0.8, abs=0.01)
        assert h.leak is False
        factory.pin(5).drive_high()  # water on the probe
        deadline = time.monotonic() + 2.0
        while not board.health().leak and time.monotonic() < deadline:
            time.sleep(0.02)
        assert board.health().leak is True
        params = load_preset()
        vehicle = SteppedVehicle(board, params)
        session = OperatorSession(vehicle, OperatorControls())
        run_scripted(session, [(0.2, "m"), (0.3, "w")], 0.6, Pacer(100.0))
        assert "PreArm: Leak Detected" in session.events, session.events
        assert not session.ever_armed and board.status().armed is False
    finally:
        if board is not None:
            board.close()
        runtime.stop()
        link.close()
