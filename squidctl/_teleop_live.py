"""The live terminal front end of ``squidctl teleop``: the keyboard as an input device and the
screen.

Physics runs in its own thread at a fixed rate locked to the wall clock (``sim.operator.realtime.
PhysicsLoop``, run by ``protocols.ground.operator.TeleopRun``), and polls the input devices at each
step, this terminal's keyboard among them; the screen is redrawn at about 20 Hz from the main
thread, so a slow terminal never slows the physics.  Ctrl-C, q, SIGTERM and SIGHUP all end
the run the same way: the vehicle is told to stop (flat fins, disarmed), the recorder is
flushed, and the terminal is put back as it was.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import time
import tty

import numpy as np

_ESCAPES = {"\x1b[A": "up", "\x1b[B": "down", "\x1b[C": "right", "\x1b[D": "left"}


def decode_keys(data: str) -> list[str]:
    """Split terminal input into key names (arrow escape sequences included)."""
    keys: list[str] = []
    i = 0
    while i < len(data):
        if data[i] == "\x1b" and data[i:i + 3] in _ESCAPES:
            keys.append(_ESCAPES[data[i:i + 3]])
            i += 3
            continue
        ch = data[i]
        keys.append("space" if ch == " " else ch)
        i += 1
    return keys


class TerminalKeyboard:
    """The terminal's keys as an input device (``sim.operator.realtime.InputDevice``): the terminal is
    put in cbreak mode on opening (keys arrive one by one; ISIG stays on so Ctrl-C is SIGINT)
    and given back as it was by :meth:`close`."""

    realtime = True

    def __init__(self, fd: int):
        self.fd = fd
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)

    def poll(self, now_s: float, sink) -> None:
        ready, _, _ = select.select([self.fd], [], [], 0.0)
        if ready:
            for key in decode_keys(os.read(self.fd, 64).decode(errors="ignore")):
                sink.key(key)

    def close(self) -> None:
        termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)


def run_live(run) -> dict:
    """The screen over ``run`` (a ``protocols.ground.operator.TeleopRun`` whose devices include a
    :class:`TerminalKeyboard`) until the loop ends (q, or a signal's ``run.request_stop``)."""
    from rich.console import Console
    from rich.live import Live

    from sim.operator.controls import KEYS_HELP

    from ._teleop_view import render

    # Rendering holds the GIL for milliseconds at a time; a short switch interval lets the
    # physics thread in within ~0.5 ms instead of CPython's default 5 ms.
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    console = Console()

    def screen(loop) -> None:
        with Live(console=console, screen=True, auto_refresh=False, transient=True) as live:
            while loop.running:
                # the link's state costs no round trip: read it every frame, so a silent
                # board shows as LINK LOST within a frame of the 0.5 s mark
                live.update(_screen(render, loop, run.pacer, run.vehicle, KEYS_HELP),
                            refresh=True)
                time.sleep(0.05)

    try:
        return run.run(front=screen)
    finally:
        sys.setswitchinterval(switch_interval)


def _screen(render, loop, pacer, vehicle, keys_help):
    from sim.core.states import IX, IY, STATE_NAMES

    state, cmd, controls, xy = loop.snapshot()
    link = vehicle.link_state()
    snap = dict(zip(STATE_NAMES, (float(v) for v in state), strict=True))
    mode = ("BRAKING" if controls.braking else "turn in place" if controls.spin
            else "cruise" if (cmd.right.freq_hz or cmd.left.freq_hz) else "flat fins")
    session = loop.session
    if session.assist_mode is not None:
        mode = "AUTO-BRAKE" if session.assist_mode == "auto_brake" else "ASSIST"
    snap.update(
        time=vehicle.time, rtf=pacer.realtime_factor(),
        late_p99_ms=1e3 * pacer.lateness_percentile(99),
        right=f"{cmd.right.freq_hz:+.2f} Hz / {cmd.right.amplitude_deg:.0f}° / {cmd.right.center_deg:+.0f}°",
        left=f"{cmd.left.freq_hz:+.2f} Hz / {cmd.left.amplitude_deg:.0f}° / {cmd.left.center_deg:+.0f}°",
        caudal_deg=cmd.caudal_deg, bg_m=cmd.bg_m or 0.0, armed=controls.armed, mode=mode,
        link=link.text(), link_lost=link.lost, events=list(session.events[-1:]),
        assist=session.assist_text(),
        failsafe=session.failsafe_banner(),  # sim.operator.failsafe's active ones (None: none)
    )
    est = session.estimate  # what is known of each value: measured, estimated (σ), unknown
    snap["quality"] = {n: q.name.lower() for n, q in zip(STATE_NAMES, est.quality, strict=True)}
    snap["sigma"] = dict(zip(STATE_NAMES, (float(v) for v in est.sigma), strict=True))
    if len(xy) == 0:
        xy = np.array([[state[IX], state[IY]]])
    return render(snap, xy[:, 0], xy[:, 1], keys_help)
