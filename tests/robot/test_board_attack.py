"""The controller slot under attack (issue 25, item 2): a connection earns the only slot with
a valid frame (with a key: a correctly signed one), a served controller that goes quiet loses
it, and the legitimate controller is then served.  Before: an idle, a slowloris, a frozen or
a half-open client kept it BUSY for 15-60 s and more, keyed or not.

Short timeouts here (``claim_timeout_s``/``idle_timeout_s`` 0.3 s) keep the suite quick; the
defaults (2 s, 1.5 s) are the CLI's ``--claim-timeout``/``--idle-timeout`` and docs/protocol.md's.
A half-open peer is, to the board, a served controller that sends nothing (the frozen case
here); the real one (a network namespace whose traffic control drops the peer's packets, as
root) was measured by hand for the issue's closing note."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from protocols.links.board_server import MAX_CANDIDATES
from protocols.wire import codec
from protocols.wire import messages as m
from tests.support.boards import served_board

KEY = bytes(range(32))
T = 0.3  # claim and idle timeouts of these tests


def _board(keyed: bool):
    return served_board(link_kw={"claim_timeout_s": T, "idle_timeout_s": T}, physics=False,
                        signing=codec.Signing(KEY) if keyed else None)


def _arm_time(url: str, keyed: bool, budget: float = 5.0) -> float:
    """Seconds until the legitimate controller (squidctl's client) is served and armed."""
    from protocols.client.vehicle import connect
    from sim.core.errors import InputError

    t0 = time.monotonic()
    while time.monotonic() - t0 < budget:
        try:
            with connect(url, signing=codec.Signing(KEY) if keyed else None, timeout_s=1.0) as v:
                if v.arm():
                    return time.monotonic() - t0
        except InputError:
            time.sleep(0.02)
    raise AssertionError(f"not served within {budget} s")


def _closed_by_board(sock: socket.socket, within: float) -> bool:
    sock.settimeout(0.05)
    end = time.monotonic() + within
    while time.monotonic() < end:
        try:
            if sock.recv(4096) == b"":
                return True
        except TimeoutError:
            continue
        except OSError:
            return True
    return False


def _frame(keyed: bool, msg=None) -> bytes:
    return codec.Encoder(signing=codec.Signing(KEY) if keyed else None).encode(msg or m.Heartbeat())


@pytest.mark.parametrize("keyed", [False, True], ids=["unkeyed", "keyed"])
def test_an_idle_connection_keeps_no_one_out(keyed):
    board, link = _board(keyed)
    idle = socket.create_connection(("127.0.0.1", link.port))
    try:
        time.sleep(0.05)
        assert _arm_time(link.url, keyed) < 1.0   # served at once beside it
        assert board.armed or board.failsafe is not m.Failsafe.NONE
        assert _closed_by_board(idle, 2.0)          # refused once the slot was taken
    finally:
        idle.close()
        board.stop()
        link.close()


@pytest.mark.parametrize("keyed", [False, True], ids=["unkeyed", "keyed"])
def test_a_slowloris_keeps_no_one_out_and_is_closed(keyed):
    board, link = _board(keyed)
    slow = socket.create_connection(("127.0.0.1", link.port))
    stop = threading.Event()
    frame = _frame(keyed)

    def dribble():  # one byte of a valid frame every 50 ms: it would complete after 1 s
        for b in frame:
            if stop.wait(0.05):
                return
            try:
                slow.send(bytes([b]))
            except OSError:
                return

    t = threading.Thread(target=dribble, daemon=True)
    t.start()
    try:
        time.sleep(0.1)
        assert _arm_time(link.url, keyed) < 1.0
        assert _closed_by_board(slow, 1.0)
    finally:
        stop.set()
        t.join(1)
        slow.close()
        board.stop()
        link.close()


def test_a_lone_slowloris_is_closed_at_the_claim_timeout():
    board, link = _board(False)
    slow = socket.create_connection(("127.0.0.1", link.port))
    try:
        t0 = time.monotonic()
        slow.send(b"\xfd\x09")  # the start of a frame that never ends
        assert _closed_by_board(slow, 2.0)
        assert T - 0.05 <= time.monotonic() - t0 < T + 0.5
        assert link.claims_expired == 1 and not link.connected
    finally:
        slow.close()
        board.stop()
        link.close()


@pytest.mark.parametrize("keyed", [False, True], ids=["unkeyed", "keyed"])
def test_a_frozen_served_controller_loses_the_slot(keyed):
    """A ground station that earned the slot and froze (SIGSTOP; a half-open peer looks the
    same to the board: nothing more arrives): the waiting controller is served after the
    idle timeout, not never."""
    board, link = _board(keyed)
    frozen = socket.create_connection(("127.0.0.1", link.port))
    try:
        frozen.sendall(_frame(keyed))
        deadline = time.monotonic() + 1.0
        while not link.connected and time.monotonic() < deadline:
            time.sleep(0.01)
        assert link.connected
        took = _arm_time(link.url, keyed)
        assert T - 0.05 <= took < T + 1.0, took
        assert link.idle_dropped == 1 and link.refused >= 1
        assert _closed_by_board(frozen, 0.5)
    finally:
        frozen.close()
        board.stop()
        link.close()


def test_keyed_a_valid_but_unsigned_frame_earns_nothing():
    board, link = _board(True)
    plain = socket.create_connection(("127.0.0.1", link.port))
    try:
        plain.sendall(_frame(False) + _frame(False, m.ArmDisarm(True)))
        time.sleep(0.15)
        assert not link.connected and link.candidates == 1 and not board.armed
        assert _closed_by_board(plain, 1.0) and link.claims_expired == 1
    finally:
        plain.close()
        board.stop()
        link.close()


def test_a_replayed_signed_frame_earns_nothing():
    """The link asks the board's own replay guard (without moving it): bytes a listener
    recorded from the served controller do not take the slot once it is free."""
    board, link = _board(True)
    enc = codec.Encoder(signing=codec.Signing(KEY))
    first = socket.create_connection(("127.0.0.1", link.port))
    recorded = enc.encode(m.Heartbeat())
    first.sendall(recorded)
    time.sleep(0.15)
    assert link.connected
    first.close()
    time.sleep(0.1)
    replay = socket.create_connection(("127.0.0.1", link.port))
    try:
        replay.sendall(recorded)
        time.sleep(0.15)
        assert not link.connected
        assert _closed_by_board(replay, 1.0)
    finally:
        replay.close()
        board.stop()
        link.close()


def test_a_flood_of_idle_connections_evicts_the_oldest_and_serves_the_controller():
    board, link = _board(False)
    socks = [socket.create_connection(("127.0.0.1", link.port)) for _ in range(MAX_CANDIDATES + 4)]
    try:
        time.sleep(0.1)
        assert link.candidates <= MAX_CANDIDATES
        assert _arm_time(link.url, False) < 1.0
    finally:
        for s in socks:
            s.close()
        board.stop()
        link.close()


def test_accepted_connections_have_keepalive():
    board, link = _board(False)
    s = socket.create_connection(("127.0.0.1", link.port))
    try:
        s.sendall(_frame(False))
        time.sleep(0.15)
        sock = link._client
        assert sock is not None
        assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE) == 1
        if hasattr(socket, "TCP_KEEPIDLE"):
            assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_KEEPIDLE) == 1
    finally:
        s.close()
        board.stop()
        link.close()


def test_a_client_without_the_key_is_told_the_board_signs_not_silence():
    """Its frames never earn the slot, but the board answers them once with its signed
    HEARTBEAT, so squidctl's client names the missing key rather than a dead board."""
    from protocols.client.vehicle import connect
    from sim.core.errors import InputError

    board, link = _board(True)
    try:
        with connect(link.url, timeout_s=1.0) as v:
            with pytest.raises(InputError, match="expects signed frames"):
                v.arm()
        assert not board.armed and not link.connected
    finally:
        board.stop()
        link.close()
