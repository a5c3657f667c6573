"""Fin allocation: round trip through the model's own forces, the envelope, the priorities."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.control.allocation import AllocationLimits, FinAllocator, actuator_wrench, within
from sim.core.commands import FinCommand, FinWave
from sim.core.states import N_STATE
from sim.model import sixdof
from sim.model.params import load_preset

PARAMS = load_preset()
P = sixdof.pack_params(PARAMS)
ALLOCATOR = FinAllocator(P, AllocationLimits.from_params(PARAMS))


def _feasible_cases(seed, count):
    """Demands made by commands inside the allocator's envelope, so each can be given."""
    rng = np.random.default_rng(seed)
    lim = ALLOCATOR.limits
    made = 0
    while made < count:
        state = np.zeros(N_STATE)
        state[sixdof.IU] = rng.uniform(0.0, 0.25)
        state[sixdof.IW] = rng.normal() * 0.005
        state[sixdof.IR] = rng.normal() * 0.05
        waves = []
        ok = True
        for side in (1.0, -1.0):
            n = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 2.0)
            u_local = state[sixdof.IU] + side * ALLOCATOR.lever * state[sixdof.IR]
            fx, fy, j = ALLOCATOR._per_theta(u_local, n)
            center = rng.uniform(-30.0, 30.0)
            theta = rng.uniform(5.0, 50.0)
            if (abs(j) > lim.max_advance or fy <= 0 or np.sign(fx) != np.sign(n)
                    or theta > ALLOCATOR._theta_limit(n, center)):
                ok = False
            waves.append(FinWave(float(n), theta, center))
        if not ok:
            continue
        caudal = rng.uniform(-20.0, 20.0) if state[sixdof.IU] >= lim.min_speed_m_s else 0.0
        command = FinCommand(right=waves[0], left=waves[1], caudal_deg=caudal)
        made += 1
        yield state, actuator_wrench(state, command, P)


def test_round_trip_allocation_then_model_gives_the_demand_within_one_percent():
    results = [ALLOCATOR.allocate(demand, state) for state, demand in _feasible_cases(1, 200)]
    missed = [a for a in results if not within(a.achieved, a.demand, 0.01)]
    # every demand here was made by a command inside the envelope, so each is feasible
    assert not missed, [(m.demand.round(4), m.achieved.round(4), m.notes) for m in missed[:3]]
    assert not any(a.saturated for a in results)


def test_the_command_respects_the_envelope():
    from sim.model.envelope import envelope_for

    envelope = envelope_for(PARAMS)
    lim = ALLOCATOR.limits
    rng = np.random.default_rng(2)
    for _ in range(150):
        state = np.zeros(N_STATE)
        state[sixdof.IU] = rng.uniform(0.0, 0.25)
        demand = rng.normal(size=6) * np.array([3, 1, 1, 0.3, 0.1, 1])
        command = ALLOCATOR.allocate(demand, state).command
        envelope.check_command(command)  # the vehicle's own envelope (sim.model.envelope) accepts it
        assert envelope.command_problem(command) is None
        for wave in (command.right, command.left):
            assert abs(wave.freq_hz) <= lim.max_freq_hz + 1e-9
            assert wave.amplitude_deg <= lim.max_amplitude_deg + 1e-6
            assert abs(wave.center_deg) <= lim.max_center_deg + 1e-9
            peak = 2 * math.pi * abs(wave.freq_hz) * wave.amplitude_deg
            assert peak <= PARAMS.servo_rate_deg_s * (1 + 1e-6)
        assert abs(command.caudal_deg) <= lim.caudal_range_deg + 1e-9


def test_an_impossible_demand_saturates_and_keeps_yaw_before_surge():
    state = np.zeros(N_STATE)
    state[sixdof.IU] = 0.2
    result = ALLOCATOR.allocate([30.0, 0.0, 0.0, 0.0, 0.0, 2.0], state)
    assert result.saturated
    given_up = result.given_up
    assert abs(given_up["N"]) <= 0.01 * 2.0  # yaw kept
    assert given_up["X"] > 5.0  # surge given up
    assert any("surge" in note for note in result.notes)


def test_heave_is_bought_with_surge_when_the_fins_need_thrust_for_it():
    """At rest Kx > 0 means no vertical force without thrust: the allocator adds the least
    surge that lets both fins give the heave, and says so."""
    result = ALLOCATOR.allocate([0.0, 0.0, 0.2, 0.0, 0.0, 0.0], np.zeros(N_STATE))
    assert result.achieved[2] == pytest.approx(0.2, rel=0.01)
    assert result.achieved[0] > 0.0 and abs(result.achieved[5]) < 1e-6
    assert any("surge" in note for note in result.notes)


def test_sway_is_given_up_first_and_pitch_needs_flow():
    at_rest = ALLOCATOR.allocate([1.0, 0.3, 0.0, 0.0, 0.05, 0.0], np.zeros(N_STATE))
    assert at_rest.achieved[0] == pytest.approx(1.0, rel=0.01)
    assert abs(at_rest.given_up["Y"]) > 0.1  # at J = 0 a fin's f_x/F is fixed: no sway
    assert at_rest.given_up["M"] == pytest.approx(0.05)  # no caudal lift at u = 0
    assert any("pitch" in note for note in at_rest.notes)


def test_flat_fins_for_a_zero_demand():
    result = ALLOCATOR.allocate(np.zeros(6), np.zeros(N_STATE))
    assert result.command.right.freq_hz == 0.0 and result.command.left.freq_hz == 0.0
    assert np.allclose(result.achieved, 0.0)


def test_heave_at_low_speed_is_given_at_a_frequency_that_can_make_it():
    # at 0.05 m/s the smallest thrust-to-force ratio is at 0.2 Hz, where a fin's force per
    # unit amplitude is a hundredth of 2 Hz's: the allocator asked for R_min's thrust there,
    # could not make it, and scaled the whole demand down to 0.15 N of the 1 N (issue 23's
    # ALT_HOLD kept sinking).  Now the heave is given, paid for with surge (priority Z > X).
    state = np.zeros(N_STATE)
    for u in (0.0, 0.05, 0.1):
        state[sixdof.IU] = u
        for z in (0.3, 1.0, 2.0):
            a = ALLOCATOR.allocate(np.array([0.0, 0.0, z, 0.0, 0.0, 0.0]), state)
            assert a.achieved[2] == pytest.approx(z, rel=0.01), (u, z, a.notes)
            assert a.achieved[5] == pytest.approx(0.0, abs=1e-3)  # yaw first: untouched
            made = actuator_wrench(state, a.command, P)
            assert made[2] == pytest.approx(z, rel=0.01)
