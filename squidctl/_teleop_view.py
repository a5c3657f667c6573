"""The teleop screen: a braille top-view track, a depth gauge and the telemetry (rich).

Only rendering lives here; the controls, pacing and recording are ``sim.operator.controls`` and
``sim.operator.realtime``.
"""

from __future__ import annotations

import math

import numpy as np

# Braille cells are 2 dots wide and 4 high; bit of each dot in the U+2800 block.
_DOT_BITS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))


def braille_track(xs: np.ndarray, ys: np.ndarray, width: int, height: int,
                  marker: tuple[float, float] | None = None) -> tuple[list[str], float]:
    """Rows of braille characters drawing the points (x right, y up), auto-scaled with
    equal axes; returns the rows and the metres per character column."""
    cells = np.zeros((height, width), dtype=np.int32)
    if len(xs) == 0:
        return ["\u2800" * width] * height, 0.0
    x_lo, x_hi = float(np.min(xs)), float(np.max(xs))
    y_lo, y_hi = float(np.min(ys)), float(np.max(ys))
    span = max(x_hi - x_lo, (y_hi - y_lo) * width * 2 / (height * 4) * 0.5, 0.5)
    # equal scale: dots are ~ square when a character is twice as high as wide
    scale = (width * 2 - 1) / span
    y_span_dots = (y_hi - y_lo) * scale
    if y_span_dots > height * 4 - 1:
        scale = (height * 4 - 1) / max(y_hi - y_lo, 1e-9)
    cx = (x_lo + x_hi) / 2
    cy = (y_lo + y_hi) / 2
    dx = np.clip(np.round((xs - cx) * scale + width - 0.5).astype(int), 0, width * 2 - 1)
    dy = np.clip(np.round((cy - ys) * scale + height * 2 - 0.5).astype(int), 0, height * 4 - 1)
    for col, row in zip(dx, dy, strict=True):
        cells[row // 4, col // 2] |= _DOT_BITS[row % 4][col % 2]
    rows = ["".join(chr(0x2800 + v) for v in line) for line in cells]
    if marker is not None:
        mx = int(np.clip(round((marker[0] - cx) * scale + width - 0.5), 0, width * 2 - 1)) // 2
        my = int(np.clip(round((cy - marker[1]) * scale + height * 2 - 0.5), 0, height * 4 - 1)) // 4
        rows[my] = rows[my][:mx] + "●" + rows[my][mx + 1:]
    return rows, 2.0 / scale


def depth_gauge(depth_m: float, height: int, full_scale_m: float) -> list[str]:
    """A vertical bar: 0 m at the top, ``full_scale_m`` at the bottom."""
    level = min(max(depth_m / full_scale_m, 0.0), 1.0) if full_scale_m > 0 else 0.0
    filled = int(round(level * height))
    return ["█" if i < filled else "│" for i in range(height)]


def render(snapshot: dict, track_x: np.ndarray, track_y: np.ndarray, keys_help) -> object:
    """The whole screen as a rich renderable."""
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text

    rows, metres_per_col = braille_track(track_x, track_y, 56, 16,
                                         marker=(snapshot["X"], snapshot["Y"]))
    track = Panel(Text("\n".join(rows)), title="top view (X →, Y ↑)",
                  subtitle=f"{metres_per_col * 10:.2g} m / 10 cols", width=60)
    depth = -snapshot["Z"]
    if snapshot.get("quality", {}).get("Z") == "unknown":
        depth = 0.0  # the gauge stays empty; the table says unknown
    full = max(1.0, math.ceil(max(depth, 0.0) * 1.25))
    gauge = Panel(Text("\n".join(depth_gauge(depth, 16, full))), title="depth",
                  subtitle=f"{full:g} m", width=9)
    t = Table.grid(padding=(0, 1))
    t.add_column(justify="left", style="bold")
    t.add_column(justify="right")
    rtf = snapshot["rtf"]
    lost = snapshot.get("link_lost", False)
    # behind real time only when this machine is the cause: a silent board stalls the steps
    # too, and then the screen says LINK LOST instead
    rtf_text = f"{rtf:.2f}" + ("  BEHIND REAL TIME" if rtf < 0.99 and not lost else "")
    quality = snapshot.get("quality", {})
    sigma = snapshot.get("sigma", {})

    def shown(text: str, *names: str, unit: str = "", scale: float = 1.0) -> str:
        """A value marked as the estimate knows it: measured (as it is), estimated (±σ), or
        unknown (the word, never a made-up zero)."""
        kinds = [quality.get(n, "measured") for n in names]
        if "unknown" in kinds:
            return "unknown"
        if all(k == "measured" for k in kinds):
            return text
        worst = max(sigma.get(n, 0.0) for n in names) * scale
        return f"{text} ±{worst:.1g}{unit}"

    rows = [
        ("time", f"{snapshot['time']:.1f} s"),
        ("real-time factor", rtf_text),
        ("step lateness p99", f"{snapshot['late_p99_ms']:.2f} ms"),
        ("speed u", shown(f"{snapshot['u']:+.3f} m/s", "u")),
        ("depth", shown(f"{depth:+.3f} m", "Z")),
        ("heading ψ", shown(f"{math.degrees(snapshot['psi']) % 360:6.1f}°", "psi", unit="°",
                            scale=180 / math.pi)),
        ("roll φ / pitch θ", shown(f"{math.degrees(snapshot['phi']):+.1f}° / "
                                   f"{math.degrees(snapshot['theta']):+.1f}°", "phi", "theta",
                                   unit="°", scale=180 / math.pi)),
        ("yaw rate r", shown(f"{math.degrees(snapshot['r']):+.1f}°/s", "r", unit="°/s",
                             scale=180 / math.pi)),
    ]
    if any(q == "estimated" for q in quality.values()):
        rows.insert(3, ("state", "measured; ±σ estimated"))
    for label, value in (
        *rows,
        ("right fin N/θmax/θc", snapshot["right"]),
        ("left fin N/θmax/θc", snapshot["left"]),
        ("caudal", f"{snapshot['caudal_deg']:+.0f}°"),
        ("BG", f"{snapshot['bg_m'] * 1000:.1f} mm"),
        ("mode", snapshot["mode"]),
        ("assist", snapshot.get("assist", "manual")),
    ):
        t.add_row(label, value)
    armed = Text(" ARMED " if snapshot["armed"] else " DISARMED — press m to arm ",
                 style="bold white on red" if snapshot["armed"] else "bold black on yellow")
    banner = snapshot.get("failsafe")  # the active vehicle failsafes (sim.operator.failsafe)
    failsafe = [Text(f" {banner} ", style="bold white on red")] if banner else []
    link = Text(snapshot["link"], style="bold white on red" if lost else "")
    events = [Text(e, style="yellow") for e in snapshot.get("events", [])]
    telemetry = Panel(Group(armed, *failsafe, t, Text("link", style="bold"), link, *events),
                      title="Model-4", width=44)
    top = Table.grid()
    top.add_row(track, gauge, telemetry)
    help_line = Text("  ".join(f"{k} {v}" for k, v in keys_help), style="dim")
    return Group(top, help_line)
