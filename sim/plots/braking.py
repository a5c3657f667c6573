"""Figures of the braking tests: the thesis's Figs. 3.8-3.9 (translation) and 3.12-3.13 (rotation).

matplotlib runs headless (Agg); the caller gives a file name.
"""

from __future__ import annotations

import math
from pathlib import Path

from sim.core.resultfile import save_figure
from sim.model.onedof import TRANSLATIONAL
from sim.runs.braking import BrakeReport


def _label(row) -> str:
    if row.brake_freq_hz is None:
        return f"{row.strategy} (N = 0)"
    return f"{row.strategy} {row.brake_freq_hz:g} Hz"


def plot_braking(report: BrakeReport, path: str | Path) -> Path:
    """Position/heading and velocity against time for every brake case and for coasting.

    Panel (a) is the whole run from rest, (b) the enlarged view near the stopping point as in
    Fig. 3.8b/3.12b, (c) the velocity or yaw rate (Fig. 3.9/3.13)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    translational = report.motion == TRANSLATIONAL
    pos_scale = 1.0 if translational else math.degrees(1.0)
    vel_scale = 1.0 if translational else math.degrees(1.0)
    pos_label = "x [m]" if translational else "heading ψ [deg]"
    vel_label = "u [m/s]" if translational else "r [deg/s]"
    run = report.run_up
    t_brake = float(run.time[-1])
    # The run-up holds thousands of samples; every 10th is plenty for a line.
    thin = slice(None, None, max(1, len(run.time) // 2000))

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax_all, ax_zoom, ax_vel = axes
    for ax in (ax_all, ax_vel):
        ax.plot(run.time[thin], (run.position if ax is ax_all else run.velocity)[thin] *
                (pos_scale if ax is ax_all else vel_scale), color="0.3", lw=1.2,
                label=f"{report.start_freq_hz:g} Hz run-up")
    longest_stop = 0.0
    freqs = sorted({row.brake_freq_hz for row in report.rows if row.brake_freq_hz is not None})
    colours = plt.get_cmap("viridis")
    line_style = {"reverse": "-", "min-time": ":"}
    for row in report.rows:
        h = row.history
        if row.brake_freq_hz is None:  # coasting: black, as the thesis draws no-thrust
            style = dict(lw=1.6, ls="--", color="black")
        else:
            shade = freqs.index(row.brake_freq_hz) / max(len(freqs) - 1, 1)
            style = dict(lw=2.2 if row.strategy == "min-time" else 1.6,
                         ls=line_style.get(row.strategy, "-."), color=colours(0.9 * shade))
        for ax in (ax_all, ax_zoom):
            ax.plot(h.time, h.position * pos_scale, label=_label(row), **style)
        ax_vel.plot(h.time, h.velocity * vel_scale, label=_label(row), **style)
        if row.strategy != "coast":
            longest_stop = max(longest_stop, row.stop_time_s)
    window = max(longest_stop * 1.4, 1.0)
    # Like Fig. 3.8a: the run-up and a while after the brake, not the whole slow coast.
    data_end = max([float(run.time[-1])] + [float(r.history.time[-1]) for r in report.rows])
    ax_all.set_xlim(0.0, min(t_brake + max(4 * window, 10.0), data_end))  # not past the data
    ax_all.relim(visible_only=True)
    x0 = float(run.position[-1]) * pos_scale
    ax_zoom.set_xlim(t_brake - 0.2 * window, t_brake + window)
    reach = max((row.travel * pos_scale for row in report.rows if row.strategy != "coast"),
                default=0.1 * pos_scale)
    ax_zoom.set_ylim(x0 - 0.3 * reach, x0 + 1.4 * reach)
    ax_vel.set_xlim(t_brake - 0.2 * window, t_brake + window)
    for ax, title, ylabel in ((ax_all, "(a) from rest", pos_label),
                              (ax_zoom, "(b) near the stopping point", pos_label),
                              (ax_vel, "(c) velocity" if translational else "(c) yaw rate",
                               vel_label)):
        ax.set_title(title)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.axvline(t_brake, color="0.6", lw=0.8, ls=":")
    ax_zoom.legend(fontsize=8, loc="lower right")
    what = "translational" if translational else "rotational"
    fig.suptitle(f"Braking, {what}: start {report.start_freq_hz:g} Hz, θmax "
                 f"{report.amplitude_deg:g}°, chart {report.chart.name} ({report.chart.source})",
                 fontsize=10)
    fig.tight_layout()
    try:
        path = save_figure(fig, path, dpi=110)
    finally:
        plt.close(fig)
    return path
