"""The identification figure: logged and replayed tracks, base against fitted model.

One row per log (fit logs, then hold-outs): the XY track, and X, Y, Z and the heading ψ
against time, each with the log (dots), the base model's replay and the fitted model's
replay (``sim.ident.identify.replay_error``: 60 s pieces from their best initial states); the
fitted model's heading with its log's estimated offset added (the compass's reading), which
the fit log's title gives.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.core.resultfile import save_figure


def plot_fit(result, path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = [("fit", e) for e in result.fit_errors] + [("hold-out", e)
                                                       for e in result.holdout_errors]
    fig, axes = plt.subplots(len(items), 5, figsize=(22, 3.8 * len(items)), squeeze=False)
    for row, (kind, e) in enumerate(items):
        t = e.time_s
        for track, label, style in ((e.logged, "log", dict(s=2, c="k")),
                                    (e.base_track, f"base ({e.base_position_rms_m:.3g} m RMS)",
                                     dict(lw=1.0, color="tab:red")),
                                    (e.fitted_track,
                                     f"fitted ({e.fitted_position_rms_m:.3g} m RMS)",
                                     dict(lw=1.0, color="tab:blue"))):
            if label == "log":
                axes[row, 0].scatter(track[:, 0], track[:, 1], label=label, **style)
            else:
                axes[row, 0].plot(track[:, 0], track[:, 1], label=label, **style)
            for col, (index, name, scale) in enumerate(((0, "X [m]", 1.0), (1, "Y [m]", 1.0),
                                                        (2, "Z [m] (up)", 1.0),
                                                        (5, "ψ [deg]", 180 / np.pi)), start=1):
                if label == "log":
                    axes[row, col].scatter(t, track[:, index] * scale, **style)
                else:
                    axes[row, col].plot(t, track[:, index] * scale, **style)
                axes[row, col].set_xlabel("t [s]")
                axes[row, col].set_ylabel(name)
        title = f"{kind}: {Path(e.log).name}"
        if kind == "fit" and getattr(result, "heading_offsets", None) is not None:
            # the fitted ψ is drawn as the log's compass reads it: model ψ + this offset
            title += f" (heading offset {np.degrees(result.heading_offsets[row]):+.2f}°)"
        axes[row, 0].set_title(title)
        axes[row, 0].set_xlabel("X [m]")
        axes[row, 0].set_ylabel("Y [m]")
        axes[row, 0].set_aspect("equal", adjustable="datalim")
        # below the track, not over it
        axes[row, 0].legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.18),
                            ncol=1, frameon=False)
    estimated = ", ".join(result.keys)
    fig.suptitle(f"sim identify: logged and replayed tracks, base against fitted model "
                 f"(estimated: {estimated})", fontsize=11)
    fig.tight_layout()
    try:
        return save_figure(fig, path, dpi=90)
    finally:
        plt.close(fig)
