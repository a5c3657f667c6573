"""Scenario files with closed-loop segments (mode = ...), a current, and the built-ins."""

from __future__ import annotations

import math

import pytest

from sim.core.errors import InputError
from sim.runs.runner import MANEUVERS, builtin_scenario, run_scenario
from sim.runs.scenario import load_scenario


def _write(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_a_file_with_modes_and_a_current_runs_closed_loop(tmp_path):
    path = _write(tmp_path, """
name = "hold"
current = [0.0, 0.02, 0.0]
[initial]
u = 0.2
[[segment]]
duration = 20.0
mode = "heading_hold"
heading_deg = 30.0
speed_m_s = 0.2
[[segment]]
duration = 5.0
freq_hz = 0.0
""")
    scenario = load_scenario(path)
    assert scenario.current.velocity_m_s == (0.0, 0.02, 0.0)
    assert scenario.segments[0].control.mode == "heading_hold"
    assert scenario.segments[1].control is None
    result = run_scenario(scenario)
    summary = result.summary()
    assert summary["current"]["velocity_m_s"] == [0.0, 0.02, 0.0]
    (metrics,) = summary["assist"]
    assert metrics["mode"] == "heading_hold"
    assert metrics["heading_deg"]["target"] == pytest.approx(30.0)
    assert abs(metrics["heading_deg"]["steady_error"]) < 1.0
    assert result.time_s[-1] == pytest.approx(25.0)
    # the open-loop segment after it holds the flat fins it names
    assert result.commands[-1][0] == 0.0 and result.commands[-1][3] == 0.0


def test_open_loop_with_a_constant_current_uses_the_compiled_integrator(tmp_path):
    still = run_scenario(load_scenario(_write(tmp_path, "[[segment]]\nduration = 30.0\n"
                                                         "freq_hz = 1.0\n")))
    path = tmp_path / "c.toml"
    path.write_text("current = [-0.05, 0.0, 0.0]\n[[segment]]\nduration = 30.0\nfreq_hz = 1.0\n")
    head = run_scenario(load_scenario(path))
    assert head.states[-1][0] < still.states[-1][0] - 1.0  # a head current: less ground covered
    assert "assist" not in head.summary()


def test_a_varying_current_is_stepped_and_until_still_stops(tmp_path):
    path = _write(tmp_path, """
current = { velocity = [0.02, 0.0, 0.0], variation = 0.01, seed = 4 }
[[segment]]
duration = 20.0
freq_hz = 1.0
[[segment]]
until = "u <= 0"
max_duration = 10.0
freq_hz = -1.0
""")
    result = run_scenario(load_scenario(path))
    assert result.segment_times[1]["stopped_by_condition"]
    assert abs(result.states[-1][6]) < 1e-9  # the located stop: u = 0


@pytest.mark.parametrize("text, match", [
    ('[[segment]]\nduration = 1.0\nheading_deg = 10.0\n', "needs a mode"),
    ('[[segment]]\nduration = 1.0\nmode = "hover"\n', "unknown mode"),
    ('[[segment]]\nmax_duration = 1.0\nuntil = "u <= 0"\nmode = "depth_hold"\n', "duration"),
    ('[[segment]]\nduration = 1.0\nmode = "depth_hold"\nfreq_hz = 1.0\n', "autopilot sets"),
    ('[[segment]]\nduration = 1.0\nmode = "waypoints"\n', "needs waypoints"),
    ('[[segment]]\nduration = 1.0\nmode = "waypoints"\nwaypoints = [[1.0]]\n', "waypoints\\[1\\]"),
    ('[[segment]]\nduration = 1.0\nmode = "auto_brake"\nstop_at_m = -1.0\n', "stop_at_m"),
    ('[[segment]]\nduration = 1.0\nmode = "depth_hold"\ndepth_m = "deep"\n', "depth_m"),
    ('current = [0.1]\n[[segment]]\nduration = 1.0\n', "current"),
])
def test_bad_closed_loop_segments_name_the_key(tmp_path, text, match):
    with pytest.raises(InputError, match=match):
        load_scenario(_write(tmp_path, text))


def test_the_closed_loop_built_ins_are_listed_and_refuse_fin_settings():
    for name in ("heading-step", "depth-step", "station-keep", "auto-brake", "waypoints"):
        assert name in MANEUVERS
        scenario = builtin_scenario(name, duration_s=3.0)
        assert scenario.segments[0].control is not None
        assert scenario.segments[0].duration_s == 3.0
    with pytest.raises(InputError, match="--right-freq"):
        builtin_scenario("heading-step", right_hz=1.0)
    station = builtin_scenario("station-keep")
    assert station.current.velocity_m_s == (-0.05, 0.0, 0.0)
    assert math.isclose(builtin_scenario("auto-brake").initial_state[6], 0.23)


def test_closed_loop_scenarios_are_refused_on_a_target():
    from sim.runs.runner import run_scenario_on_vehicle

    with pytest.raises(InputError, match="closed-loop"):
        run_scenario_on_vehicle(builtin_scenario("station-keep"), vehicle=None)
