"""Each servo driver on its real library, against the far side of its bus (tests/support/
fakes.py): the bytes a Maestro decodes, the Protocol 2.0 packets a Dynamixel chain
answers, the PCA9685 registers Adafruit's driver writes -- turned back into targets and
checked against calibration(ray angle) for every channel."""

from __future__ import annotations

import time

import numpy as np
import pytest

from protocols.board.servos.calibration import N_OUTPUTS, Calibration, OutputCal
from tests.support.fakes import DynamixelPty, FakeI2CBus, MaestroPty, dxl_crc16

RNG = np.random.default_rng(14)


def _angles():
    angles = RNG.uniform(-85.0, 85.0, 36)
    pistons = RNG.uniform(-40.0, 40.0, 2)
    return angles, pistons


def _wait(predicate, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


def _custom_calibration(units="us") -> Calibration:
    """Channels shuffled, every other servo reversed, neutrals and gains spread: a mapping
    bug cannot hide behind the identity default."""
    base = Calibration.default(units)
    perm = RNG.permutation(N_OUTPUTS)
    outs = []
    for i, o in enumerate(base.outputs):
        outs.append(OutputCal(int(perm[i]), -1 if i % 2 else 1, o.neutral + RNG.uniform(-40, 40),
                              o.per_unit * RNG.uniform(0.9, 1.1), o.min, o.max))
    return Calibration(outs, units)


# --- Pololu Maestro -----------------------------------------------------------------------------
@pytest.mark.parametrize("layout", ["daisy-chain", "one-port-per-board"])
@pytest.mark.parametrize("calibration", ["default", "custom"])
def test_maestro_targets_are_calibration_of_the_angles(layout, calibration):
    from protocols.board.servos.maestro import MaestroDriver

    cal = Calibration.default() if calibration == "default" else _custom_calibration()
    fars = [MaestroPty().start() for _ in range(1 if layout == "daisy-chain" else 2)]
    try:
        driver = MaestroDriver(cal, [f.path for f in fars]).open()
        try:
            for _ in range(3):
                angles, pistons = _angles()
                outputs = cal.to_outputs(angles, pistons)
                driver.write(outputs)
                expected = {}
                for i in range(N_OUTPUTS):
                    ch = int(cal.channels[i])
                    board, local = divmod(ch, 24)
                    key = ((12, 13)[board], local) if layout == "daisy-chain" else (None, local)
                    expected[(board, key)] = int(np.rint(outputs[i] * 4))

                def arrived(expected=expected):
                    return all(fars[0 if layout == "daisy-chain" else b].targets.get(k) == q
                               for (b, k), q in expected.items())

                assert _wait(arrived), "targets did not arrive"
            # every channel: target (quarter-µs) = calibration(angle), to a quarter µs
            for i in range(N_OUTPUTS):
                o = cal.outputs[i]
                value = angles[i] if i < 36 else pistons[i - 36]
                want = np.clip(o.neutral + o.direction * o.per_unit * value, o.min, o.max)
                board, local = divmod(o.channel, 24)
                far = fars[0 if layout == "daisy-chain" else board]
                dev = (12, 13)[board] if layout == "daisy-chain" else None
                assert abs(far.pulse_us(dev, local) - want) <= 0.125 + 1e-9
            assert all(not f.errors for f in fars)
            # one Set Multiple Targets per run of consecutive channels: the default map is two
            if calibration == "default":
                assert driver.bytes_per_update == (5 + 2 * 24 + 5 + 2 * 14 if layout == "daisy-chain"
                                                   else 3 + 2 * 24 + 3 + 2 * 14)
        finally:
            driver.close()
    finally:
        for f in fars:
            f.close()


def test_maestro_refuses_a_missing_port_in_one_line():
    from protocols.board.servos.maestro import MaestroDriver
    from sim.core.errors import InputError

    with pytest.raises(InputError, match="no such port|cannot open"):
        MaestroDriver(Calibration.default(), ["/dev/ttyNOPE9"]).open()


# --- Dynamixel Protocol 2.0 ---------------------------------------------------------------------
def test_dynamixel_crc_is_protocol_2s():
    assert dxl_crc16(b"123456789") == 0xFEE8  # CRC-16/UMTS check value
    # the SDK's own table gives the same (our fake does not borrow it)
    from dynamixel_sdk import PacketHandler

    assert PacketHandler(2.0).updateCRC(0, list(b"123456789"), 9) == 0xFEE8


@pytest.mark.parametrize("calibration", ["default", "custom"])
def test_dynamixel_sync_write_goals_and_sync_read_present(calibration):
    from protocols.board.servos.dynamixel import DynamixelDriver

    cal = Calibration.default("position") if calibration == "default" else _custom_calibration("position")
    far = DynamixelPty(ids=range(1, N_OUTPUTS + 1)).start()
    try:
        driver = DynamixelDriver(cal, far.path, 1_000_000).open()
        try:
            assert all(far.torque[i] == 1 for i in range(1, N_OUTPUTS + 1))  # enabled at open
            for _ in range(3):
                angles, pistons = _angles()
                outputs = cal.to_outputs(angles, pistons)
                driver.write(outputs)
                want = {int(cal.channels[i]) + 1: int(np.rint(outputs[i])) for i in range(N_OUTPUTS)}
                assert _wait(lambda want=want: all(far.goal[k] == v for k, v in want.items()))
                present = driver.read_outputs()  # GroupSyncRead through the SDK
                assert present is not None
                np.testing.assert_array_equal(present, np.rint(outputs))
                back, back_pistons = cal.from_outputs(present)
                np.testing.assert_allclose(back, angles, atol=0.5 / cal.per_unit.min())
            assert far.crc_errors == 0 and far.sync_reads == 3
            assert driver.bytes_per_update == 14 + 5 * N_OUTPUTS
        finally:
            driver.close()
    finally:
        far.close()


def test_dynamixel_fake_drops_a_corrupted_packet():
    import os

    from tests.support.fakes import status_packet

    far = DynamixelPty(ids=[1]).start()
    try:
        good = bytearray(b"\xff\xff\xfd\x00\x01\x03\x00\x01")  # PING id 1
        good += dxl_crc16(good).to_bytes(2, "little")
        bad = bytearray(good)
        bad[-1] ^= 0x40
        fd = os.open(far.path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, bytes(bad) + bytes(good))
            assert _wait(lambda: far.crc_errors == 1)
            reply = b""
            deadline = time.monotonic() + 2
            while len(reply) < 14 and time.monotonic() < deadline:
                reply += os.read(fd, 64)
            assert reply == status_packet(1, bytes([0x06, 0x04, 0x2A]))  # one answer, to the good one
        finally:
            os.close(fd)
    finally:
        far.close()


# --- PCA9685 through Adafruit's driver -----------------------------------------------------------
@pytest.mark.parametrize("calibration", ["default", "custom"])
def test_pca9685_registers_turn_back_into_the_calibrated_pulses(calibration):
    from protocols.board.servos.pca9685 import PCA9685Driver

    cal = Calibration.default() if calibration == "default" else _custom_calibration()
    bus = FakeI2CBus((0x40, 0x41, 0x42))
    driver = PCA9685Driver(cal, 1, (0x40, 0x41, 0x42), i2c=bus).open()
    for addr in (0x40, 0x41, 0x42):
        assert bus.prescale(addr) == 121  # round(25 MHz / (4096 · 50 Hz)) − 1
        assert bus.frequency_hz(addr) == pytest.approx(50.0, abs=0.05)
        assert bus.regs[addr][0x00] & 0x10 == 0  # awake after setting the frequency
    count_us = 1e6 / bus.frequency_hz(0x40) / 4096
    for _ in range(3):
        angles, pistons = _angles()
        outputs = cal.to_outputs(angles, pistons)
        n_before = len(bus.writes)
        driver.write(outputs)
        for i in range(N_OUTPUTS):
            board, local = divmod(int(cal.channels[i]), 16)
            addr = (0x40, 0x41, 0x42)[board]
            on, off = bus.on_off(addr, local)
            assert on == 0
            assert abs(bus.pulse_us(addr, local) - outputs[i]) <= count_us / 2 + 1e-6
        # one transaction per changed channel: LEDn_ON_L register, four bytes
        new = bus.writes[n_before:]
        assert all(len(data) == 4 and (reg - 0x06) % 4 == 0 for _, _, reg, data in new)
        assert len(new) <= N_OUTPUTS
    n_before = len(bus.writes)
    driver.write(outputs)  # the same pulses again: nothing on the bus
    assert len(bus.writes) == n_before


def test_pca9685_missing_board_is_one_line():
    from protocols.board.servos.pca9685 import PCA9685Driver
    from sim.core.errors import InputError

    bus = FakeI2CBus((0x40, 0x41))
    with pytest.raises(InputError, match="no PCA9685 answers at 0x42"):
        PCA9685Driver(Calibration.default(), 1, (0x40, 0x41, 0x42), i2c=bus).open()


# --- sim -----------------------------------------------------------------------------------------
def test_sim_driver_logs_targets(tmp_path):
    import json

    from protocols.board.servos.sim import SimDriver

    cal = Calibration.default()
    log = tmp_path / "servos.jsonl"
    driver = SimDriver(cal, str(log)).open()
    angles, pistons = _angles()
    driver.write(cal.to_outputs(angles, pistons))
    driver.close()
    (line,) = log.read_text().splitlines()
    got = json.loads(line)["outputs"]
    np.testing.assert_allclose(got, cal.to_outputs(angles, pistons), atol=0.01)


# --- specs ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, kind", [
    ("sim", "sim"), ("maestro:/dev/ttyACM0", "maestro"), ("maestro:/dev/a,/dev/b@57600", "maestro"),
    ("pca9685:1:0x40,0x41,0x42", "pca9685"), ("dynamixel:/dev/ttyUSB0@1000000", "dynamixel")])
def test_specs_parse(text, kind):
    from protocols.board.servos import parse_spec

    assert parse_spec(text).kind == kind


@pytest.mark.parametrize("text", ["servo", "maestro:", "pca9685:x:0x40", "pca9685:1:0x40,0x40",
                                  "dynamixel:/dev/a,/dev/b", "maestro:/dev/a@fast"])
def test_bad_specs_are_one_line(text):
    from protocols.board.servos import parse_spec
    from sim.core.errors import InputError

    with pytest.raises(InputError, match="--servos"):
        parse_spec(text)


# --- the registry --------------------------------------------------------------------------------
# each far side: (the --servos spec, driver keyword overrides, the 38 outputs the bus last got
# in output units or None, close); default calibration, so output i is on channel i
def _sim_far(tmp_path):
    import json

    log = tmp_path / "servos.jsonl"

    def seen():
        lines = log.read_text().splitlines() if log.exists() else []
        return json.loads(lines[-1])["outputs"] if lines else None
    return f"sim:{log}", {}, seen, lambda: None


def _maestro_far(tmp_path):
    far = MaestroPty().start()

    def seen():
        with far.lock:
            q = [far.targets.get(((12, 13)[c // 24], c % 24)) for c in range(N_OUTPUTS)]
        return None if None in q else [v / 4 for v in q]  # quarter-µs
    return f"maestro:{far.path}", {}, seen, far.close


def _pca9685_far(tmp_path):
    bus = FakeI2CBus((0x40, 0x41, 0x42))
    return ("pca9685:1:0x40,0x41,0x42", {"i2c": bus},
            lambda: [bus.pulse_us((0x40, 0x41, 0x42)[c // 16], c % 16) for c in range(N_OUTPUTS)],
            lambda: None)


def _dynamixel_far(tmp_path):
    far = DynamixelPty(ids=range(1, N_OUTPUTS + 1)).start()
    return (f"dynamixel:{far.path}@1000000", {},
            lambda: [far.goal[c + 1] for c in range(N_OUTPUTS)], far.close)


# every registered driver needs its far side here: a new registration without one fails below
FAR_SIDES = {"sim": _sim_far, "maestro": _maestro_far, "pca9685": _pca9685_far,
             "dynamixel": _dynamixel_far}


def _registered():
    from protocols.board.servos import DRIVERS

    return list(DRIVERS)


@pytest.mark.parametrize("name", _registered())
def test_every_registered_driver_opens_from_its_spec_and_moves_its_far_side(name, tmp_path):
    """parse_spec -> make_driver -> open -> one update (the calibration's +20°, +10 mL)
    arrives at the far side of the bus, in the units the registry says the driver takes."""
    from protocols.board.servos import DRIVERS, make_driver, parse_spec
    from protocols.board.servos.calibration import load_calibration

    assert name in FAR_SIDES, f"registered servo driver {name!r} has no far side in this test"
    text, overrides, seen, close = FAR_SIDES[name](tmp_path)
    try:
        spec = parse_spec(text)
        assert spec.kind == name and spec.units == DRIVERS[name].units
        cal = load_calibration(spec.units)
        driver = make_driver(spec, cal, **overrides).open()
        try:
            assert driver.name == name and driver.calibration.units == spec.units
            outputs = cal.to_outputs(np.full(36, 20.0), np.full(2, 10.0))
            assert not np.allclose(outputs, cal.neutral_outputs())
            driver.write(outputs)
            tolerance = 2.5 if name == "pca9685" else 0.5  # a PCA9685 count is 4.9 µs

            def arrived():
                got = seen()
                return got is not None and np.allclose(got, outputs, atol=tolerance)
            assert _wait(arrived), f"{name}: the update did not reach the far side: {seen()}"
        finally:
            driver.close()
    finally:
        close()


def test_an_unknown_driver_lists_the_registered_ones_in_one_line(capsys):
    from protocols.board.servos import DRIVERS
    from squidctl.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["board", "serve", "--servos", "servo9000:/dev/x", "--listen", "socket://127.0.0.1:0"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.count("\n") == 1 and "unknown driver 'servo9000'" in err
    assert all(kind.syntax in err for kind in DRIVERS.values())


def test_a_new_driver_is_one_registration(monkeypatch):
    """Registered once, a driver is in the --servos help, parses and builds -- nothing else
    in the tree names it (here: the sim driver's module under a new name)."""
    from protocols.board.servos import (
        DRIVERS,
        ServoKind,
        make_driver,
        parse_spec,
        register_driver,
        spec_help,
    )
    from protocols.board.servos.sim import SimDriver

    monkeypatch.setattr("protocols.board.servos.registry.DRIVERS", dict(DRIVERS))
    register_driver(ServoKind("bench", "bench[:LOG]", "a test rig", "protocols.board.servos.sim",
                              needs_args=False, extra="bench"))
    assert "bench[:LOG] (a test rig; extra bench)" in spec_help()
    driver = make_driver(parse_spec("bench"), Calibration.default())
    assert isinstance(driver, SimDriver) and driver.log_path is None
    with pytest.raises(ValueError, match="registered twice"):
        register_driver(ServoKind("bench", "bench", "again", "protocols.board.servos.sim"))
