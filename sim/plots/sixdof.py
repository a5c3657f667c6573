"""Figures of a 6-DOF run in the thesis's views (matplotlib, Agg backend).

One sheet: the track in the XY, YZ and ZX planes (Figs. 4.5, 4.14), the 3-D track (Fig. 4.13),
X, Y, Z and the heading against time (Figs. 4.6, 4.15), the pitch and roll angles (Fig. 4.8)
and the fin thrusts (Fig. 4.3).  Input is the column dict of ``sim.runs.scenario.run_columns`` or
``read_csv``, so a saved run redraws exactly as it was drawn live.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.core.resultfile import save_figure

_MIN_SPAN_M = 0.1  # m: position axes never zoom in further (round-off must not fill a panel)


def _limits(values: np.ndarray) -> tuple[float, float]:
    low, high = float(np.min(values)), float(np.max(values))
    if high - low < _MIN_SPAN_M:
        middle = 0.5 * (low + high)
        return middle - _MIN_SPAN_M / 2, middle + _MIN_SPAN_M / 2
    return low, high


def plot_run(columns: dict[str, np.ndarray], path: str | Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = columns["time_s"]
    x, y, z = columns["X_m"], columns["Y_m"], columns["Z_m"]
    fig = plt.figure(figsize=(15, 13))
    fig.suptitle(title or "6-DOF run", fontsize=13)

    def plane(position, a, b, label_a, label_b, caption):
        ax = fig.add_subplot(3, 3, position)
        ax.plot(a, b, lw=1.2)
        ax.plot(a[:1], b[:1], "go", ms=5, label="start")
        ax.plot(a[-1:], b[-1:], "rs", ms=5, label="end")
        ax.set_xlabel(label_a)
        ax.set_ylabel(label_b)
        (a0, a1), (b0, b1) = _limits(a), _limits(b)
        ax.update_datalim([(a0, b0), (a1, b1)])  # a minimum span, still with equal aspect
        ax.autoscale_view()
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.set_title(caption, fontsize=10)
        return ax

    plane(1, x, y, "X [m]", "Y [m] (port +)", "track, XY plane (Figs. 4.5, 4.14a)").legend(
        fontsize=8)
    plane(2, y, z, "Y [m]", "Z [m] (up +)", "YZ plane (Fig. 4.14b)")
    plane(3, x, z, "X [m]", "Z [m] (up +)", "ZX plane (Fig. 4.14c)")

    ax3d = fig.add_subplot(3, 3, 4, projection="3d")
    ax3d.plot(x, y, z, lw=1.2)
    ax3d.set_xlim(*_limits(x))
    ax3d.set_ylim(*_limits(y))
    ax3d.set_zlim(*_limits(z))
    ax3d.set_xlabel("X [m]")
    ax3d.set_ylabel("Y [m]")
    ax3d.set_zlabel("Z [m]")
    ax3d.set_title("3-D track (Fig. 4.13)", fontsize=10)

    ax = fig.add_subplot(3, 3, 5)
    for name, label in (("X_m", "X"), ("Y_m", "Y"), ("Z_m", "Z")):
        ax.plot(t, columns[name], label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[m]")
    ax.set_title("X, Y, Z against time (Fig. 4.15)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)

    ax = fig.add_subplot(3, 3, 6)
    ax.plot(t, columns["psi_deg"])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("heading ψ [deg] (left +)")
    ax.set_title("heading (Figs. 4.6, 4.15)", fontsize=10)
    ax.grid(True, alpha=0.3)

    ax = fig.add_subplot(3, 3, 7)
    ax.plot(t, columns["theta_deg"], label="pitch θ (nose down +)")
    ax.plot(t, columns["phi_deg"], label="roll φ (port up +)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[deg]")
    ax.set_title("tilt (Fig. 4.8)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)

    ax = fig.add_subplot(3, 3, 8)
    ax.plot(t, columns["u_m_s"], label="u")
    ax.plot(t, columns["v_m_s"], label="v")
    ax.plot(t, columns["w_m_s"], label="w")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[m/s]")
    ax.set_title("body velocities", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)

    ax = fig.add_subplot(3, 3, 9)
    if "right_fx_n" in columns:
        for name, label in (("right_fx_n", "f_xp right"), ("left_fx_n", "f_xp left"),
                            ("right_fy_n", "f_yp right"), ("left_fy_n", "f_yp left")):
            ax.plot(t, columns[name], label=label)
        ax.legend(fontsize=8)
    else:  # a teleop log or a board's run: the fin forces are not measured, so not drawn
        ax.text(0.5, 0.5, "no fin forces in this log\n(only a model run computes them)",
                ha="center", va="center", transform=ax.transAxes, fontsize=9, color="0.4")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[N]")
    ax.set_title("fin forces (Fig. 4.3)", fontsize=10)
    ax.grid(True, alpha=0.3)

    fig.tight_layout()
    try:
        path = save_figure(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return path
