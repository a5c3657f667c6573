"""Ocean current in the 6-DOF model: kernel = numpy reference, zero current changes nothing,
and the physics a uniform current must have (Galilean drift, steady speed through the water)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.core.commands import FinCommand
from sim.core.errors import InputError
from sim.model.current import OceanCurrent, current_from_mapping, parse_current
from sim.model.params import load_preset
from sim.model.sixdof import (
    IPSI,
    IU,
    IV,
    IX,
    IY,
    N_STATE,
    Simulator,
    derivative,
    derivative_reference,
    fin_forces_into,
    pack_params,
    set_current,
)

PARAMS_LIFT = load_preset().replace(lift_yuv_kg_m=12.5, lift_zuw_kg_m=30.0)


def _cases(seed, count):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        state = rng.normal(size=N_STATE) * np.array(
            [5, 5, 5, 0.5, 0.5, 3, 0.3, 0.1, 0.1, 0.3, 0.3, 0.5])
        command = np.array([
            rng.uniform(-2, 2), math.radians(rng.uniform(0, 60)), math.radians(rng.uniform(-30, 30)),
            rng.uniform(-2, 2), math.radians(rng.uniform(0, 60)), math.radians(rng.uniform(-30, 30)),
            math.radians(rng.uniform(-30, 30)), rng.uniform(0, 0.005)])
        velocity = rng.normal(size=3) * np.array([0.1, 0.1, 0.02])
        rate = rng.normal(size=3) * 0.001
        yield state, command, velocity, rate


@pytest.mark.parametrize("chart", ["ch4", "ch3"])
def test_kernel_equals_numpy_reference_with_a_current(chart):
    worst = 0.0
    for state, command, velocity, rate in _cases(seed=11, count=300):
        p = set_current(pack_params(PARAMS_LIFT, chart), velocity, rate)
        fast = derivative(state, command, p)
        slow = derivative_reference(state, command, p)
        scale = np.maximum(np.abs(slow), 1e-9)
        worst = max(worst, float(np.max(np.abs(fast - slow) / scale)))
    assert worst < 1e-10, worst


def test_zero_current_is_the_model_without_one_to_the_bit():
    p_plain = pack_params(PARAMS_LIFT)
    p_zero = set_current(pack_params(PARAMS_LIFT), (0.0, 0.0, 0.0))
    assert np.array_equal(p_plain, p_zero)  # the flag stays off: the no-current code path
    set_current(p_zero, (0.1, 0.0, 0.0))
    set_current(p_zero, (0.0, 0.0, 0.0))
    assert np.array_equal(p_plain, p_zero)
    plain = Simulator(PARAMS_LIFT)
    zero = Simulator(PARAMS_LIFT, current=(0.0, 0.0, 0.0))
    command = FinCommand.differential(1.0, 0.5, center_deg=10.0, caudal_deg=5.0)
    for _ in range(300):
        a = plain.step(command)
        b = zero.step(command)
    assert a.tobytes() == b.tobytes()


def test_the_reference_reduces_to_the_no_current_model():
    # with zero current the reference's relative-velocity form is the thesis's own form
    for state, command, _, _ in _cases(seed=5, count=50):
        p = pack_params(PARAMS_LIFT)
        np.testing.assert_allclose(derivative(state, command, p),
                                   derivative_reference(state, command, p), rtol=1e-11,
                                   atol=1e-14)


def test_a_vehicle_moving_with_the_water_feels_no_force():
    """Flat fins, ν = Rᵀ V_c: the relative velocity is zero, so the state drifts with the water."""
    velocity = np.array([0.03, -0.04, 0.0])
    sim = Simulator(current=velocity)
    psi = math.radians(30.0)
    state = np.zeros(N_STATE)
    state[IPSI] = psi
    # body-frame water velocity at ψ = 30°, level
    state[IU] = math.cos(psi) * velocity[0] + math.sin(psi) * velocity[1]
    state[IV] = -math.sin(psi) * velocity[0] + math.cos(psi) * velocity[1]
    sim.reset(state)
    for _ in range(1000):
        sim.step(FinCommand())
    final = sim.state
    np.testing.assert_allclose(final[[IX, IY]], velocity[:2] * 10.0, atol=1e-12)
    np.testing.assert_allclose(final[IU:IV + 1], state[IU:IV + 1], atol=1e-13)


def test_a_resting_vehicle_is_carried_towards_the_current():
    """Flat fins at rest in a 0.05 m/s current: (M + Mx) du_r/dt = −Cx u_r², so the relative
    speed decays as u_r(t) = c / (1 + Cx c t / (M + Mx)), the exact solution."""
    params = load_preset()
    c = 0.05
    sim = Simulator(params, current=(c, 0.0, 0.0))
    for _ in range(6000):
        sim.step(FinCommand())
    exact = c - c / (1 + params.drag_x_kg_m * c * 60.0 / params.surge_inertia_kg)
    assert sim.state[IU] == pytest.approx(exact, rel=1e-9)


def test_steady_speed_through_the_water_is_the_still_water_speed():
    """Swimming into a 0.05 m/s head current, the speed through the water is the still-water
    speed and the speed over ground is 0.05 m/s less."""
    command = FinCommand.both(1.0)
    still = Simulator()
    head = Simulator(current=(-0.05, 0.0, 0.0))
    for _ in range(12000):
        still.step(command)
        head.step(command)
    u_still = still.state[IU]
    assert head.state[IU] == pytest.approx(u_still - 0.05, abs=1e-6)
    # the fin forces are those of the relative advance
    p = set_current(pack_params(), (-0.05, 0.0, 0.0))
    forces_head = fin_forces_into(head.state, head._command_vec, p, np.empty(4))
    forces_still = fin_forces_into(still.state, still._command_vec, pack_params(), np.empty(4))
    np.testing.assert_allclose(forces_head, forces_still, rtol=1e-5)


def test_varying_current_is_seeded_slow_and_its_rate_is_its_derivative():
    current = OceanCurrent((0.05, 0.0, 0.0), variation_m_s=0.01, seed=3)
    again = OceanCurrent((0.05, 0.0, 0.0), variation_m_s=0.01, seed=3)
    other = OceanCurrent((0.05, 0.0, 0.0), variation_m_s=0.01, seed=4)
    assert np.array_equal(current.at(37.0)[0], again.at(37.0)[0])
    assert not np.array_equal(current.at(37.0)[0], other.at(37.0)[0])
    h = 1e-3
    for t in (0.0, 12.3, 400.0):
        numeric = (current.at(t + h)[0] - current.at(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(current.at(t)[1], numeric, atol=1e-9)
        assert current.at(t)[0][2] == 0.0
    samples = np.array([current.at(t)[0] for t in np.linspace(0, 20000, 20001)])
    rms = np.sqrt(np.mean((samples[:, :2] - [0.05, 0.0]) ** 2))
    assert 0.006 < rms < 0.014  # the RMS per axis is the requested 0.01 m/s (finite sample)
    sim = Simulator(current=current)
    for _ in range(100):
        sim.step(FinCommand())
    assert sim.param_vector[-7] == 1.0  # flag on


def test_current_parsing_and_errors():
    assert parse_current("0.05,0,0").velocity_m_s == (0.05, 0.0, 0.0)
    assert parse_current("0.05, 0.02").velocity_m_s == (0.05, 0.02, 0.0)
    assert parse_current(None).zero
    for bad in ("a,b", "1", "1,2,3,4", "nan,0,0"):
        with pytest.raises(InputError):
            parse_current(bad)
    table = current_from_mapping({"velocity": [0.05, 0, 0], "variation": 0.01, "seed": 2}, "f")
    assert table.variation_m_s == 0.01 and table.seed == 2
    with pytest.raises(InputError, match="unknown key"):
        current_from_mapping({"velocty": [0, 0, 0]}, "f")
    with pytest.raises(InputError):
        current_from_mapping("0.05", "f")


def test_set_params_keeps_the_current():
    sim = Simulator(current=(0.05, 0.0, 0.0))
    sim.set_params(load_preset().replace(drag_x_kg_m=50.0))
    assert sim.param_vector[sixdof_current_slot()] == 0.05
    assert sim.params.drag_x_kg_m == 50.0


def sixdof_current_slot():
    from sim.model.sixdof import P_CURRENT0

    return P_CURRENT0


@pytest.mark.parametrize("with_current", [False, True])
def test_integrate_and_the_step_kernels_agree_with_and_without_a_current(with_current):
    """The current's path is compiled in separately (``integrate`` chooses once per run,
    ``rk4_step_prepared`` once per step): each of them, and the fin forces ``integrate`` logs,
    equals stepping ``rk4_step`` one step at a time to the bit, and RK4 on the numpy reference
    within round-off."""
    from sim.model.sixdof import (
        N_PREPARED,
        STOP_NONE,
        fin_forces_prepared,
        integrate,
        prepare_command,
        rk4_step,
        rk4_step_prepared,
    )

    dt, steps = 0.01, 40
    scratch = np.empty((5, N_STATE))
    for state0, command, velocity, rate in _cases(seed=23, count=20):
        p = pack_params(PARAMS_LIFT)
        if with_current:
            set_current(p, velocity, rate)
        prep = prepare_command(command, p, np.empty(N_PREPARED))
        log = np.zeros((steps, N_STATE))
        log_forces = np.zeros((steps, 4))
        state = state0.copy()
        assert integrate(state, command, p, dt, steps, STOP_NONE, 0.0, log, log_forces, 0, 1,
                         np.empty(N_STATE)) == steps
        stepped = state0.copy()
        by_prep = state0.copy()
        ref = state0.copy()
        for k in range(steps):
            rk4_step(stepped, command, p, dt, stepped, scratch)
            rk4_step_prepared(by_prep, prep, p, dt, by_prep, scratch)
            assert np.array_equal(log[k], stepped) and np.array_equal(by_prep, stepped)
            assert np.array_equal(log_forces[k], fin_forces_prepared(stepped, prep, p,
                                                                      np.empty(4)))
            k1 = derivative_reference(ref, command, p)
            k2 = derivative_reference(ref + 0.5 * dt * k1, command, p)
            k3 = derivative_reference(ref + 0.5 * dt * k2, command, p)
            k4 = derivative_reference(ref + dt * k3, command, p)
            ref = ref + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        assert np.array_equal(state, stepped)
        np.testing.assert_allclose(state, ref, rtol=1e-9, atol=1e-12)
