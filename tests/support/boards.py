"""The board for the tests, three ways, one copy each:

* in-process, its loop not started, on a :class:`Sink` that records what it writes
  (:func:`armed_board`, frames handed in by :func:`deliver` at a time the test chooses);
* in-process on a TCP session link at 127.0.0.1, its loop running (:func:`served_board`);
* ``squidctl board serve`` / ``board emulate`` in their own process (:func:`board_process`),
  its first line (the URL it listens on) read with a deadline (:func:`ready_line`).
"""

from __future__ import annotations

import select
import subprocess
import sys
from pathlib import Path

from protocols.links.transport import Link
from protocols.wire import codec
from protocols.wire import messages as m

ROOT = Path(__file__).resolve().parents[2]  # the repository: child processes run from here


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


def deliver(board, now: float, *msgs, encoder: codec.Encoder | None = None) -> None:
    """``msgs`` framed (by ``encoder``, default an unsigned one) and handled at board time
    ``now``, as if they had just arrived on the board's link."""
    enc = encoder or codec.Encoder()
    for r in board.parser.feed(b"".join(enc.encode(x) for x in msgs)):
        board.handle(r, now)


def armed_board(*msgs, physics: bool = False, **kw):
    """A :class:`~protocols.board.emulator.BoardEmulator` on a :class:`Sink`, its loop not started
    (the test ticks it), a heartbeat and ARM handled at t = 0, then ``msgs``; ``kw`` go to
    the emulator (``params``, ``dt``, ``signing``...)."""
    from protocols.board.emulator import BoardEmulator

    board = BoardEmulator(Sink(), physics=physics, **kw)
    deliver(board, 0.0, m.Heartbeat(), m.ArmDisarm(True), *msgs)
    return board


def served_board(*, link_kw: dict | None = None, **kw):
    """``(board, link)``: a :class:`~protocols.board.emulator.BoardEmulator` serving a
    :class:`~protocols.links.board_server.SessionServerLink` on 127.0.0.1 (a port the kernel hands
    out: ``link.port``), its loop started.  ``link_kw`` go to the link (``claim_timeout_s``,
    ``idle_timeout_s``), ``kw`` to the emulator.  The caller stops the board and closes the
    link."""
    from protocols.board.emulator import BoardEmulator
    from protocols.links.board_server import SessionServerLink

    link = SessionServerLink("127.0.0.1", 0, **(link_kw or {}))
    board = BoardEmulator(link, **kw)
    board.start()
    return board, link


def board_process(verb: str, *args: str, exe: str | None = None,
                  stderr=subprocess.PIPE) -> subprocess.Popen:
    """``squidctl board <verb> <args>`` (``serve`` or ``emulate``) in its own process from the
    repository root, its output piped as text; ``exe``: the console script to run instead of
    ``python -m squidctl``.  The caller ends it (SIGTERM, then wait)."""
    command = [exe] if exe else [sys.executable, "-m", "squidctl"]
    return subprocess.Popen([*command, "board", verb, *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=stderr, text=True)


def ready_line(proc: subprocess.Popen, timeout: float = 30.0) -> str:
    """The next line ``proc`` prints (a board's first: the URL it listens on), stripped; no
    line within ``timeout`` kills it and raises with what it wrote on stderr."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        proc.kill()
        said = proc.stderr.read() if proc.stderr is not None and proc.poll() is not None else ""
        raise RuntimeError(f"no line within {timeout} s: {said}")
    return proc.stdout.readline().strip()
