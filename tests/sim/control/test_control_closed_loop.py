"""The assisted-control loops on the 6-DOF model: the issue's figures on the nominal model and
on perturbed ones (drag, lift, added mass × U(0.7, 1.3)) with the gains designed on the
nominal model — a controller that only works on the model it was tuned on is not tested.
The full five-seed table is ``benchmarks/assist_metrics.py`` (docs/assist.md)."""

from __future__ import annotations

import math

import pytest

from sim.control.autopilot import Autopilot
from sim.model.charts import load_chart
from sim.model.params import load_preset
from sim.runs.assist import assisted_scenario, perturbed_params, run_assisted

NOMINAL = load_preset()
CHART = load_chart("ch4")


def _run(name, seed=None, **kw):
    params = NOMINAL if seed is None else perturbed_params(NOMINAL, seed)[0]
    scenario = assisted_scenario(name, **kw)
    pilot = Autopilot(NOMINAL, CHART)  # designed on the nominal model, always
    return run_assisted(scenario, params=params, chart=CHART, autopilot=pilot).assist[-1]


def test_perturbed_parameters_change_what_they_should():
    params, factors = perturbed_params(NOMINAL, 3)
    assert set(factors) >= {"drag_x_kg_m", "added_mass_z_kg", "lift_zuw_kg_m"}
    assert all(0.7 <= f <= 1.3 for f in factors.values())
    assert params.drag_x_kg_m == pytest.approx(NOMINAL.drag_x_kg_m * factors["drag_x_kg_m"])
    assert params.mass_kg == NOMINAL.mass_kg  # the rigid body is not a hydrodynamic guess
    assert perturbed_params(NOMINAL, 3)[1] == factors  # seeded


@pytest.mark.parametrize("seed, factor", [(None, 1.0), (4, 2.0)])
def test_heading_step_of_90_degrees_at_0_2_m_s(seed, factor):
    heading = _run("heading-step", seed)["heading_deg"]
    assert heading["overshoot_pct"] <= 5.0 * factor
    assert heading["settling_time_s"] is not None and heading["settling_time_s"] <= 15.0 * factor
    assert abs(heading["steady_error"]) < 0.5


@pytest.mark.slow  # a long physics run (over 2 s on one core)
@pytest.mark.parametrize("seed, factor", [(None, 1.0), (1, 2.0)])
def test_depth_step_of_1_m(seed, factor):
    depth = _run("depth-step", seed, duration_s=90.0)["depth_m"]
    assert depth["overshoot_pct"] <= 5.0 * factor
    assert abs(depth["steady_error"]) <= 0.01 * factor


@pytest.mark.slow  # a long physics run (over 2 s on one core)
def test_depth_held_in_a_current():
    c = 0.05 / math.sqrt(2)
    depth = _run("depth-step", 2, duration_s=150.0, current=(c, c, 0.0), depth_m=0.0)["depth_m"]
    assert depth["held_for_s"] >= 119.9
    assert depth["held_max_error"] <= 0.04  # twice ±2 cm: a perturbed model


@pytest.mark.parametrize("seed, factor", [(None, 1.0), (5, 2.0)])
def test_station_keeping_in_a_0_05_m_s_current(seed, factor):
    position = _run("station-keep", seed, duration_s=90.0)["position"]
    assert position["max_drift_m"] <= 0.10 * factor
    assert position["max_heading_error_deg"] <= 3.0 * factor


def test_station_keeping_with_the_current_30_degrees_off_the_bow():
    current = (-0.05 * math.cos(math.radians(30)), -0.05 * math.sin(math.radians(30)), 0.0)
    position = _run("station-keep", 3, duration_s=90.0, current=current)["position"]
    assert position["max_drift_m"] <= 0.20
    assert position["max_heading_error_deg"] <= 6.0


@pytest.mark.parametrize("seed, factor", [(None, 1.0), (2, 2.0)])
def test_auto_brake_stops_at_the_point_in_the_min_time_strategys_time(seed, factor):
    brake = _run("auto-brake", seed, duration_s=12.0)["brake"]
    assert brake["start_speed_m_s"] == pytest.approx(0.23, abs=0.003)
    assert brake["stop_error_m"] <= 0.02 * factor
    # the time the min-time strategy predicts (1-DOF model of the nominal vehicle)
    tolerance = 0.01 if seed is None else 0.15
    assert brake["brake_duration_s"] == pytest.approx(brake["predicted_time_s"], rel=tolerance)


def test_auto_brake_at_the_current_point_says_it_cannot_stop_there():
    brake = _run("auto-brake", duration_s=20.0, stop_at_m=0.0)["brake"]
    assert brake["target_closer_than_stopping_distance"]
    assert brake["stop_distance_m"] == pytest.approx(brake["predicted_distance_m"], rel=0.02)


@pytest.mark.slow  # a long physics run: 260 s of model time
def test_a_4_m_square_of_waypoints_at_0_2_m_s():
    result = _run("waypoints", duration_s=260.0)["waypoints"]
    assert result["reached_all"]
    assert result["cross_track_rms_m"] <= 0.10


@pytest.mark.parametrize("seed", [None, 4])
def test_a_side_current_is_held_only_by_turning_into_it(seed):
    side = (0.0, -0.05, 0.0)
    held = _run("station-keep", seed, duration_s=80.0, current=side, weathervane=True)
    assert held["position"]["max_drift_m"] <= 0.02
    # the heading ends up facing the water (it comes from −y: ψ = +90°)
    assert held["setpoints"]["weathervane"] is True
    if seed is None:
        lost = _run("station-keep", seed, duration_s=80.0, current=side)
        assert lost["position"]["max_drift_m"] > 1.0  # no sway at rest (sim/control/allocation.py)
