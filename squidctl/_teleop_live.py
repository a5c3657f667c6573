"""The live terminal front end of ``squidctl teleop``.

Physics runs in its own thread at a fixed rate locked to the wall clock (``sim.realtime.
Pacer``); the screen is redrawn at about 20 Hz from the main thread, which also reads keys,
so a slow terminal never slows the physics.  Ctrl-C, q, SIGTERM and SIGHUP all end the run
the same way: the vehicle is told to stop (flat fins, disarmed), the recorder is flushed, and
the terminal is put back as it was.
"""

from __future__ import annotations

import os
import select
import signal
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


def run_live(rate: float, target: str, baud: int, params_file, chart, record,
             joystick_path: str | None = None, current: str | None = None) -> dict:
    from rich.console import Console
    from rich.live import Live

    from sim.controls import KEYS_HELP
    from sim.realtime import Pacer, PhysicsLoop, session_summary

    from ._teleop_view import render
    from .teleop_cmd import open_session

    joystick = None
    if joystick_path:
        from ._joystick import Joystick

        joystick = Joystick(joystick_path)
    vehicle, session = open_session(rate, target, baud, params_file, chart, record,
                                    current=current)
    warm_up(vehicle)
    pacer = Pacer(rate)
    loop = PhysicsLoop(session, pacer)
    stopped_by: list[str] = []

    def on_signal(signum, frame):  # SIGTERM, SIGHUP: the same orderly stop as q
        stopped_by.append(signal.Signals(signum).name)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGHUP)}
    # Rendering holds the GIL for milliseconds at a time; a short switch interval lets the
    # physics thread in within ~0.5 ms instead of CPython's default 5 ms.
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    console = Console()
    finished = False
    started = time.perf_counter()
    try:
        tty.setcbreak(fd)  # keys arrive one by one; ISIG stays on so Ctrl-C is SIGINT
        loop.start()
        with Live(console=console, screen=True, auto_refresh=False, transient=True) as live:
            next_frame = 0.0
            while not stopped_by and loop.running:
                sources = [fd] + ([joystick.fileno()] if joystick else [])
                ready, _, _ = select.select(sources, [], [], 0.01)
                if fd in ready:
                    for key in decode_keys(os.read(fd, 64).decode(errors="ignore")):
                        loop.key(key)
                if joystick is not None and joystick.fileno() in ready:
                    for kind, name, value in joystick.read():
                        loop.key(name) if kind == "key" else loop.axis(name, value)
                now = time.perf_counter()
                if now >= next_frame:
                    next_frame = now + 0.05
                    # the link's state costs no round trip: read it every frame, so a
                    # silent board shows as LINK LOST within a frame of the 0.5 s mark
                    live.update(_screen(render, loop, pacer, vehicle, KEYS_HELP), refresh=True)
        finished = True
    except KeyboardInterrupt:
        stopped_by.append("SIGINT")
        finished = True
    finally:
        loop.stop()
        loop.final_step()  # disarmed, flat fins, recorded as the last step
        if session.recorder is not None:
            session.recorder.close() if finished else session.recorder.abort()
        problem = vehicle.safe_stop()
        if joystick is not None:
            joystick.close()
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        for s, handler in previous.items():
            signal.signal(s, handler)
        sys.setswitchinterval(switch_interval)
    return session_summary(session, time.perf_counter() - started, pacer, record,
                           stopped_by[0] if stopped_by else None, problem)


def warm_up(vehicle) -> None:
    """Load the compiled model before the clock starts, so the first paced steps are not late.
    Only the in-process model compiles here; a board (or the emulator's process) does not, and
    a real board must not swim a warm-up stroke."""
    from sim.commands import FinCommand

    if getattr(vehicle, "target", "sim") != "sim":
        return

    vehicle.step(FinCommand.both(1.0))
    vehicle.reset()


def _screen(render, loop, pacer, vehicle, keys_help):
    from sim.realtime import _STATE_KEYS

    state, cmd, controls, xy = loop.snapshot()
    link = vehicle.link_state()
    snap = dict(zip(_STATE_KEYS, (float(v) for v in state), strict=True))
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
    )
    if len(xy) == 0:
        xy = np.array([[state[0], state[1]]])
    return render(snap, xy[:, 0], xy[:, 1], keys_help)
