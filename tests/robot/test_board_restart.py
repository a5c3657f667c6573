"""``board serve`` across its end and its restart (issue 25, items 1 and 4): a signed session
recorded before a crash is refused by the restarted board while the legitimate controller
arms at once; SIGHUP mid-wave ends with every servo written neutral, like SIGTERM."""

from __future__ import annotations

import json
import signal
import socket
import time

import pytest

from protocols.wire import codec
from protocols.wire import messages as m
from tests.support.boards import board_process
from tests.support.boards import ready_line as _url

KEY = bytes(range(32))
WAVE = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0)


def _serve(*args, port=0):
    return board_process("serve", "--listen", f"socket://127.0.0.1:{port}", *args,
                         "--duration", "60", "--format", "json")


def _statuses(sock, seconds, signing=None):
    parser = codec.Parser(signing=signing)
    out = []
    end = time.monotonic() + seconds
    sock.settimeout(0.05)
    while time.monotonic() < end:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        except OSError:
            break
        if not data:
            break
        out += [r.msg for r in parser.feed(data) if isinstance(r.msg, m.BoardStatus)]
    return out


def test_a_recorded_session_is_refused_after_a_crash_and_the_controller_arms_at_once(tmp_path):
    key = tmp_path / "link.key"
    key.write_text(KEY.hex())
    state = tmp_path / "state"
    args = ("--servos", f"sim:{tmp_path / 'servos.jsonl'}", "--key", str(key), "--state-dir", str(state))
    board = _serve(*args)
    try:
        url = _url(board)
        port = int(url.rsplit(":", 1)[1])
        # the legitimate controller's session, recorded by a listener on the link
        enc = codec.Encoder(signing=codec.Signing(KEY))
        sock = socket.create_connection(("127.0.0.1", port), timeout=2)
        recording = bytearray()
        for k in range(20):  # 1 s: ARM, then heartbeats and the wave at 20 Hz
            frame = enc.encode(m.Heartbeat()) + enc.encode(m.ArmDisarm(True) if k < 3 else WAVE)
            recording += frame
            sock.sendall(frame)
            time.sleep(0.05)
        seen = _statuses(sock, 0.3, codec.Signing(KEY))
        assert any(s.armed for s in seen)  # it armed the first time
        sock.close()
    finally:
        board.kill()  # a crash: no orderly stop, no last write of the guard
        board.wait(10)
    assert list(state.glob("replay-*.json"))
    board = _serve(*args, port=port)
    try:
        _url(board)
        replay = socket.create_connection(("127.0.0.1", port), timeout=2)
        replay.sendall(bytes(recording))  # the whole session again
        got = _statuses(replay, 1.0, codec.Signing(KEY))
        replay.close()
        assert got == []  # it earned no slot: not a frame of it was accepted
        from protocols.client.vehicle import connect

        t0 = time.monotonic()
        with connect(url, signing=codec.Signing(KEY)) as v:
            first = v.status()
            assert not first.armed  # the replay armed nothing
            assert v.arm()
        assert time.monotonic() - t0 < 3.0
    finally:
        board.send_signal(signal.SIGTERM)
        out, err = board.communicate(timeout=10)
    assert board.returncode == 0, err
    summary = json.loads(out[out.index("{"):])
    assert summary["replay_state"].startswith(str(state))


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT])
def test_an_ending_signal_mid_wave_leaves_every_servo_neutral(tmp_path, sig):
    log = tmp_path / "servos.jsonl"
    board = _serve("--servos", f"sim:{log}")
    try:
        url = _url(board)
        from protocols.client.vehicle import connect
        from sim.core.commands import FinCommand

        with connect(url) as v:
            assert v.arm()
            v.set_command(FinCommand.both(1.0, 45.0))
            assert v.wait_status(lambda s: s.max_ray_angle_deg > 30.0, 5.0)
            time.sleep(0.3)
            board.send_signal(sig)  # mid-wave
            out, err = board.communicate(timeout=10)
    finally:
        if board.poll() is None:
            board.kill()
            board.wait(5)
    assert board.returncode == 0, err
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    outputs = [x["outputs"] for x in lines]
    assert max(abs(o - 1500.0) for x in outputs for o in x[:34]) > 300  # it was waving
    assert all(o == 1500.0 for o in outputs[-1])  # the last write: every output neutral
