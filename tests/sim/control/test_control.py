"""Controller building blocks: gains placed on the linearised model, references, LOS, metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.control.autopilot import (
    AXIS_HEAVE,
    AXIS_SURGE,
    AXIS_YAW,
    PID,
    Autopilot,
    BrakePredictor,
    Reference,
    linearise,
    wrap_angle,
)
from sim.control.guidance import LineOfSight, corner_speed, distance_to_polyline
from sim.core.states import N_STATE
from sim.model import sixdof
from sim.model.params import ControlGains, control_gains_from_mapping, load_preset
from sim.runs.assist import step_response

PARAMS = load_preset()
P = sixdof.pack_params(PARAMS)


def test_linearised_plants_are_the_models_own_slopes():
    plants = linearise(P, PARAMS.bg_m, speed_m_s=0.2)
    # surge: (M + Mx) and d(Cx u²)/du = 2 Cx u at 0.2 m/s
    assert plants[AXIS_SURGE].inertia == pytest.approx(PARAMS.mass_kg + PARAMS.added_mass_x_kg)
    assert plants[AXIS_SURGE].damping == pytest.approx(2 * PARAMS.drag_x_kg_m * 0.2, rel=1e-4)
    # heave: C_zuw |u| plus the tail's Eq. 4.19 slope 0.161 u² · (180/π)/u
    expected = PARAMS.lift_zuw_kg_m * 0.2 + PARAMS.tail_lift_kg_m_deg * 0.2 * 180 / math.pi
    assert plants[AXIS_HEAVE].damping == pytest.approx(expected, rel=1e-4)
    # yaw: quadratic damping has no slope at r = 0
    assert plants[AXIS_YAW].damping == pytest.approx(0.0, abs=1e-6)
    # roll/pitch stiffness BG·M·g
    assert plants[3].stiffness == pytest.approx(PARAMS.bg_m * PARAMS.mass_kg * 9.81, rel=1e-6)


def test_placed_pid_puts_the_closed_loop_poles_where_asked():
    plant = linearise(P, PARAMS.bg_m, 0.2)[AXIS_HEAVE]
    omega, zeta, ratio = 0.25, 1.0, 0.25
    pid = PID.placed(plant, omega, zeta, ratio)
    # m s³ + (d + Kd) s² + (k + Kp) s + Ki
    poles = np.roots([plant.inertia, plant.damping + pid.kd, plant.stiffness + pid.kp, pid.ki])
    wanted = np.roots(np.polymul([1, 2 * zeta * omega, omega ** 2], [1, ratio * omega]))
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(wanted), atol=1e-6)


def test_the_gains_follow_the_parameter_file(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('[hydro]\ndrag_x_kg_m = 50\n[control]\nheading_bandwidth_rad_s = 0.4\n'
                    'depth_damping = { value = 0.8, unit = "1", source = "tuned" }\n')
    from sim.model.params import load_control_gains, load_params

    gains = load_control_gains(path)
    assert gains.heading_bandwidth_rad_s == 0.4 and gains.depth_damping == 0.8
    assert load_params(path).drag_x_kg_m == 50.0  # the vehicle's coefficients ignore [control]
    slow = Autopilot(gains=gains).design(0.2)["heading"]
    fast = Autopilot().design(0.2)["heading"]
    assert slow.kp < fast.kp
    from sim.core.errors import InputError

    with pytest.raises(InputError, match="control.nonsense"):
        control_gains_from_mapping({"control": {"nonsense": 1}}, "f")
    with pytest.raises(InputError, match="must be > 0"):
        control_gains_from_mapping({"control": {"heading_damping": -1}}, "f")
    assert ControlGains().replace(heading_damping=0.7).heading_damping == 0.7


def test_reference_reaches_its_target_without_overshoot():
    ref = Reference(0.0, rate_max=0.05, accel_max=0.002, bandwidth=0.25)
    values = []
    for _ in range(10000):
        ref.step(1.0, 0.01)
        values.append(ref.value)
        assert abs(ref.velocity) <= 0.05 + 1e-12
    values = np.array(values)
    assert values.max() <= 1.0 + 1e-3  # the discrete steps' last bit
    assert values[-1] == pytest.approx(1.0, abs=1e-4)
    angle = Reference(math.radians(170), 0.3, 0.1, 0.8, angular=True)
    for _ in range(3000):
        angle.step(math.radians(-170), 0.01)  # the short way, through 180°
    assert wrap_angle(angle.value - math.radians(-170)) == pytest.approx(0.0, abs=1e-3)


def test_line_of_sight_geometry_and_switching():
    los = LineOfSight([(4.0, 0.0, 0.0), (8.0, 0.0, -1.0)], (0.0, 0.0), 1.0, 0.2)
    course, depth, done = los.update(1.0, 0.5)  # left of the track (y > 0): steer right
    assert los.cross_track_m == pytest.approx(0.5)
    assert course == pytest.approx(math.atan(-0.5))
    assert depth == pytest.approx(0.0) and not done
    los.update(3.9, 0.0)  # within the acceptance of a straight-on waypoint: next leg
    assert los.index == 2
    _, depth, _ = los.update(5.0, 0.0)
    assert depth == pytest.approx(1.0)  # z = −1 m is 1 m deep
    _, _, done = los.update(8.0, 0.0)
    assert done
    corner = LineOfSight([(4.0, 0.0, 0.0), (4.0, 4.0, 0.0)], (0.0, 0.0), 1.0, 0.2)
    corner.update(3.95, 0.0)
    assert corner.index == 1  # a sharp corner waits for advance() (stop and turn)
    assert corner.next_course_rad == pytest.approx(math.pi / 2)
    corner.advance()
    assert corner.index == 2
    assert corner_speed(0.2, 10.0, 0.0, 0.0, 0.02) == pytest.approx(0.2)
    assert corner_speed(0.2, 0.1, math.pi / 2, 0.0, 0.02) == pytest.approx(math.sqrt(0.004))
    assert corner_speed(0.2, 10.0, 0.0, math.radians(45), 0.02) == 0.0
    d = distance_to_polyline(np.array([[2.0, 1.0], [5.0, 0.0], [4.0, 2.0]]),
                             np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]]))
    np.testing.assert_allclose(d, [1.0, 1.0, 0.0])


def test_step_response_metrics_on_a_known_curve():
    t = np.linspace(0, 100, 10001)
    # a second-order response with ζ = 0.5, ω = 1: overshoot exp(−π ζ/√(1−ζ²)) = 16.3%
    zeta, wn = 0.5, 1.0
    wd = wn * math.sqrt(1 - zeta ** 2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2)
                                      * np.sin(wd * t))
    m = step_response(t, 2.0 * y, 0.0, 2.0)
    assert m["overshoot_pct"] == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(
        1 - zeta ** 2)), rel=1e-3)
    # 2% settling of this curve: the envelope exp(−ζωt)/√(1−ζ²) ≤ 0.02 gives ≈ 8.1 s
    assert 6.0 < m["settling_time_s"] < 8.5
    assert abs(m["steady_error"]) < 1e-6
    assert m["held_max_error"] <= 0.02 * 2.0 + 1e-9


def test_brake_predictor_agrees_with_the_1dof_min_time_strategy():
    from sim.model.charts import load_chart
    from sim.model.onedof import STRATEGIES, TRANSLATIONAL, OneDofModel

    predictor = BrakePredictor(PARAMS, load_chart("ch4"), 2.0, 45.0)
    model = OneDofModel.build(TRANSLATIONAL, PARAMS, load_chart("ch4"), 45.0)
    for v in (0.05, 0.15, 0.23):
        assert predictor.frequency(v) == pytest.approx(STRATEGIES["min-time"].frequency(
            model, v, 2.0), abs=0.02)
    # Table 3.1's case as sim.runs.braking runs it: from the 1 Hz steady speed, min-time at 2 Hz
    from sim.runs.braking import brake_test

    report = brake_test(TRANSLATIONAL, PARAMS, load_chart("ch4"), brake_freqs_hz=[2.0],
                        strategies=["min-time"])
    row = report.rows[0]
    assert predictor.time(report.steady_velocity) == pytest.approx(row.stop_time_s, rel=2e-3)
    assert predictor.distance(report.steady_velocity) == pytest.approx(row.travel, rel=2e-3)


@pytest.mark.parametrize("u0", [0.0, -0.05])
def test_auto_brake_from_rest_or_backing_goes_straight_to_the_hold(u0):
    # issue 23: a board whose state is unknown sends zeros; SPACE then started the brake
    # phase at u <= 0 and the stop's interpolation found no last step (AttributeError)
    from sim.model.sixdof import Simulator

    sim = Simulator()
    state = np.zeros(N_STATE)
    state[sixdof.IU] = u0
    sim.reset(state)
    pilot = Autopilot()
    pilot.engage("auto_brake", sim.state, 0.0, stop_at_m=0.0)
    for _ in range(300):
        command = pilot.update(sim.time, sim.state)
        sim.step(command)
    report = pilot.brake
    assert pilot._brake_phase == "hold" and pilot.station
    assert report.start_time_s == 0.0 and report.stop_time_s == 0.0
    assert report.stop_xy == (0.0, 0.0)  # stopped where it was: no brake wave was sent
    assert report.start_speed_m_s == u0 and not report.too_close
    # then it holds the commanded point (here: where SPACE was pressed)
    assert math.hypot(sim.state[sixdof.IX], sim.state[sixdof.IY]) < 0.05


def test_auto_brake_never_raises_on_odd_states():
    pilot = Autopilot()
    for u in (0.0, -1.0, 1e-12, float("nan")):
        state = np.zeros(N_STATE)
        state[sixdof.IU] = u
        pilot.engage("auto_brake", state, 0.0)
        pilot._auto_brake(0.0, state)  # the brake logic alone, on any state
        state = np.zeros(N_STATE)
        pilot.engage("auto_brake", state, 0.0)
        for k in range(3):
            pilot.update(0.01 * k, state)


def test_the_output_is_slew_limited_from_the_control_table():
    # issue 23: heading-step's θmax jumped 57° between two control steps; each fin's N, θmax
    # and θc now move at most the [control] table's rate × the control period
    from sim.runs.assist import assisted_scenario, run_assisted

    gains = ControlGains().replace(fin_freq_slew_hz_s=4.0)
    result = run_assisted(assisted_scenario("heading-step", duration_s=15.0), gains=gains)
    c = result.commands[2:]  # row 0: the segment's placeholder; row 1: the first, sent as is
    period = gains.control_period_s
    for right, left, rate in ((sixdof.C_NR, sixdof.C_NL, gains.fin_freq_slew_hz_s),
                              (sixdof.C_AMP_R, sixdof.C_AMP_L,
                               math.radians(gains.fin_amplitude_slew_deg_s)),
                              (sixdof.C_CEN_R, sixdof.C_CEN_L,
                               math.radians(gains.fin_center_slew_deg_s))):
        steps = np.abs(np.diff(c[:, [right, left]], axis=0))
        assert steps.max() <= rate * period * (1 + 1e-6)
    # the wave keeps to the servo rate less what the slews may add
    peak = 2 * math.pi * np.abs(c[:, [sixdof.C_NR, sixdof.C_NL]]) * np.degrees(
        c[:, [sixdof.C_AMP_R, sixdof.C_AMP_L]])
    assert peak.max() <= 600.0 - gains.fin_amplitude_slew_deg_s - gains.fin_center_slew_deg_s + 1e-6
    turned = math.degrees(wrap_angle(result.states[-1, sixdof.IPSI]))
    assert turned == pytest.approx(90.0, abs=1.0)
