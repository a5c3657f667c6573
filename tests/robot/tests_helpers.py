"""Small helpers shared by the robot-side tests."""

from __future__ import annotations

from protocols import codec
from protocols.transport import Link


class Sink(Link):
    """A link that records what the board writes and never delivers anything."""

    url = "sink://"

    def __init__(self):
        self.written = bytearray()

    def write(self, data):
        self.written += data

    def read(self, timeout):
        return b""

    def sent(self):
        return [r.msg for r in codec.Parser().feed(bytes(self.written))]
