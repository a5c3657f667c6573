"""The Chapter 3 braking tests against Tables 3.1 and 3.2.

Tolerances: the issue asks 1% on the distances of Table 3.1 and on the stopping times of
Table 3.2, which this model reproduces (largest deviations measured: 0.15% and 0.26%).  The
other two columns are not consistent with the same model (docs/design.md): Table 3.1's times are
~8.3% longer than its distances imply, and Table 3.2's heading changes scatter (−0.2% to +24%)
while its times agree to 0.3%; those are asserted as the deviations we measure, not tuned.
"""

import math

import pytest

from sim.core.errors import InputError, NoEquilibriumError
from sim.model.charts import load_chart
from sim.model.params import load_preset
from sim.runs.braking import (
    THESIS_BRAKE_FREQS,
    THESIS_TABLE,
    brake_test,
    parse_frequency_list,
    parse_strategies,
)


@pytest.fixture(scope="module")
def translational():
    return brake_test("translational", load_preset(), load_chart("ch4"),
                      strategies=("reverse", "coast", "min-time"))


@pytest.fixture(scope="module")
def rotational():
    return brake_test("rotational", load_preset(), load_chart("ch4"),
                      strategies=("reverse", "min-time"))


def _rows(report, strategy):
    return {r.brake_freq_hz: r for r in report.rows if r.strategy == strategy}


def test_translational_distances_match_table_3_1(translational):
    rows = _rows(translational, "reverse")
    assert sorted(rows) == list(THESIS_BRAKE_FREQS)
    for f, (thesis_time, thesis_cm) in THESIS_TABLE["translational"].items():
        distance_cm = 100 * rows[f].travel
        assert distance_cm == pytest.approx(thesis_cm, rel=0.01), f
        # The thesis's times are ~8-9% longer than its own distances imply (docs/design.md).
        assert -0.10 < rows[f].stop_time_s / thesis_time - 1 < -0.07, f


def test_rotational_times_match_table_3_2(rotational):
    rows = _rows(rotational, "reverse")
    for f, (thesis_time, thesis_deg) in THESIS_TABLE["rotational"].items():
        assert rows[f].stop_time_s == pytest.approx(thesis_time, rel=0.01), f
        heading = math.degrees(rows[f].travel)
        assert heading == pytest.approx(thesis_deg, rel=0.25), f  # scattered column, see above


def test_steady_state_before_braking(translational, rotational):
    # Cx u² = 2 ρ fL⁴ N² Kx(u/(N fL)) at 1 Hz, 45°: u = 0.22998 m/s; the turn in place 26.32°/s.
    assert translational.steady_speed_m_s == pytest.approx(0.22998, abs=1e-5)
    assert rotational.steady_yaw_rate_deg_s == pytest.approx(26.321, abs=1e-3)


def test_brake_ends_at_rest_with_flat_fins(translational):
    for row in _rows(translational, "reverse").values():
        h = row.history
        stop = int((h.time <= h.time[0] + row.stop_time_s + 1e-12).sum()) - 1
        assert h.velocity[stop] == 0.0
        assert (h.velocity[stop:] == 0.0).all() and (h.freq_right[stop:] == 0.0).all()
        assert (h.velocity[:stop] > 0).all() and (h.freq_right[:stop] < 0).all()


def test_higher_brake_frequency_stops_sooner_and_shorter(translational):
    rows = _rows(translational, "reverse")
    times = [rows[f].stop_time_s for f in THESIS_BRAKE_FREQS]
    distances = [rows[f].travel for f in THESIS_BRAKE_FREQS]
    assert times == sorted(times, reverse=True) and distances == sorted(distances, reverse=True)


def test_coast_decays_like_quadratic_drag(translational):
    (coast,) = [r for r in translational.rows if r.strategy == "coast"]
    # u = u0/(1 + k u0 t), k = Cx/(M + Mx): 1% of u0 after 99/(k u0) s, x = ln(100)/k
    p = load_preset()
    k = p.drag_x_kg_m / p.surge_inertia_kg
    u0 = translational.steady_speed_m_s
    assert coast.stop_time_s == pytest.approx(99 / (k * u0), rel=1e-4)
    assert coast.travel == pytest.approx(math.log(100) / k, rel=1e-4)


def test_min_time_is_never_slower_than_reverse(translational, rotational):
    for report in (translational, rotational):
        best, thesis = _rows(report, "min-time"), _rows(report, "reverse")
        for f in THESIS_BRAKE_FREQS:
            assert best[f].stop_time_s <= thesis[f].stop_time_s * (1 + 1e-6)
            # For the printed chart the optimum is the reversed wave at the limit.
            assert best[f].stop_time_s == pytest.approx(thesis[f].stop_time_s, rel=1e-4)


def test_stop_time_does_not_depend_on_the_step():
    coarse = brake_test("translational", load_preset(), load_chart("ch4"), brake_freqs_hz=[2.0],
                        dt_s=0.02)
    fine = brake_test("translational", load_preset(), load_chart("ch4"), brake_freqs_hz=[2.0],
                      dt_s=0.002)
    assert coarse.rows[0].stop_time_s == pytest.approx(fine.rows[0].stop_time_s, rel=1e-5)
    assert coarse.rows[0].travel == pytest.approx(fine.rows[0].travel, rel=1e-5)


def test_chart_ch3_has_no_equilibrium():
    with pytest.raises(NoEquilibriumError, match="no equilibrium speed"):
        brake_test("translational", load_preset(), load_chart("ch3"))


@pytest.mark.parametrize("text", ["", " , ", "0", "-1", "1,abc", "nan", "inf"])
def test_bad_frequency_lists(text):
    with pytest.raises(InputError):
        parse_frequency_list(text)


def test_strategy_names():
    assert parse_strategies("all") == ["reverse", "coast", "min-time"]
    with pytest.raises(InputError, match="unknown braking strategy"):
        parse_strategies("parachute")
