"""A ground station for the pilot-input tests: MANUAL_CONTROL and arm commands over UDP on
127.0.0.1, packed and parsed by pymavlink."""

from __future__ import annotations

import select
import socket
import time

from protocols.dialect_module import load


class Station:
    """A ground station on a UDP socket: pymavlink packs and parses its frames."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = port
        station = self

        class Out:
            def write(self, data):
                try:
                    station.sock.sendto(bytes(data), ("127.0.0.1", station.port))
                except OSError:  # nobody listening yet (ICMP from an earlier frame)
                    pass

        self.mav = load().MAVLink(Out(), srcSystem=255, srcComponent=190)
        self.heard = []

    def sticks(self, x=0, z=500, r=0, buttons=0, target=1):
        self.mav.manual_control_send(target, x, 0, z, r, buttons)

    def arm(self, on=True):
        self.mav.command_long_send(1, 1, 400, 0, 1.0 if on else 0.0, 0, 0, 0, 0, 0, 0)

    def listen(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ready, _, _ = select.select([self.sock], [], [], 0.02)
            if ready:
                data = self.sock.recv(65536)
                self.heard += [m for m in self.mav.parse_buffer(data) or []]

    def close(self):
        self.sock.close()
