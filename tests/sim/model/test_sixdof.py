"""The 6-DOF model's kernels: equal to the numpy reference, pure, integrated correctly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError
from sim.model.charts import LEFT, RIGHT, load_chart
from sim.model.params import load_preset
from sim.model.sixdof import (
    C_BG,
    IPSI,
    IR,
    IU,
    IV,
    N_COMMAND,
    N_STATE,
    STOP_U_BELOW,
    Simulator,
    derivative,
    derivative_reference,
    fin_forces_into,
    integrate,
    locate_stop,
    pack_command,
    pack_params,
    rk4_step,
)

PARAMS = load_preset()
# the lift coefficients are exercised with non-zero values whatever the preset ships
PARAMS_LIFT = PARAMS.replace(lift_yuv_kg_m=12.5, lift_zuw_kg_m=30.0)


def random_cases(seed: int, count: int):
    rng = np.random.default_rng(seed)
    for k in range(count):
        state = rng.normal(size=N_STATE) * np.array(
            [5, 5, 5, 0.5, 0.5, 3, 0.3, 0.1, 0.1, 0.3, 0.3, 0.5])
        command = np.array([
            rng.uniform(-2, 2), math.radians(rng.uniform(0, 60)), math.radians(rng.uniform(-30, 30)),
            rng.uniform(-2, 2), math.radians(rng.uniform(0, 60)), math.radians(rng.uniform(-30, 30)),
            math.radians(rng.uniform(-30, 30)), rng.uniform(0, 0.005),
        ])
        if k % 7 == 0:
            command[0] = 0.0  # a flat fin
        if k % 11 == 0:
            state[IU] = 0.0  # the tail-lift limit u → 0
        yield state, command


@pytest.mark.parametrize("chart", ["ch4", "ch3"])
def test_compiled_derivative_equals_numpy_reference(chart):
    p = pack_params(PARAMS_LIFT, chart)
    worst = 0.0
    for state, command in random_cases(seed=3, count=300):
        fast = derivative(state, command, p)
        slow = derivative_reference(state, command, p)
        scale = np.maximum(np.abs(slow), 1e-3)
        worst = max(worst, float(np.max(np.abs(fast - slow) / scale)))
    assert worst < 1e-11


def test_fin_forces_match_the_chart_module():
    """The packed kernel agrees with FinChart.fin_forces (an independent code path)."""
    chart = load_chart("ch4")
    p = pack_params(PARAMS, chart)
    out = np.empty(4)
    lever = PARAMS.fin_lever_arm_m
    for state, command in random_cases(seed=5, count=100):
        fin_forces_into(state, command, p, out)
        for side, (n, amp), (fx, fy) in (
            (RIGHT, (command[0], command[1]), (out[0], out[1])),
            (LEFT, (command[3], command[4]), (out[2], out[3])),
        ):
            u_local = state[IU] + side * lever * state[IR]  # Eq. 4.21, upper sign right fin
            ref_x, ref_y = chart.fin_forces(u_local, n, math.degrees(amp), side,
                                            PARAMS.density_kg_m3, PARAMS.fin_length_m)
            assert fx == pytest.approx(float(ref_x), rel=1e-12, abs=1e-12)
            assert fy == pytest.approx(float(ref_y), rel=1e-12, abs=1e-12)


def test_prepared_paths_equal_the_command_paths():
    """The hot loops prepare the command once (``prepare_command``) and reuse it; stepping that
    way is bit-identical to stepping from the command vector each time."""
    from sim.model.sixdof import (
        N_PREPARED,
        derivative_prepared,
        fin_forces_prepared,
        prepare_command,
        rk4_step_prepared,
    )

    p = pack_params(PARAMS_LIFT)
    scratch = np.empty((5, N_STATE))
    for state, command in random_cases(seed=13, count=50):
        prep = prepare_command(command, p, np.empty(N_PREPARED))
        assert np.array_equal(derivative_prepared(state, prep, p, np.empty(N_STATE)),
                              derivative(state, command, p))
        assert np.array_equal(fin_forces_prepared(state, prep, p, np.empty(4)),
                              fin_forces_into(state, command, p, np.empty(4)))
        assert np.array_equal(rk4_step_prepared(state, prep, p, 0.01, np.empty(N_STATE), scratch),
                              rk4_step(state, command, p, 0.01, np.empty(N_STATE), scratch))


def test_derivative_is_pure():
    p = pack_params(PARAMS_LIFT)
    for state, command in random_cases(seed=9, count=5):
        s0, c0, p0 = state.copy(), command.copy(), p.copy()
        first = derivative(state, command, p)
        second = derivative(state, command, p)
        assert np.array_equal(first, second)
        assert np.array_equal(state, s0) and np.array_equal(command, c0) and np.array_equal(p, p0)


def test_pack_command_reads_every_field():
    command = FinCommand(right=FinWave(1.5, 40.0, 10.0), left=FinWave(-0.5, 30.0, -20.0),
                         caudal_deg=15.0, bg_m=0.002)
    vec = pack_command(command, PARAMS)
    assert vec.shape == (N_COMMAND,)
    assert vec.tolist() == pytest.approx([1.5, math.radians(40), math.radians(10), -0.5,
                                          math.radians(30), math.radians(-20), math.radians(15),
                                          0.002])
    assert pack_command(FinCommand(), PARAMS)[C_BG] == PARAMS.bg_m  # None keeps the vehicle's
    with pytest.raises(InputError, match="K·fL"):
        pack_command(FinCommand(right=FinWave(1.0, 45.0, 0.0, wave_number=2.0)), PARAMS)
    with pytest.raises(InputError, match="BG"):
        pack_command(FinCommand(bg_m=-0.001), PARAMS)


def test_rk4_matches_solve_ivp_on_a_spiral():
    """A 20 s side-fin spiral (all six degrees of freedom move) against DOP853 at tight tolerance."""
    from scipy.integrate import solve_ivp

    p = pack_params(PARAMS_LIFT)
    command = pack_command(FinCommand.differential(1.0, 0.5, center_deg=15.0), PARAMS)
    dt, steps = 0.01, 2000
    state = np.zeros(N_STATE)
    scratch = np.empty((5, N_STATE))
    for _ in range(steps):
        rk4_step(state, command, p, dt, state, scratch)
    ref = solve_ivp(lambda t, y: derivative(y, command, p), (0.0, dt * steps), np.zeros(N_STATE),
                    method="DOP853", rtol=1e-11, atol=1e-12)
    assert ref.success
    assert np.max(np.abs(state - ref.y[:, -1])) < 1e-7
    assert abs(state[IPSI]) > 1.0  # it did turn: the comparison is not of a trivial path


def test_rk4_is_fourth_order():
    p = pack_params(PARAMS_LIFT)
    command = pack_command(FinCommand.differential(1.0, 0.5, center_deg=15.0), PARAMS)

    def run(dt):
        state = np.zeros(N_STATE)
        scratch = np.empty((5, N_STATE))
        for _ in range(int(round(4.0 / dt))):
            rk4_step(state, command, p, dt, state, scratch)
        return state

    fine = run(0.0025)
    ratio = np.linalg.norm(run(0.04) - fine) / np.linalg.norm(run(0.02) - fine)
    assert 12 < ratio < 20  # 2⁴ = 16, less the small error of the "fine" run


def test_integrate_logs_and_stops_inside_the_step():
    p = pack_params(PARAMS)
    state = np.zeros(N_STATE)
    state[IU] = 0.23
    command = pack_command(FinCommand.both(-1.0), PARAMS)
    log = np.zeros((500, N_STATE))
    forces = np.zeros((500, 4))
    previous = np.zeros(N_STATE)
    taken = integrate(state, command, p, 0.01, 500, STOP_U_BELOW, 0.0, log, forces, 0, 1, previous)
    assert 0 < taken < 500 and state[IU] <= 0.0 < previous[IU]
    assert np.array_equal(log[taken - 1], state) and not log[taken:].any()
    assert forces[0, 0] < 0 and forces[0, 2] < 0  # reversed waves push backwards
    h, at_stop = locate_stop(previous, command, p, 0.01, STOP_U_BELOW, 0.0)
    assert 0.0 < h <= 0.01 and abs(at_stop[IU]) < 1e-12


def test_simulator_api():
    sim = Simulator(dt=0.02)
    assert sim.time == 0.0 and not sim.state.any()
    command = FinCommand.differential(1.0, 0.5)
    for _ in range(50):
        state = sim.step(command)
    assert sim.time == pytest.approx(1.0)
    assert state[IU] > 0 and state[IR] > 0  # faster right fin: forward and turning left
    assert np.array_equal(state, sim.state)
    state[IU] = 99.0  # returned states are copies
    assert sim.state[IU] != 99.0
    forces = sim.fin_forces
    assert forces.right_x_n > forces.left_x_n > 0
    assert forces.right_y_n > 0 > forces.left_y_n  # Eq. 4.24: inward on both fins
    sim.reset()
    assert sim.time == 0.0 and not sim.state.any()
    start = np.zeros(N_STATE)
    start[IV] = 0.1
    assert sim.reset(start)[IV] == 0.1
    with pytest.raises(InputError):
        Simulator(dt=0.0)
    with pytest.raises(InputError):
        sim.reset([1.0, 2.0])


def test_straight_run_settles_at_the_thrust_drag_balance():
    """Independent check: the speed where 2 f_xp(u) = Cx u² by root finding on the chart."""
    from scipy.optimize import brentq

    chart = load_chart("ch4")
    sim = Simulator(chart=chart)
    command = FinCommand.both(1.0, 45.0)
    for _ in range(6000):
        sim.step(command)
    balance = brentq(lambda u: 2 * chart.thrust(u, 1.0, 45.0, PARAMS.density_kg_m3,
                                                   PARAMS.fin_length_m) - PARAMS.drag_x_kg_m * u * u,
                     0.01, 1.0)
    state = sim.state
    assert state[IU] == pytest.approx(balance, rel=1e-6)
    assert np.all(state[[1, 2, 3, 4, 5, 7, 8, 9, 10, 11]] == 0.0)  # nothing else moves
