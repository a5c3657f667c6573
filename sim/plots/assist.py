"""Response plots of a closed-loop run (``sim.runs.assist``; matplotlib, Agg backend).

One sheet: the XY track with the waypoints, brake point or station; heading, depth and surge
speed against time with their set-points (the autopilot's targets, dashed); the fin
frequencies and amplitudes the allocator chose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.core.resultfile import save_figure
from sim.model import sixdof


def plot_assisted(result, path: str | Path, title: str | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.time_s
    s = result.states
    refs = getattr(result, "references", None)
    if refs is None:
        refs = np.full((len(t), 3), np.nan)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    ax = axes[0, 0]
    ax.plot(s[:, sixdof.IX], s[:, sixdof.IY], lw=1.2, label="track")
    for item in getattr(result, "assist", []) or []:
        points = item["setpoints"].get("waypoints")
        if points:
            xy = np.array([[0.0, 0.0]] + [p[:2] for p in points])
            ax.plot(xy[:, 0], xy[:, 1], "k--", lw=0.8, label="waypoints")
        if "brake" in item and item["brake"]["target_xy_m"]:
            ax.plot(*item["brake"]["target_xy_m"], "rx", ms=10, label="brake target")
        if "position" in item:
            ax.plot(*item["position"]["target_xy_m"], "k+", ms=10, label="hold point")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    # a station held to millimetres gives long tick labels: few ticks, no offset, tilted
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
    ax.yaxis.set_major_locator(MaxNLocator(nbins=5))
    ax.ticklabel_format(useOffset=False)
    ax.tick_params(axis="x", labelrotation=30)
    # below the axes: inside, the legend sat on the waypoints' square
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=2)
    ax.set_title("track (XY)")
    panels = [
        (axes[0, 1], np.degrees(np.unwrap(s[:, sixdof.IPSI])),
         np.degrees(np.unwrap(np.nan_to_num(refs[:, 0], nan=0.0))), "heading ψ [deg]"),
        (axes[0, 2], -s[:, sixdof.IZ], refs[:, 1], "depth [m]"),
        (axes[1, 0], s[:, sixdof.IU], refs[:, 2], "surge u [m/s]"),
    ]
    for axis, value, target, label in panels:
        axis.plot(t, value, lw=1.2, label="vehicle")
        if np.any(np.isfinite(refs[:, 0])):
            axis.plot(t, target, "k--", lw=0.8, label="set-point")
        axis.set_xlabel("time [s]")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    axis = axes[1, 1]
    axis.plot(t, result.commands[:, sixdof.C_NR], lw=1, label="N right")
    axis.plot(t, result.commands[:, sixdof.C_NL], lw=1, label="N left")
    axis.set_ylabel("fin frequency [Hz]")
    axis.set_xlabel("time [s]")
    axis.legend(fontsize=8)
    axis.grid(alpha=0.3)
    axis = axes[1, 2]
    for index, label in ((sixdof.C_AMP_R, "θmax right"), (sixdof.C_AMP_L, "θmax left"),
                         (sixdof.C_CEN_R, "θc right"), (sixdof.C_CEN_L, "θc left"),
                         (sixdof.C_CAUDAL, "caudal")):
        axis.plot(t, np.degrees(result.commands[:, index]), lw=1, label=label)
    axis.set_ylabel("angle [deg]")
    axis.set_xlabel("time [s]")
    axis.legend(fontsize=8)
    axis.grid(alpha=0.3)
    fig.suptitle(title or f"{result.scenario.name}: {result.scenario.description}", fontsize=10)
    fig.tight_layout()

    try:
        path = save_figure(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return path
