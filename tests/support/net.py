"""A free port on 127.0.0.1: bound to port 0, read and closed, so nothing listens on it when
it is returned (a test may bind it next, or use it as a port nobody answers on)."""

from __future__ import annotations

import socket

KINDS = {"udp": socket.SOCK_DGRAM, "tcp": socket.SOCK_STREAM}


def free_port(kind: str = "udp") -> int:
    """A port the kernel handed out on 127.0.0.1 for ``kind`` ("udp" or "tcp"), now closed."""
    with socket.socket(socket.AF_INET, KINDS[kind]) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    return free_port("udp")


def free_tcp_port() -> int:
    return free_port("tcp")
