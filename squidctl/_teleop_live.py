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
import threading
import time
import tty
from collections import deque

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
             joystick_path: str | None = None) -> dict:
    from rich.console import Console
    from rich.live import Live

    from sim.controls import KEYS_HELP
    from sim.realtime import OperatorSession, Pacer, Recorder

    from ._teleop_view import render
    from .teleop_cmd import _controls, _summary, _vehicle

    joystick = None
    if joystick_path:
        from ._joystick import Joystick

        joystick = Joystick(joystick_path)
    vehicle = _vehicle(rate, target, baud, params_file, chart)
    warm_up(vehicle)
    recorder = Recorder(record) if record else None
    session = OperatorSession(vehicle, _controls(vehicle), recorder)
    pacer = Pacer(rate)
    stop = threading.Event()
    pending: deque[tuple[str, str, float]] = deque()  # ("key", key, 1) or ("axis", name, x)
    lock = threading.Lock()
    track = np.zeros((1 << 16, 2))
    track_len = [0]

    def physics() -> None:
        pacer.start()
        decimate = max(1, int(rate // 10))  # the track keeps 10 points a second
        while not stop.is_set() and not session.controls.quit:
            pacer.wait()
            with lock:
                while pending:
                    kind, name, value = pending.popleft()
                    if kind == "key":
                        session.press(name, vehicle.time)
                    else:
                        session.controls.axis(name, value)
                state = session.step()
                if pacer.ticks % decimate == 0:
                    n = track_len[0] % len(track)
                    track[n] = state[0], state[1]
                    track_len[0] += 1

    def on_signal(signum, frame):  # SIGTERM, SIGHUP: the same orderly stop as q
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGHUP)}
    # Rendering holds the GIL for milliseconds at a time; a short switch interval lets the
    # physics thread in within ~0.5 ms instead of CPython's default 5 ms.
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    worker = threading.Thread(target=physics, name="squidctl-physics", daemon=True)
    console = Console()
    started = time.perf_counter()
    try:
        tty.setcbreak(fd)  # keys arrive one by one; ISIG stays on so Ctrl-C is SIGINT
        worker.start()
        with Live(console=console, screen=True, auto_refresh=False, transient=True) as live:
            next_frame = next_link = 0.0
            link = [""]
            while not stop.is_set() and not session.controls.quit and worker.is_alive():
                sources = [fd] + ([joystick.fileno()] if joystick else [])
                ready, _, _ = select.select(sources, [], [], 0.01)
                if fd in ready:
                    data = os.read(fd, 64).decode(errors="ignore")
                    with lock:
                        pending.extend(("key", k, 1.0) for k in decode_keys(data))
                if joystick is not None and joystick.fileno() in ready:
                    with lock:
                        pending.extend(joystick.read())
                now = time.perf_counter()
                if now >= next_frame:
                    next_frame = now + 0.05
                    if now >= next_link:  # link figures once a second: they cost a round trip
                        next_link = now + 1.0
                        link[0] = vehicle.link_text()
                    live.update(_screen(render, session, pacer, track, track_len, lock,
                                        KEYS_HELP, link), refresh=True)
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        worker.join(timeout=2.0)
        with lock:
            # Leave the vehicle safe: disarmed, flat fins (recorded as the last step).
            session.controls.armed = False
            session.step()
        if recorder is not None:
            recorder.close()
        vehicle.safe_stop()
        if joystick is not None:
            joystick.close()
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        for s, handler in previous.items():
            signal.signal(s, handler)
        sys.setswitchinterval(switch_interval)
    return _summary(session, time.perf_counter() - started, pacer, record)


def warm_up(vehicle) -> None:
    """Load the compiled model before the clock starts, so the first paced steps are not late.
    Only the in-process model compiles here; a board (or the emulator's process) does not, and
    a real board must not swim a warm-up stroke."""
    from sim.commands import FinCommand

    if getattr(vehicle, "target", "sim") != "sim":
        return

    vehicle.step(FinCommand.both(1.0))
    vehicle.reset()


def _screen(render, session, pacer, track, track_len, lock, keys_help, link):
    with lock:
        state = session.state.copy()
        cmd = session.command
        controls = session.controls
        n = min(track_len[0], len(track))
        xy = track[:n].copy()
    names = ("X", "Y", "Z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
    snap = dict(zip(names, (float(v) for v in state), strict=True))
    mode = ("BRAKING" if controls.braking else "turn in place" if controls.spin
            else "cruise" if (cmd.right.freq_hz or cmd.left.freq_hz) else "flat fins")
    snap.update(
        time=session.vehicle.time, rtf=pacer.realtime_factor(),
        late_p99_ms=1e3 * pacer.lateness_percentile(99),
        right=f"{cmd.right.freq_hz:+.2f} Hz / {cmd.right.amplitude_deg:.0f}° / {cmd.right.center_deg:+.0f}°",
        left=f"{cmd.left.freq_hz:+.2f} Hz / {cmd.left.amplitude_deg:.0f}° / {cmd.left.center_deg:+.0f}°",
        caudal_deg=cmd.caudal_deg, bg_m=cmd.bg_m or 0.0, armed=controls.armed, mode=mode,
        link=link[0],
    )
    if n == 0:
        xy = np.array([[state[0], state[1]]])
    return render(snap, xy[:, 0], xy[:, 1], keys_help)
