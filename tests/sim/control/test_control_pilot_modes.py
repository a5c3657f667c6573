"""ArduSub's modes on the model (sim.control.pilot_modes): what MAVProxy's `mode ALT_HOLD` etc. would
drive, without the wire (protocols.ground.gcs_bridge decodes MAVLink and calls these)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.control.autopilot import Autopilot
from sim.control.pilot_modes import ARDUSUB_MODES, ArduSubModes, Sticks
from sim.core.states import IPHI, N_STATE
from sim.model.params import load_preset
from sim.model.sixdof import IPSI, IU, IX, IY, IZ, Simulator


def _fly(modes, sim, seconds, sticks=Sticks()):
    modes.sticks(sticks)
    for _ in range(int(round(seconds / sim.dt))):
        command = modes.command(sim.time, sim.state)
        assert command is not None
        sim.step(command)
    return sim.state


def test_mode_numbers_and_refusals():
    assert ARDUSUB_MODES == {"STABILIZE": 0, "ALT_HOLD": 2, "GUIDED": 4, "POSHOLD": 16,
                             "MANUAL": 19}
    modes = ArduSubModes()
    assert "ACRO is not available" in modes.set_mode(1, np.zeros(N_STATE), 0.0)
    assert "mode 42" in modes.set_mode(42, np.zeros(N_STATE), 0.0)
    assert modes.mode == "MANUAL" and modes.command(0.0, np.zeros(N_STATE)) is None
    assert modes.go_to(1.0, 0.0, 0.0, np.zeros(N_STATE), 0.0) == "a position target needs GUIDED mode"


@pytest.mark.slow  # a long physics run (over 2 s on one core)
def test_alt_hold_holds_depth_and_throttle_moves_it():
    sim = Simulator()
    state = np.zeros(N_STATE)
    state[IU] = 0.2
    state[IZ] = -0.5
    sim.reset(state)
    modes = ArduSubModes(Autopilot())
    assert modes.set_mode(2, sim.state, 0.0) is None and modes.custom_mode == 2
    after = _fly(modes, sim, 40.0, Sticks(forward=1.0))
    assert -after[IZ] == pytest.approx(0.5, abs=0.02)
    assert after[IU] == pytest.approx(0.2, abs=0.01)
    _fly(modes, sim, 10.0, Sticks(forward=1.0, throttle=1.0))  # up at 0.04 m/s for 10 s
    after = _fly(modes, sim, 40.0, Sticks(forward=1.0))
    assert -after[IZ] == pytest.approx(0.1, abs=0.03)
    psi0 = after[IPSI]
    after = _fly(modes, sim, 4.0, Sticks(forward=1.0, yaw=1.0))  # yaw right
    assert after[IPSI] < psi0 - math.radians(20)


def test_poshold_holds_the_point_in_a_current_and_sticks_move_it():
    sim = Simulator(current=(-0.05, 0.0, 0.0))
    modes = ArduSubModes(Autopilot())
    assert modes.set_mode(16, sim.state, 0.0) is None
    after = _fly(modes, sim, 60.0)
    assert math.hypot(after[IX], after[IY]) < 0.05
    _fly(modes, sim, 10.0, Sticks(forward=1.0))  # the held point moves 0.5 m ahead
    after = _fly(modes, sim, 60.0)
    assert after[IX] == pytest.approx(0.5, abs=0.05)


def test_guided_goes_to_a_ned_point_and_holds_it():
    sim = Simulator(params=load_preset())
    modes = ArduSubModes(Autopilot())
    assert modes.set_mode(4, sim.state, 0.0) is None
    assert modes.go_to(2.0, 0.0, 0.3, sim.state, 0.0) is None  # 2 m north, 0.3 m down
    after = _fly(modes, sim, 80.0)
    assert math.hypot(after[IX] - 2.0, after[IY]) < 0.1
    assert -after[IZ] == pytest.approx(0.3, abs=0.03)


def test_stabilize_levels_and_throttle_is_a_heave_force():
    sim = Simulator()
    state = np.zeros(N_STATE)
    state[IU] = 0.2
    state[IPHI] = math.radians(10)  # rolled 10°
    sim.reset(state)
    modes = ArduSubModes(Autopilot())
    assert modes.set_mode(0, sim.state, 0.0) is None
    after = _fly(modes, sim, 30.0, Sticks(forward=1.0, throttle=-1.0))  # push down
    assert abs(math.degrees(after[3])) < 2.0
    assert after[IZ] < -0.1  # went down
