"""The ground-station link schemes (``protocols.links.transport.GCS_SCHEMES``): one parser and one
error line for --gcs and --pilot, and each scheme opens on 127.0.0.1 and carries a frame
both ways."""

from __future__ import annotations

import select
import socket
import time

import pytest

from protocols.ground.pilot_input import PILOT_KINDS, parse_pilot_url
from protocols.links.transport import (
    GCS_SCHEMES,
    GcsLink,
    GcsScheme,
    gcs_expected,
    parse_gcs_url,
    register_gcs_scheme,
)
from sim.core.errors import InputError
from tests.support.net import free_udp_port


def _wait(link: GcsLink, timeout: float = 2.0) -> list[bytes]:
    """What the link reads within ``timeout`` s (a TCP listener first accepts, then reads)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        select.select(link.fds(), [], [], 0.05)
        got = link.read()
        if got:
            return got
    return []


def test_the_registry_names_the_three_schemes_and_says_what_each_takes():
    assert [(s.name, s.listens, s.stream) for s in GCS_SCHEMES] == [
        ("udpout", False, False), ("udpin", True, False), ("tcpin", True, True)]
    assert gcs_expected() == "udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT"
    assert gcs_expected(PILOT_KINDS) == "udpin:HOST:PORT or udpout:HOST:PORT"
    # an omitted or empty host is loopback; a listener may take port 0, a sender may not
    assert parse_gcs_url("udpout:14550") == ("udpout", "127.0.0.1", 14550)
    assert parse_gcs_url("udpin::0") == ("udpin", "127.0.0.1", 0)
    assert parse_pilot_url("udpout:10.0.0.2:14550") == ("udpout", "10.0.0.2", 14550)


def test_a_stream_link_that_connects_out_is_refused_at_registration():
    with pytest.raises(ValueError, match="not implemented"):
        register_gcs_scheme(GcsScheme("tcpout", "connect to a ground station", listens=False,
                                      stream=True))
    assert "tcpout" not in [s.name for s in GCS_SCHEMES]


@pytest.mark.parametrize("flag, url, words", [
    ("--gcs", "udp:127.0.0.1:14550",
     "malformed --gcs 'udp:127.0.0.1:14550': expected udpout:HOST:PORT, udpin:HOST:PORT or "
     "tcpin:HOST:PORT"),
    ("--gcs", "udpout:127.0.0.1:0", "malformed --gcs 'udpout:127.0.0.1:0': port must be 1-65535"),
    ("--gcs", "tcpin:127.0.0.1:70000", "port must be 0-65535, got '70000'"),
    ("--gcs", "udpin:a:b:c", "malformed --gcs 'udpin:a:b:c': expected"),
    ("--pilot", "tcpin:127.0.0.1:5760",
     "malformed --pilot 'tcpin:127.0.0.1:5760': expected udpin:HOST:PORT or udpout:HOST:PORT"),
    ("--pilot", "udpout:127.0.0.1", "malformed --pilot 'udpout:127.0.0.1': port must be"),
])
def test_a_bad_url_is_one_line_naming_the_option(flag, url, words):
    kinds = PILOT_KINDS if flag == "--pilot" else None
    with pytest.raises(InputError) as parsed:
        parse_gcs_url(url, flag, kinds)
    with pytest.raises(InputError) as opened:
        GcsLink(url, flag, kinds)  # the link says the same, before any socket is made
    for exc in (parsed.value, opened.value):
        assert words in str(exc) and "\n" not in str(exc)


@pytest.mark.parametrize("args, words", [
    (("mavlink", "serve", "--gcs", "udp:127.0.0.1:14550"), "malformed --gcs 'udp:127.0.0.1:14550'"),
    (("teleop", "--pilot", "tcpin:127.0.0.1:5760", "--duration", "1"),
     "malformed --pilot 'tcpin:127.0.0.1:5760'"),
])
def test_the_cli_says_a_bad_url_in_one_line_with_exit_2(cli, args, words):
    result = cli(*args)
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1
    assert lines[0].startswith(f"squidctl: error: {words}: expected")


def test_a_port_in_use_is_one_line():
    first = GcsLink("udpin:127.0.0.1:0")
    try:
        with pytest.raises(InputError) as exc:
            GcsLink(f"udpin:127.0.0.1:{first.local_port}", "--pilot", PILOT_KINDS)
        text = str(exc.value)
        assert text.startswith(f"cannot open --pilot udpin:127.0.0.1:{first.local_port}: ")
        assert "\n" not in text
    finally:
        first.close()


def test_udpout_sends_to_the_station_and_hears_its_answer():
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    station.settimeout(2.0)
    link = GcsLink(f"udpout:127.0.0.1:{station.getsockname()[1]}")
    try:
        assert link.where == f"udpout:127.0.0.1:{station.getsockname()[1]}"
        assert link.sock.getsockname()[0] == "127.0.0.1"  # answers on loopback only
        link.write(b"vehicle frame")
        data, sender = station.recvfrom(65536)
        assert data == b"vehicle frame" and sender == ("127.0.0.1", link.local_port)
        station.sendto(b"station frame", sender)
        assert _wait(link) == [b"station frame"]
    finally:
        link.close()
        station.close()


def test_udpin_listens_and_answers_the_last_sender_with_its_receive_time():
    link = GcsLink("udpin:127.0.0.1:0", "--pilot", PILOT_KINDS, timestamps=True)
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    station.settimeout(2.0)
    try:
        assert link.peer is None and link.where == f"udpin:127.0.0.1:{link.local_port}"
        link.write(b"nobody yet")  # no peer: dropped, never raised
        sent = time.time()
        station.sendto(b"station frame", ("127.0.0.1", link.local_port))
        select.select(link.fds(), [], [], 2.0)
        [(data, received)] = link.read_stamped()
        assert data == b"station frame" and link.peer == station.getsockname()
        assert received is not None and abs(received - sent) < 1.0  # the kernel's stamp
        link.write(b"vehicle frame")
        assert station.recv(65536) == b"vehicle frame"
    finally:
        link.close()
        station.close()


def test_tcpin_accepts_one_station_and_the_newest_wins():
    link = GcsLink("tcpin:127.0.0.1:0")
    first = socket.create_connection(("127.0.0.1", link.local_port), timeout=2.0)
    second = None
    try:
        first.sendall(b"first station")
        assert _wait(link) == [b"first station"]
        link.write(b"vehicle frame")
        assert first.recv(65536) == b"vehicle frame"
        second = socket.create_connection(("127.0.0.1", link.local_port), timeout=2.0)
        second.sendall(b"second station")
        assert _wait(link) == [b"second station"]
        assert first.recv(65536) == b""  # the older one was closed
        link.write(b"to the newest")
        assert second.recv(65536) == b"to the newest"
    finally:
        link.close()
        first.close()
        if second is not None:
            second.close()


def test_a_sender_to_a_closed_port_loses_frames_not_the_link():
    link = GcsLink(f"udpout:127.0.0.1:{free_udp_port()}")
    try:
        for _ in range(3):  # ICMP port unreachable comes back as an error on the socket
            link.write(b"frame")
            time.sleep(0.01)
            assert link.read() == []
    finally:
        link.close()
