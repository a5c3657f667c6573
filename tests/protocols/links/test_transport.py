"""Transports: URL checks, one-line errors, pyserial loop:// pair, pty, TCP reconnect."""

from __future__ import annotations

import os
import socket
import threading
import time

import pytest

from protocols.links import transport as tr
from sim.core.errors import InputError
from tests.support.net import free_tcp_port as free_port

pytestmark = pytest.mark.slow  # opens ptys, sockets and the CLI in processes (tests/conftest.py)


@pytest.mark.parametrize("url, message", [
    ("socket://127.0.0.1", "malformed URL"),
    ("socket://127.0.0.1:99999", "port must be 1-65535"),
    ("socket://127.0.0.1:abc", "port must be 1-65535"),
    ("rfc2217://:5", "malformed URL"),
    ("http://example.org", "unsupported URL scheme"),
    ("ttyUSB0", "malformed target"),
])
def test_malformed_urls(url, message):
    with pytest.raises(InputError, match=message):
        tr.open_link(url)


def test_refused_connection():
    with pytest.raises(InputError, match="connection refused"):
        tr.open_link(f"socket://127.0.0.1:{free_port()}")


def test_missing_port():
    with pytest.raises(InputError, match="no such port /dev/ttyNOSUCH0"):
        tr.open_link("/dev/ttyNOSUCH0")


def test_wrong_baud_rate():
    with pytest.raises(InputError, match="baud rate 12345 is not one the board runs at"):
        tr.open_link("/dev/ttyUSB0", baud=12345)


def test_permission_denied_and_busy_messages():
    assert "permission denied" in str(tr._open_error("/dev/ttyS0", PermissionError(13, "Permission denied")))
    if os.geteuid() != 0:  # root opens anything: the real check only runs as a user
        path = "/dev/ttyS0" if os.path.exists("/dev/ttyS0") else None
        if path and not os.access(path, os.R_OK | os.W_OK):
            with pytest.raises(InputError, match="permission denied"):
                tr.open_link(path)


def test_busy_port_is_refused():
    master, slave = os.openpty()
    try:
        path = os.ttyname(slave)
        first = tr.open_link(path)
        try:
            with pytest.raises(InputError, match="busy"):
                tr.open_link(path)
        finally:
            first.close()
    finally:
        os.close(master)
        os.close(slave)


def test_pty_link_carries_bytes_both_ways():
    link = tr.PtyLink()
    client = tr.open_link(link.slave_path)
    try:
        client.write(b"\xfd\x00hello")
        got = b""
        deadline = time.monotonic() + 2
        while len(got) < 7 and time.monotonic() < deadline:
            got += link.read(0.1)
        assert got == b"\xfd\x00hello"  # raw mode: no echo, no CR/LF games
        link.write(b"\r\n\x00\xff")
        back = b""
        while len(back) < 4 and time.monotonic() < deadline:
            back += client.read(0.1)
        assert back == b"\r\n\x00\xff"
    finally:
        client.close()
        link.close()


def test_loop_pair_is_two_pyserial_loops_back_to_back():
    pair = tr.LoopPair()
    try:
        pair.a.write(b"abc")
        assert pair.b.read(0.5) == b"abc"
        pair.b.write(b"xyz")
        assert pair.a.read(0.5) == b"xyz"
        assert pair.a.read(0.01) == b""
    finally:
        pair.close()


def test_tcp_link_reconnects_with_backoff_after_a_drop():
    server = tr.TcpServerLink("127.0.0.1", 0)
    stop = threading.Event()
    received = bytearray()

    def serve():
        while not stop.is_set():
            received.extend(server.read(0.02))

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    client = tr.open_link(server.url)
    try:
        deadline = time.monotonic() + 3
        while server.connections < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert server.connections == 1  # one connection per open: no probe before it
        client.write(b"one")
        while b"one" not in received and time.monotonic() < deadline:
            time.sleep(0.01)
        server._drop()  # the XPort drops the TCP link
        # the client notices (EOF on read), backs off, reconnects and the bytes flow again
        while client.reconnects == 0 and time.monotonic() < deadline:
            client.read(0.05)
            client.write(b"ping")
        assert client.reconnects >= 1
        client.write(b"two")
        while b"two" not in received and time.monotonic() < deadline:
            time.sleep(0.01)
        assert b"two" in received
    finally:
        stop.set()
        thread.join(2)
        client.close()
        server.close()


def test_the_board_s_first_words_after_accept_reach_the_client():
    """A board that speaks on accept (a busy board's SQUID_BOARD_BUSY, then close): every
    connection's client hears it.  Through pyserial's socket:// handler 77 of these 100 lost
    it (its open flushes the input; a write failing on the reset closed the unread rest)."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    url = f"socket://127.0.0.1:{server.getsockname()[1]}"
    stop = threading.Event()

    def greet_and_close():
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                return
            try:
                conn.sendall(b"BUSY")
                conn.shutdown(socket.SHUT_WR)
            except OSError:
                pass
            conn.close()

    thread = threading.Thread(target=greet_and_close, daemon=True)
    thread.start()
    heard = 0
    try:
        for _ in range(100):
            link = tr.SerialLink(url, reconnect=False)
            got = b""
            deadline = time.monotonic() + 1.0
            try:
                link.write(b"HEARTBEAT")  # a write racing the peer's reset loses nothing
                while b"BUSY" not in got and time.monotonic() < deadline:
                    got += link.read(0.05)
            except ConnectionError:  # closed by the peer: after its words, not before
                pass
            finally:
                link.close()
            heard += b"BUSY" in got
    finally:
        stop.set()
        server.close()
        thread.join(2)
    assert heard == 100


def test_listen_rejects_a_busy_port():
    server = tr.TcpServerLink("127.0.0.1", 0)
    try:
        other = socket.socket()
        other.bind(("127.0.0.1", 0))
        other.listen(1)
        try:
            with pytest.raises(InputError, match="busy"):
                tr.listen(f"socket://127.0.0.1:{other.getsockname()[1]}")
        finally:
            other.close()
    finally:
        server.close()


@pytest.mark.parametrize("args, message", [
    (["board", "ping", "--target", "socket://127.0.0.1"], "malformed URL"),
    (["board", "status", "--target", "/dev/ttyNOSUCH0"], "no such port"),
    (["board", "arm", "--target", "/dev/ttyUSB0", "--baud", "1234"], "baud rate 1234"),
    (["board", "emulate"], "exactly one of --listen"),
])
def test_cli_bad_input_is_one_line_exit_2(cli, args, message):
    r = cli(*args)
    assert r.exit_code == 2
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_cli_refused_connection(cli):
    r = cli("board", "ping", "--target", f"socket://127.0.0.1:{free_port()}")
    assert r.exit_code == 2 and "connection refused" in r.stderr


def test_cli_against_loop_emulator(cli):
    import json

    r = cli("board", "wave", "--target", "loop://", "--freq", "1", "--duration", "0.5",
            "--format", "json")
    assert r.exit_code == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["armed"] and data["failsafe"] == "none"
    assert data["applied_wave"]["right"]["freq_hz"] == 1.0 and data["u_m_s"] > 0
    r = cli("board", "ping", "--target", "loop://", "--count", "3", "--format", "json")
    assert r.exit_code == 0 and json.loads(r.stdout)["rtt_median_ms"] > 0
    r = cli("board", "stop", "--target", "loop://", "--format", "json")
    assert r.exit_code == 0 and json.loads(r.stdout)["failsafe"] == "all_stop"


def test_cli_import_does_not_load_pymavlink():
    import subprocess
    import sys

    # the one protocols module the CLI loads at start-up is the servo driver registry: plain
    # strings, for board serve's --servos help (protocols/board/servos/registry.py), with the
    # packages above it (their __init__.py hold docstrings only: the architecture test)
    allowed = ("protocols", "protocols.board", "protocols.board.servos",
               "protocols.board.servos.registry")
    code = ("import sys, squidctl.cli; "
            "bad = [m for m in sys.modules if m.startswith(('pymavlink', 'protocols', 'serial', "
            f"'numpy')) and m not in {allowed!r}]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr
