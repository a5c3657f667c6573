"""Fin charts at known advance coefficients (Eqs. 3.10-3.13, 4.22-4.25)."""

import numpy as np
import pytest

from sim.core.errors import InputError
from sim.model.charts import CHARTS, LEFT, RIGHT, chart_from_mapping, load_chart

RHO, FL = 1000.0, 0.87


@pytest.mark.parametrize(
    "name,j,theta,expected",
    [
        ("ch4", 0.0, 30.0, 0.5 * 0.005),
        ("ch4", 1.0, 30.0, 0.5 * (0.0132 - 0.015 + 0.005)),
        ("ch4", -1.0, 30.0, 0.5 * (0.0132 + 0.015 + 0.005)),  # braking quadrant
        ("ch4", 0.0, 45.0, 0.5 * 0.005 * 2.25),  # (45/30)² = 2.25
        ("ch3", 1.0, 30.0, 0.0312 - 0.015 + 0.005),
        ("ch3", -0.5, 45.0, (0.0312 * 0.25 + 0.0075 + 0.005) * 2.25),
    ],
)
def test_kx_at_known_j(name, j, theta, expected):
    assert CHARTS[name].kx_coefficient(j, theta) == pytest.approx(expected, rel=1e-12)


def test_thrust_follows_wave_direction_and_lateral_force_does_not():
    chart = CHARTS["ch4"]
    u = 0.2
    fx_fwd, fy_fwd = chart.fin_forces(u, 1.0, 45.0, RIGHT, RHO, FL)
    fx_rev, fy_rev = chart.fin_forces(u, -1.0, 45.0, RIGHT, RHO, FL)
    j_fwd, j_rev = u / FL, -u / FL
    assert fx_fwd == pytest.approx(RHO * FL**4 * chart.kx_coefficient(j_fwd, 45.0))
    assert fx_rev == pytest.approx(-RHO * FL**4 * chart.kx_coefficient(j_rev, 45.0))
    assert fx_fwd > 0 > fx_rev
    # Lateral force: N² (Eq. 4.25), right fin pushes towards +y (inward) at small J
    assert fy_fwd == pytest.approx(RHO * FL**4 * 2.67 * np.polyval(
        (-0.0009365, -0.0003031, 0.0008275), j_fwd) * 2.25)
    assert fy_fwd > 0
    _, fy_left = chart.fin_forces(u, 1.0, 45.0, LEFT, RHO, FL)
    assert fy_left == pytest.approx(-fy_fwd)


def test_zero_frequency_gives_no_force():
    fx, fy = CHARTS["ch4"].fin_forces(np.array([0.0, 0.3]), np.array([0.0, 0.0]), 45.0, RIGHT, RHO, FL)
    assert np.all(fx == 0.0) and np.all(fy == 0.0)
    assert CHARTS["ch4"].thrust(0.3, 0.0, 45.0, RHO, FL) == 0.0


def test_scalar_thrust_equals_vector_path():
    chart = CHARTS["ch4"]
    for u, n in [(0.23, 1.0), (0.23, -2.0), (-0.1, 0.5), (0.0, 1.5)]:
        assert chart.thrust(u, n, 40.0, RHO, FL) == pytest.approx(
            float(chart.fin_forces(u, n, 40.0, RIGHT, RHO, FL)[0]), rel=1e-13)


def test_chart_file_round_trip(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(CHARTS["ch4"].to_toml())
    assert load_chart(path) == CHARTS["ch4"]


def test_bad_chart_inputs(tmp_path):
    with pytest.raises(InputError, match="unknown chart"):
        load_chart("ch9")
    with pytest.raises(InputError, match="unknown chart key"):
        chart_from_mapping({"chart": {"name": "x", "kx": [1.0], "bogus": 1}}, "f.toml")
    with pytest.raises(InputError, match="kx"):
        chart_from_mapping({"chart": {"name": "x", "kx": ["a"]}}, "f.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[chart\n")
    with pytest.raises(InputError, match="malformed"):
        load_chart(bad)
