"""Scenario files: timed segments, stop conditions, errors naming the file and the key, logs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.core.errors import InputError
from sim.model.sixdof import IU, IX
from sim.runs.runner import builtin_scenario, maneuver_names, run_scenario
from sim.runs.scenario import CSV_COLUMNS, fit_circle, load_scenario, read_csv

BRAKE = """
name = "brake"
dt = 0.01
[[segment]]
start = 0.0
duration = 30.0
freq_hz = 1.0
amplitude_deg = 45.0
label = "run-up"
[[segment]]
until = "u <= 0"
max_duration = 20.0
freq_hz = -1.0
[[segment]]
duration = 5.0
freq_hz = 0.0
"""


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_brake_scenario_runs_its_segments_in_order(tmp_path):
    scenario = load_scenario(write(tmp_path, BRAKE))
    assert [s.command.right.freq_hz for s in scenario.segments] == [1.0, -1.0, 0.0]
    assert scenario.segments[2].command.right.amplitude_deg == 45.0  # inherited
    result = run_scenario(scenario)
    run_up, brake, flat = result.segment_times
    assert run_up["end_s"] == pytest.approx(30.0)
    assert brake["stopped_by_condition"] is True
    stop = brake["end_s"]
    assert 30.5 < stop < 33.0  # a 1 Hz brake from 0.23 m/s stops within a few seconds
    at_stop = np.searchsorted(result.time_s, stop)
    assert result.time_s[at_stop] == pytest.approx(stop, abs=1e-12)
    assert abs(result.states[at_stop, IU]) < 1e-12  # the stop is located inside the step
    assert np.all(result.states[at_stop:, IU] <= 1e-12)  # flat fins: it stays stopped
    assert flat["end_s"] == pytest.approx(stop + 5.0)
    assert np.all(np.diff(result.time_s) > 0)


def test_builtin_brake_matches_the_file(tmp_path):
    from_file = run_scenario(load_scenario(write(tmp_path, BRAKE)))
    builtin = run_scenario(builtin_scenario("brake"))
    assert builtin.segment_times[1]["end_s"] == pytest.approx(from_file.segment_times[1]["end_s"],
                                                              abs=1e-12)


@pytest.mark.parametrize("text, key", [
    ("dt = 0.0\n[[segment]]\nduration = 1.0", "dt"),
    ("dt = -0.01\n[[segment]]\nduration = 1.0", "dt"),
    ("dt = nan\n[[segment]]\nduration = 1.0", "dt"),
    ("speed = 1\n[[segment]]\nduration = 1.0", "speed"),
    ("[[segment]]\nduration = 1.0\nfrequency = 1.0", "frequency"),
    ("[[segment]]\nduration = -2.0", "segment[1].duration"),
    ("[[segment]]\nduration = 1.0\nfreq_hz = nan", "segment[1].freq_hz"),
    ("[[segment]]\nduration = 1.0\nright = { freq_hz = inf }", "segment[1].right.freq_hz"),
    ("[[segment]]\nduration = 1.0\nright = { pitch = 1 }", "pitch"),
    ("[[segment]]\nstart = 0.0\nduration = 5.0\n[[segment]]\nstart = 3.0\nduration = 1.0",
     "segment[2].start"),
    ("[[segment]]\nstart = 5.0\nduration = 5.0\n", "segment[1].start"),
    ("[[segment]]\nduration = 5.0\n[[segment]]\nstart = 7.0\nduration = 1.0", "segment[2].start"),
    ("[[segment]]\nuntil = 'u <= 0'\nmax_duration = 5.0\n[[segment]]\nstart = 7.0\nduration = 1.0",
     "segment[2].start"),
    ("[[segment]]\nuntil = 'speed < 0'\nmax_duration = 5.0", "segment[1].until"),
    ("[[segment]]\nuntil = 'u <= 0'", "segment[1].max_duration"),
    ("[[segment]]\nend = 0.0", "segment[1].end"),
    ("[[segment]]\nfreq_hz = 1.0", "segment[1].duration"),
    ("name = 'x'", "segment"),
    ("[initial]\nu = nan\n[[segment]]\nduration = 1.0", "initial.u"),
    ("log_every = 0\n[[segment]]\nduration = 1.0", "log_every"),
])
def test_bad_scenario_files_name_the_file_and_the_key(tmp_path, text, key):
    path = write(tmp_path, text, "bad.toml")
    with pytest.raises(InputError) as info:
        load_scenario(path)
    message = str(info.value)
    assert str(path) in message and key in message
    assert "\n" not in message


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(InputError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(InputError, match="malformed TOML"):
        load_scenario(write(tmp_path, "dt = = 1"))


def test_end_and_start_and_initial_state(tmp_path):
    text = """
dt = 0.02
log_every = 5
[initial]
u = 0.1
psi = 90.0
[[segment]]
start = 0.0
end = 2.5
freq_hz = 0.0
[[segment]]
start = 2.5
duration = 0.55
"""
    result = run_scenario(load_scenario(write(tmp_path, text)))
    assert result.time_s[0] == 0.0 and result.states[0, IU] == pytest.approx(0.1)
    assert result.time_s[-1] == pytest.approx(3.05)  # a partial last step keeps the time exact
    assert result.segment_times[0]["end_s"] == pytest.approx(2.5)
    # heading 90°: a coasting vehicle moves along +Y, not X
    assert abs(result.states[-1, IX]) < 1e-12 and result.states[-1, 1] > 0.1
    assert np.all(np.diff(result.time_s) > 0)


def test_csv_round_trip(tmp_path):
    result = run_scenario(builtin_scenario("circle", duration_s=5.0))
    path = tmp_path / "run.csv"
    result.write_csv(path)
    columns = read_csv(path)
    assert tuple(columns) == CSV_COLUMNS
    assert len(columns["time_s"]) == len(result.time_s)
    np.testing.assert_allclose(columns["psi_deg"], np.degrees(result.states[:, 5]), rtol=1e-8)
    np.testing.assert_allclose(columns["right_fx_n"], result.forces[:, 0], rtol=1e-8)
    assert set(columns["right_freq_hz"]) == {1.0} and set(columns["left_freq_hz"]) == {0.5}
    with pytest.raises(InputError, match="not a squidctl run CSV"):
        (tmp_path / "other.csv").write_text("a,b\n1,2\n")
        read_csv(tmp_path / "other.csv")


def test_summary_fields():
    summary = run_scenario(builtin_scenario("vertical", duration_s=20.0)).summary()
    for key in ("final_state", "steady_speed_m_s", "turning_diameter_m", "depth_rate_m_s",
                "wall_time_s"):
        assert key in summary
    assert summary["turning_diameter_m"] is None  # it does not turn
    assert summary["depth_rate_m_s"] < 0
    assert summary["final_state"]["Z_m"] < 0


def test_every_builtin_runs_and_overrides_apply():
    for name in maneuver_names():
        scenario = builtin_scenario(name, duration_s=2.0, dt=0.02)
        assert scenario.segments[0].duration_s == 2.0 and scenario.dt == 0.02
    scenario = builtin_scenario("circle", right_hz=2.0, left_hz=1.0, amplitude_deg=30.0,
                                center_deg=5.0, caudal_deg=10.0, bg_m=0.001)
    command = scenario.segments[0].command
    assert (command.right.freq_hz, command.left.freq_hz, command.right.amplitude_deg,
            command.left.center_deg, command.caudal_deg, command.bg_m) == (2.0, 1.0, 30.0, 5.0,
                                                                           10.0, 0.001)
    with pytest.raises(InputError, match="unknown maneuver"):
        builtin_scenario("loop")
    with pytest.raises(InputError, match="dt"):
        builtin_scenario("circle", dt=0.0)


def test_fit_circle_recovers_a_known_circle():
    angle = np.linspace(0, 2 * math.pi, 50)
    x0, y0, radius = fit_circle(3.0 + 0.67 * np.cos(angle), -1.0 + 0.67 * np.sin(angle))
    assert (x0, y0, radius) == pytest.approx((3.0, -1.0, 0.67))
