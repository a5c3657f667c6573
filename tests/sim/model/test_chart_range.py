"""A fitted chart knows the J range of its data and says once when it is used outside it;
chart fit says what it assumed for missing columns and keeps Eq. 4.24's Ky instead of zero."""

import warnings

import numpy as np
import pytest

from sim.ident.chartfit import fit_chart, read_chart_data
from sim.model import charts
from sim.model.charts import CHARTS, ChartRangeWarning, load_chart
from sim.model.params import load_preset
from sim.runs.braking import brake_test


@pytest.fixture
def cfd_like_chart(tmp_path):
    """A chart fitted on J 0.19–0.38 only (a CFD sweep's range), as chart fit writes it."""
    data = tmp_path / "points.csv"
    j = np.linspace(0.19, 0.38, 5)
    kx = 0.5 * (0.0132 * j**2 - 0.015 * j + 0.005)
    data.write_text("J,Kx\n" + "".join(f"{a},{b}\n" for a, b in zip(j, kx, strict=True)))
    fit = fit_chart(read_chart_data(data), degree=2, name="cfd-range-test")
    out = tmp_path / "chart.toml"
    out.write_text(fit.toml())
    charts._WARNED.discard("cfd-range-test")
    return fit, out


def test_chart_fit_records_its_range_and_assumptions(cfd_like_chart):
    fit, out = cfd_like_chart
    chart = load_chart(out)
    assert (chart.j_min, chart.j_max) == pytest.approx((0.19, 0.38))
    assert any("theta_deg" in a for a in fit.assumptions)
    assert any("Ky" in a and "Eq. 4.24" in a for a in fit.assumptions)
    assert chart.ky == CHARTS["ch4"].ky and chart.ky_scale == CHARTS["ch4"].ky_scale  # not zero
    assert "J 0.19..0.38" in chart.source


def test_braking_outside_the_fitted_range_warns_once(cfd_like_chart):
    _, out = cfd_like_chart
    chart = load_chart(out)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        brake_test("translational", load_preset(), chart, brake_freqs_hz=[1.0])
        brake_test("translational", load_preset(), chart, brake_freqs_hz=[2.0])
    ours = [w for w in caught if issubclass(w.category, ChartRangeWarning)]
    assert len(ours) == 1
    assert "outside the J 0.19..0.38" in str(ours[0].message)  # braking runs at J < 0


def test_the_printed_charts_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error", ChartRangeWarning)
        brake_test("translational", load_preset(), CHARTS["ch4"], brake_freqs_hz=[1.0])
