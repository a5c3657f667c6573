"""The vehicle failsafes (sim.operator.failsafe) through ``mavlink serve`` against the sensor-level
simulated board: a fault at a board time, the action within 0.1 s of its timeout, the
STATUSTEXT a pymavlink station receives, and nothing moving after a disarm.  The pure timers
are tested to the millisecond in tests/sim/operator/test_failsafe.py; here one run per failsafe
(``python benchmarks/failsafe_timing.py`` runs three of each)."""

from __future__ import annotations

import pytest

from tests.mavlink.failsafe_cases import CASES, run_case

pytestmark = pytest.mark.slow  # sensor-level boards and bridges on the wall clock (tests/conftest.py)


@pytest.mark.parametrize("name", ["leak", "battery_low", "pressure", "depth", "pilot", "crash"])
def test_a_failsafe_acts_within_a_tenth_of_a_second_of_its_timeout(name):
    r = run_case(name)
    assert CASES[name].text in r.statustext
    assert -0.1 <= r.delay_s <= 0.1, r
    if CASES[name].condition:  # the crash check's tilt: 0.25 s on the ramp, and the estimator
        assert 0.0 <= r.onset_after_fault_s <= 0.6, r
    assert r.disarmed is CASES[name].disarms
    assert r.fins_flat_after


def _arm_keeping_texts(c):
    """ARM as a station sends it; every STATUSTEXT before the ACK kept (the reason)."""
    import time

    c.conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    texts, deadline = [], time.monotonic() + 2.0
    while time.monotonic() < deadline:
        msg = c.conn.recv_match(blocking=True, timeout=0.1)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT" and msg.text.startswith("PreArm:"):
            texts.append(msg.text)
        if msg.get_type() == "COMMAND_ACK" and msg.command == 400:
            return msg, texts
    raise AssertionError("no COMMAND_ACK for the arm")


def test_arming_is_denied_with_the_first_failing_prearm_check_and_arming_check_relaxes_it():
    from protocols.board.sensors.simulated import SensorConfig
    from protocols.client.vehicle import in_process_sensor_board
    from tests.mavlink.failsafe_cases import _set_param
    from tests.support.ground import start_bridge, stop_bridge

    config = SensorConfig.load(fault=[
        {"sensor": "leak", "kind": "detected", "start_s": 0.0, "duration_s": 3.0},
        {"sensor": "battery", "kind": "bias", "bias": -1.5, "start_s": 0.0, "duration_s": 60.0}])
    served = start_bridge(vehicle=in_process_sensor_board(config))
    try:
        c = served.client
        c.drive(0.8)
        texts = []
        for expected in ("PreArm: Leak Detected", "PreArm: Battery 1 "):
            while served.bridge.vehicle.emulator.model_time_s < (0.5 if "Leak" in expected
                                                                  else 3.6):
                c.drive(0.1)
            ack, got = _arm_keeping_texts(c)
            assert ack.result == 2  # MAV_RESULT_DENIED
            assert got and got[-1].startswith(expected) and ("Leak" in expected or "below arming 7.00V" in got[-1]), got
            texts.append(got[-1])
            assert not served.bridge.armed
        _set_param(c, "ARMING_CHECK", 0)
        assert c.arm().result == 0 and served.bridge.armed  # the operator's choice
    finally:
        stop_bridge(served)
