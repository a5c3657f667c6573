"""The thesis's maneuvers in the 6-DOF model: figures of §4.4, symmetry, and the reduction
to the 1-DOF braking model of Chapter 3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.core.commands import FinCommand
from sim.model.charts import load_chart
from sim.model.params import load_preset
from sim.model.sixdof import (
    IP,
    IPHI,
    IPSI,
    IQ,
    IR,
    ITHETA,
    IU,
    IV,
    IW,
    IX,
    IY,
    IZ,
    N_STATE,
)
from sim.runs.runner import builtin_scenario, run_scenario
from sim.runs.scenario import Scenario, Segment, Until

PARAMS = load_preset()


def test_circle_of_section_4_4_1_has_the_thesis_diameter():
    """1 Hz right / 0.5 Hz left, 45°, θc 0: the thesis's 1.34 m circle (Fig. 4.5), ± 3 %."""
    summary = run_scenario(builtin_scenario("circle")).summary()
    assert summary["turning_diameter_m"] == pytest.approx(1.34, rel=0.03)
    assert summary["final_state"]["r_deg_s"] > 0  # the faster right fin turns it to port


def test_turning_in_place_keeps_the_centre_of_gravity_put():
    result = run_scenario(builtin_scenario("turn-in-place", duration_s=60.0))
    drift = np.hypot(result.states[:, IX], result.states[:, IY]).max()
    assert drift < 0.01
    assert abs(result.states[-1, IPSI]) > 4 * math.pi  # it really turned (several times)


def _mirror(states: np.ndarray) -> np.ndarray:
    """The image of a track in the xz-plane: y, roll, yaw, v, p and r change sign."""
    mirrored = states.copy()
    mirrored[:, [IY, IPHI, IPSI, IV, IP, IR]] *= -1
    return mirrored


def test_swapping_the_fins_mirrors_the_track():
    params = PARAMS.replace(lift_yuv_kg_m=10.0, lift_zuw_kg_m=20.0)  # every term in play
    command = FinCommand.differential(1.0, 0.4, 45.0, center_deg=15.0, caudal_deg=10.0)
    runs = []
    for cmd in (command, command.mirrored()):
        scenario = Scenario("mirror", (Segment(cmd, 40.0),), dt=0.01)
        runs.append(run_scenario(scenario, params=params).states)
    assert np.max(np.abs(runs[0] - _mirror(runs[1]))) < 1e-9
    assert np.abs(runs[0][:, IY]).max() > 0.5  # the track is not trivially symmetric


def test_centre_of_oscillation_up_descends_and_down_climbs_equally():
    """Fig. 4.7: θc +30° (both fins, 1 Hz) descends, −30° climbs by the same amount."""
    depths, pitch = {}, {}
    for center in (30.0, -30.0):
        result = run_scenario(builtin_scenario("vertical", center_deg=center, duration_s=60.0))
        depths[center] = result.states[-1, IZ]
        pitch[center] = result.states[-1, ITHETA]
    assert depths[30.0] < -0.5  # z is up: descending by more than half a metre in 60 s
    assert depths[-30.0] == pytest.approx(-depths[30.0], rel=1e-12)
    assert pitch[-30.0] == pytest.approx(-pitch[30.0], rel=1e-12)
    assert pitch[30.0] != 0.0


def test_shipped_c_zuw_keeps_both_vertical_statements_of_the_thesis():
    """The calibrated C_zuw: the caudal fin at +30° climbs in straight running (§4.4.2) and
    θc +30° on the side fins descends (Fig. 4.7), with equal margins."""
    from sim.runs.calibrate import TARGETS, calibrate

    chart = load_chart("ch4")
    climb, _ = TARGETS["caudal_climb_rate_m_s"].metric(PARAMS, chart, 0.01)
    descent, _ = TARGETS["vertical_depth_rate_m_s"].metric(PARAMS, chart, 0.01)
    assert climb > 0.005 and descent < -0.005
    assert climb == pytest.approx(-descent, rel=0.01)
    refit = calibrate(PARAMS, chart, ["lift_zuw_kg_m"], {"vertical_balance_m_s": 0.0})
    assert refit.coefficients["lift_zuw_kg_m"] == pytest.approx(PARAMS.lift_zuw_kg_m, rel=1e-3)
    assert PARAMS.coefficient("lift_zuw_kg_m").source.startswith("calibrated:")


def test_shipped_c_yuv_is_the_circle_fit():
    from sim.runs.calibrate import calibrate

    refit = calibrate(PARAMS, load_chart("ch4"), ["lift_yuv_kg_m"], {"circle_diameter_m": 1.34})
    assert refit.coefficients["lift_yuv_kg_m"] == pytest.approx(PARAMS.lift_yuv_kg_m, abs=1e-6)
    assert refit.achieved["circle_diameter_m"] == pytest.approx(1.34, rel=0.03)
    assert PARAMS.coefficient("lift_yuv_kg_m").source.startswith("calibrated:")


def test_side_fin_spiral_circles_while_descending():
    """§4.4.4: 1 Hz / 0.5 Hz, 45°, θc +15° on both fins: a descending spiral (Figs. 4.13-4.15)."""
    result = run_scenario(builtin_scenario("spiral"))
    summary = result.summary()
    assert summary["turning_diameter_m"] is not None
    assert 1.0 < summary["turning_diameter_m"] < 2.5  # a circle of about a body length
    assert summary["depth_rate_m_s"] < -0.005  # steadily descending
    assert np.all(np.diff(result.states[-2000:, IZ]) < 0)
    # the faster right fin presses its side down harder: starboard down, port up (φ > 0),
    # the sign derived from where the fins' vertical forces act (not Eq. 4.16's)
    assert result.states[-1, IPHI] > 0


@pytest.mark.parametrize("motion", ["translational", "rotational"])
def test_reduces_to_the_one_dof_braking_model(motion):
    """From the 1-DOF steady state, braking in the 6-DOF model (v = w = p = q stay 0) gives the
    stopping times and travel of sim.runs.braking (Chapter 3) to 0.1 %."""
    from sim.runs.braking import brake_test

    chart = load_chart("ch4")
    freqs = (0.5, 1.0, 2.0)
    report = brake_test(motion, PARAMS, chart, start_freq_hz=1.0, amplitude_deg=45.0,
                        brake_freqs_hz=freqs, strategies=("reverse",))
    assert len(report.rows) == len(freqs)
    for row in report.rows:
        initial = [0.0] * N_STATE
        if motion == "translational":
            initial[IU] = report.steady_speed_m_s
            brake = FinCommand.both(-row.brake_freq_hz)
            until = Until("u", "<=", 0.0)
        else:
            initial[IR] = math.radians(report.steady_yaw_rate_deg_s)
            brake = FinCommand.differential(-row.brake_freq_hz, row.brake_freq_hz)
            until = Until("r", "<=", 0.0)
        scenario = Scenario("reduction", (Segment(brake, 60.0, until),), dt=0.01,
                            initial_state=tuple(initial))
        result = run_scenario(scenario, params=PARAMS, chart=chart)
        assert result.segment_times[0]["stopped_by_condition"]
        stop_time = result.segment_times[0]["end_s"]
        travel = result.states[-1, IX] if motion == "translational" else result.states[-1, IPSI]
        assert stop_time == pytest.approx(row.stop_time_s, rel=1e-3)
        assert travel == pytest.approx(row.travel, rel=1e-3)
        held = result.states[:, [IV, IW, IP, IQ]]
        assert not held.any()  # the reduction holds exactly: nothing excites these


def test_caudal_fin_cannot_lift_the_vehicle_in_a_tight_circle():
    """§4.4.3: with 2 Hz right / 1 Hz left and the caudal fin at 30° "the model couldn't go up
    in spite of attempting to go up" (the thesis's simulation predicted it too), while the same
    caudal angle climbs in straight running (§4.4.2)."""
    straight = run_scenario(builtin_scenario("straight", caudal_deg=30.0, duration_s=120.0))
    tight = run_scenario(builtin_scenario("circle", right_hz=2.0, left_hz=1.0, caudal_deg=30.0,
                                          duration_s=120.0))
    assert straight.summary()["depth_rate_m_s"] > 0
    summary = tight.summary()
    assert summary["turning_diameter_m"] < 3.0
    assert summary["depth_rate_m_s"] < 0  # it does not climb
