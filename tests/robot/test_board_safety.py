"""The board side of issue 13: session hygiene on the TCP link, no frame delays the failsafe,
and ``board emulate`` says it is ready only when it answers.  Each test failed before the fix
(a second controller's queued ARM armed the board when the first left; a 200,000-step
SQUID_SIM_STEP kept the fins moving 3 s; the ready line came seconds before the board
answered with an empty numba cache)."""

from __future__ import annotations

import os
import select
import socket
import subprocess
import sys
import threading
import time

import pytest

from protocols.links.board_server import SessionServerLink
from protocols.wire import codec
from protocols.wire import messages as m
from tests.support.boards import served_board

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
WAVE = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0)


class Events:
    def __init__(self):
        self.items: list[tuple[str, float, dict]] = []
        self._lock = threading.Lock()

    def __call__(self, name, t, **info):
        with self._lock:
            self.items.append((name, t, info))

    def names(self):
        with self._lock:
            return [n for n, _, _ in self.items]

    def first(self, name, after=0.0):
        with self._lock:
            return next((t for n, t, _ in self.items if n == name and t > after), None)


def _board(physics=False, **kw):
    events = Events()
    board, link = served_board(physics=physics, on_event=events, **kw)
    return board, link, events


def _frames(*msgs) -> bytes:
    enc = codec.Encoder()
    return b"".join(enc.encode(x) for x in msgs)


def _read_all(sock, seconds) -> bytes:
    out = bytearray()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        ready, _, _ = select.select([sock], [], [], 0.05)
        if ready:
            data = sock.recv(65536)
            if not data:
                break
            out += data
    return bytes(out)


@pytest.mark.parametrize("second_waits", [False, True], ids=["second-departs", "second-waits"])
def test_a_second_controllers_queued_arm_moves_no_fin(second_waits):
    board, link, events = _board()
    try:
        first = socket.create_connection(("127.0.0.1", link.port), timeout=2)
        first.sendall(_frames(m.Heartbeat()))
        time.sleep(0.2)
        assert link.connected
        second = socket.create_connection(("127.0.0.1", link.port), timeout=2)
        # everything a controller needs to arm and wave, queued while the first is served
        second.sendall(_frames(m.Heartbeat(), m.ArmDisarm(True), WAVE, m.Heartbeat(), WAVE))
        if second_waits:
            reply = _read_all(second, 0.5)
        else:
            second.close()  # departs; its frames stay queued in the board's kernel buffer
        time.sleep(0.1)
        first.close()  # the first leaves: the queued frames must not be applied now
        time.sleep(0.5)
        assert "armed" not in events.names()
        assert not board.armed and board.status().fins_flat
        assert board.ray_angles_deg().max() == 0.0
        assert link.refused >= 1 and "busy" in events.names()
        if second_waits:  # the busy reply, then the board closed the connection
            got = [r.msg for r in codec.Parser().feed(reply)]
            busy = [x for x in got if isinstance(x, m.BoardBusy)]
            assert len(busy) == 1 and busy[0].reason == m.BUSY_ANOTHER_CONTROLLER
            assert 150 <= busy[0].served_ms < 5000  # the first was served ~0.2 s
            assert got == busy  # nothing else: no telemetry of the first one's session
            second.close()
    finally:
        board.stop()
        link.close()


def test_after_the_first_leaves_a_new_controller_is_served():
    """Hygiene does not lock the board: the next controller (connected after the last one
    left) arms and drives it; bytes it sent before the accept are discarded, retries win."""
    from protocols.client.vehicle import connect
    from sim.core.commands import FinCommand

    board, link, events = _board()
    try:
        with connect(link.url) as v:
            v.release_clock()
            assert v.arm()
            v.set_command(FinCommand.both(1.0, 30.0))
            assert v.wait_status(lambda s: s.max_ray_angle_deg > 5.0, 3.0)
        time.sleep(0.6)  # the failsafe of the departed one
        with connect(link.url) as v:
            assert v.arm()
            v.set_command(FinCommand.both(1.0, 30.0))
            assert v.wait_status(lambda s: s.armed and s.max_ray_angle_deg > 5.0, 3.0)
        assert events.names().count("session") >= 2
    finally:
        board.stop()
        link.close()


@pytest.mark.parametrize("cap", ["default", "raised"])
def test_one_huge_sim_step_and_silence_fins_flat_within_half_a_second(cap, monkeypatch):
    """200,000 steps in one SQUID_SIM_STEP, then the controller goes silent.  With the
    default cap the frame is refused whole; with the cap raised (so the batch runs for
    seconds) the watchdog still trips inside the batch.  Either way: flat by 0.5 s."""
    import protocols.board.emulator as emulator

    if cap == "raised":
        monkeypatch.setattr(emulator, "MAX_SIM_STEPS_PER_FRAME", 10**7)
    board, link, events = _board(physics=True)
    board.warm_up()
    sock = socket.create_connection(("127.0.0.1", link.port), timeout=2)
    try:
        time.sleep(0.1)
        sock.sendall(_frames(m.Heartbeat(), m.ArmDisarm(True)))
        time.sleep(0.05)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and board.status().max_ray_angle_deg < 20.0:
            sock.sendall(_frames(m.Heartbeat(), WAVE))
            time.sleep(0.05)
        assert board.status().max_ray_angle_deg >= 20.0
        sock.sendall(_frames(m.Heartbeat(), WAVE, m.SimStep(200_000, 9)))
        t_last = time.monotonic()
        deadline = t_last + 4.0
        while time.monotonic() < deadline and events.first("fins_flat", t_last) is None:
            time.sleep(0.02)
        t_flat = events.first("fins_flat", t_last)
        assert t_flat is not None, "the fins never went flat"
        print(f"cap {cap}: fins flat {t_flat - t_last:.3f} s after the last frame")
        assert t_flat - t_last <= 0.5
        assert board.failsafe in (m.Failsafe.COMMAND_TIMEOUT, m.Failsafe.HEARTBEAT_TIMEOUT)
        if cap == "default":
            assert board.rejected_by_board == 1 and board.steps < 200_000
    finally:
        sock.close()
        board.stop()
        link.close()


def test_ready_line_only_when_the_emulator_answers(tmp_path):
    """With an empty numba cache the 6-DOF kernels compile for seconds; ``board arm`` right
    after the URL line must still succeed."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    emu = subprocess.Popen([sys.executable, "-m", "squidctl", "board", "emulate", "--listen",
                            "socket://127.0.0.1:0", "--duration", "120"], cwd=ROOT, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([emu.stdout], [], [], 120)
        assert ready, "no ready line"
        url = emu.stdout.readline().strip()
        assert url.startswith("socket://127.0.0.1:")
        arm = subprocess.run([sys.executable, "-m", "squidctl", "board", "arm", "--target", url,
                              "--format", "json"], cwd=ROOT, env=env, capture_output=True,
                             text=True, timeout=60)
        assert arm.returncode == 0, arm.stderr  # the ARM was acknowledged
        # armed -- or, on a loaded machine, already in the command timeout a lone `board arm`
        # (it streams no command) meets 0.3 s later, which disarms (issue 25, item 9)
        assert '"armed": true' in arm.stdout or '_timeout"' in arm.stdout
    finally:
        emu.terminate()
        emu.wait(10)


def test_takeover_discards_what_the_newcomer_sent_before_it_was_served():
    """The race refuse-busy cannot see: the served controller's end-of-stream and a waiting
    newcomer are found in the same look.  The newcomer may have connected while the other
    was served, so its queued ARM is discarded; what it sends after the accept counts."""
    from protocols.board.emulator import BoardEmulator

    link = SessionServerLink("127.0.0.1", 0)
    board = BoardEmulator(link, physics=False)  # the loop is driven by hand below

    def pump(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            data = link.read(0.02)
            if data:
                board.receive(data, time.monotonic())

    try:
        first = socket.create_connection(("127.0.0.1", link.port), timeout=2)
        pump(0.1)
        first.sendall(_frames(m.Heartbeat()))
        pump(0.1)
        assert link.connected
        first.close()
        second = socket.create_connection(("127.0.0.1", link.port), timeout=2)
        second.sendall(_frames(m.Heartbeat(), m.ArmDisarm(True)))
        time.sleep(0.1)  # both are waiting now: the first's EOF and the second's connect
        pump(0.3)
        # discarded, and it has earned nothing yet: a candidate, not served
        assert not board.armed and link.discarded_bytes > 0 and not link.connected
        assert link.candidates == 1
        second.sendall(_frames(m.Heartbeat(), m.ArmDisarm(True)))  # after the accept: counts
        pump(0.3)
        assert board.armed and link.connected
        second.close()
    finally:
        link.close()


def test_a_connection_to_an_idle_board_keeps_its_first_frames():
    from protocols.board.emulator import BoardEmulator

    link = SessionServerLink("127.0.0.1", 0)
    board = BoardEmulator(link, physics=False)
    try:
        sock = socket.create_connection(("127.0.0.1", link.port), timeout=2)
        sock.sendall(_frames(m.Heartbeat(), m.ArmDisarm(True)))  # before the board looked
        time.sleep(0.1)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            data = link.read(0.02)
            if data:
                board.receive(data, time.monotonic())
        assert board.armed and link.discarded_bytes == 0
        sock.close()
    finally:
        link.close()
