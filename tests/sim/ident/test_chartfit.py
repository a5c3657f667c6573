"""Chart fitting: recovers the thesis's charts, Eq. 2.22 scaling, files sim/brake read back."""

from __future__ import annotations

import numpy as np
import pytest

from sim.core.errors import InputError
from sim.ident.chartfit import fit_chart, read_chart_data
from sim.model.charts import CHARTS, RIGHT, load_chart


def write_points(path, chart, thetas=(30.0, 45.0), ratios=None, noise=0.0, seed=0, ky=True):
    rng = np.random.default_rng(seed)
    header = "J,Kx" + (",Ky" if ky else "") + ",theta_deg" + (",aspect_ratio" if ratios else "")
    lines = ["# synthetic points", header + ",source"]
    for theta in thetas:
        for ratio in ratios or (None,):
            factor = 1.0 if ratio is None else (ratio / ratios[0]) ** 3
            for j in np.linspace(-1.2, 1.2, 13):  # both quadrants: braking and thrusting
                kx = float(chart.kx_coefficient(j, theta)) * factor
                kx *= 1.0 + noise * rng.normal()
                cells = [repr(float(j)), repr(kx)]
                if ky:
                    cells.append(repr(float(chart.ky_coefficient(j, theta, RIGHT)) * factor))
                cells.append(repr(theta))
                if ratio is not None:
                    cells.append(repr(ratio))
                cells.append("synthetic ch4")
                lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_fit_recovers_equation_4_22_exactly(tmp_path):
    ch4 = load_chart("ch4")
    data = read_chart_data(write_points(tmp_path / "d.csv", ch4))
    result = fit_chart(data)
    effective = 0.5 * np.array([0.0132, -0.015, 0.005])  # Eq. 4.22 with its factor 0.5
    np.testing.assert_allclose(result.chart.kx, effective, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(result.chart.ky, 2.67 * np.array([-0.0009365, -0.0003031, 0.0008275]),
                               rtol=1e-9)
    assert result.kx.r2 == pytest.approx(1.0, abs=1e-12)
    assert np.max(np.abs(result.kx.residuals)) < 1e-15
    assert "synthetic ch4" in result.chart.source


def test_theta_and_aspect_ratio_scaling_of_equation_2_22(tmp_path):
    """Kx ∝ Θ² (45°/30°: 2.25) and ∝ AR³ (the thesis's 2.37 for an aspect-ratio ratio of 4/3)."""
    ch4 = load_chart("ch4")
    data = read_chart_data(write_points(tmp_path / "d.csv", ch4, ratios=(0.1, 0.1 * 4 / 3)))
    chart = fit_chart(data).chart
    assert chart.aspect_ratio_ref == 0.1
    j = 0.3
    base = chart.kx_coefficient(j, 30.0, 0.1)
    assert chart.kx_coefficient(j, 45.0, 0.1) / base == pytest.approx(2.25)
    assert chart.kx_coefficient(j, 30.0, 0.1 * 4 / 3) / base == pytest.approx(2.370, abs=1e-3)
    assert base == pytest.approx(float(ch4.kx_coefficient(j, 30.0)), rel=1e-9)


def test_noisy_data_gives_r2_below_one_and_close_coefficients(tmp_path):
    ch4 = load_chart("ch4")
    data = read_chart_data(write_points(tmp_path / "d.csv", ch4, noise=0.02, seed=4, ky=False))
    result = fit_chart(data)
    assert 0.95 < result.kx.r2 < 1.0
    assert result.ky is None and result.chart.ky == CHARTS["ch4"].ky  # Eq. 4.24 kept, said so
    assert any("no Ky column" in a for a in result.assumptions)
    np.testing.assert_allclose(result.chart.kx, 0.5 * np.array([0.0132, -0.015, 0.005]),
                               rtol=0.15, atol=2e-4)


def test_written_chart_is_read_by_load_chart_and_runs_the_simulator(tmp_path):
    from sim.runs.runner import builtin_scenario, run_scenario

    ch4 = load_chart("ch4")
    result = fit_chart(read_chart_data(write_points(tmp_path / "d.csv", ch4)), name="mine")
    path = tmp_path / "mine.toml"
    path.write_text(result.toml())
    loaded = load_chart(str(path))
    assert loaded.name == "mine" and loaded.kx == result.chart.kx
    j = np.linspace(-1, 1, 7)
    np.testing.assert_allclose(loaded.kx_coefficient(j, 45.0), ch4.kx_coefficient(j, 45.0),
                               rtol=1e-9)
    with_file = run_scenario(builtin_scenario("straight", duration_s=20.0), chart=loaded)
    with_preset = run_scenario(builtin_scenario("straight", duration_s=20.0), chart=ch4)
    assert with_file.states[-1, 6] == pytest.approx(with_preset.states[-1, 6], rel=1e-9)


@pytest.mark.parametrize("text, message", [
    ("Kx\n0.1\n", "missing column 'J'"),
    ("J,Kx,colour\n0,0.1,red\n", "unknown column 'colour'"),
    ("J,Kx\n0,abc\n", "row 2, column Kx"),
    ("J,Kx\n0,nan\n", "row 2, column Kx"),
    ("J,Kx,theta_deg\n0,0.1,95\n", "theta_deg"),
    ("J,Kx\n", "no data rows"),
])
def test_bad_data_files(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        read_chart_data(path)
    assert str(path) in str(info.value)


def test_too_few_points_for_the_degree(tmp_path):
    path = tmp_path / "few.csv"
    path.write_text("J,Kx\n0,0.1\n0.5,0.05\n")
    with pytest.raises(InputError, match="degree-2"):
        fit_chart(read_chart_data(path))
