"""The vehicle failsafes (sim.failsafe) through ``mavlink serve`` against the sensor-level
simulated board: a fault at a board time, the action within 0.1 s of its timeout, the
STATUSTEXT a pymavlink station receives, and nothing moving after a disarm.  The pure timers
are tested to the millisecond in tests/sim/test_failsafe.py; here one run per failsafe
(``python benchmarks/failsafe_timing.py`` runs three of each)."""

from __future__ import annotations

import pytest
from failsafe_cases import CASES, run_case


@pytest.mark.parametrize("name", ["leak", "battery_low", "pressure", "depth", "pilot"])
def test_a_failsafe_acts_within_a_tenth_of_a_second_of_its_timeout(name):
    r = run_case(name)
    assert CASES[name].text in r.statustext
    assert -0.1 <= r.delay_s <= 0.1, r
    assert r.disarmed is CASES[name].disarms
    assert r.fins_flat_after
