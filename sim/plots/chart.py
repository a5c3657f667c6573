"""The fin-chart figure: Kx–J and Ky–J over both quadrants, with the data a fit was made
from brought to the plotted amplitude by Eq. 2.22 (Figs. 2.18, 3.1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.core.resultfile import save_figure
from sim.ident.chartfit import ChartData, ChartFit, scaling
from sim.model.charts import RIGHT, FinChart


def plot_chart(charts: list[FinChart], path: str | Path, theta_deg: float = 30.0,
               j_range: tuple[float, float] = (-1.5, 1.5), data: ChartData | None = None,
               fitted: ChartFit | None = None) -> Path:
    """Kx–J (and Ky–J) curves over both quadrants, with data points (Figs. 2.18, 3.1)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    j = np.linspace(j_range[0], j_range[1], 301)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for chart in charts:
        fitted_ky = fitted is None or fitted.ky is not None or chart is not fitted.chart
        label = chart.name if fitted is None or chart is not fitted.chart else \
            f"{chart.name}: degree-{fitted.degree} fit, R² {fitted.kx.r2:.4f}"
        axes[0].plot(j, chart.kx_coefficient(j, theta_deg), label=label)
        axes[1].plot(j, chart.ky_coefficient(j, theta_deg, RIGHT),
                     label=chart.name if fitted_ky else f"{chart.name}: Eq. 4.24 (not fitted)")
        if chart.j_min is not None:  # where the chart has data; outside it extrapolates
            for ax in axes:
                ax.axvspan(chart.j_min, chart.j_max, color="C2", alpha=0.08,
                           label=f"{chart.name}: fitted J {chart.j_min:g} to {chart.j_max:g}")
    if data is not None:
        # data points brought to the plotted amplitude (and reference AR) by Eq. 2.22
        ref = fitted.chart if fitted is not None else charts[0]
        scale = scaling(data, ref.theta_ref_deg, ref.theta_exponent, ref.aspect_ratio_ref,
                        ref.aspect_ratio_exponent)
        to_plot = (theta_deg / ref.theta_ref_deg) ** ref.theta_exponent / scale
        brought = f"data at θmax {theta_deg:g}°" + (
            f", AR {ref.aspect_ratio_ref:g}" if ref.aspect_ratio_ref is not None
            and data.aspect_ratio is not None else "") + (
            " (Eq. 2.22)" if data.theta_deg is not None or data.aspect_ratio is not None else "")
        axes[0].plot(data.j, data.kx * to_plot, "ko", ms=4, label=brought)
        if data.ky is not None:
            axes[1].plot(data.j, data.ky * to_plot, "ko", ms=4, label=brought)
    for ax, label in ((axes[0], "Kx"), (axes[1], "Ky (right fin)")):
        ax.axhline(0, color="0.6", lw=0.8)
        ax.axvline(0, color="0.6", lw=0.8)
        ax.set_xlabel("J = u / (N fL)   (J < 0: braking, reversed wave)")
        ax.set_ylabel(label)
        ax.set_title(f"{label}–J at θmax {theta_deg:g}°", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        path = save_figure(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return path
