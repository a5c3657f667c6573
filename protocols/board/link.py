"""The board's TCP server with session hygiene: one controller at a time, and nothing of a
controller that was not being served is ever applied (issue 13, item 4).

:class:`protocols.transport.TcpServerLink` accepts the next client only when the current one
has gone, so a second controller's frames sat in the kernel's buffer while the first was
served and were applied, ARM included, the moment the first left.  Here:

* while a controller is served, a new connection is accepted at once, sent one
  SQUID_BOARD_BUSY (42109; signed when the board signs) and closed -- its bytes are never
  read.  (Not STATUSTEXT: its char[50] field is not one our codec's clients decode.)
* a takeover -- a connection found waiting at the moment the served controller is found
  gone -- has whatever it sent before the accept discarded: it may have connected while the
  other was served.  A controller retries what matters (COMMAND_LONG until COMMAND_ACK) and
  streams the rest, so it loses nothing by this.  A connection to an idle board, or one
  replacing a connect-and-close probe that sent nothing, keeps its first bytes;
* which of "the current one has gone" and "a new one is waiting" came first is decided by
  peeking at the current connection (``MSG_PEEK``): an end-of-stream there frees the board
  for the newcomer; anything else keeps the newcomer out.
"""

from __future__ import annotations

import select
import socket

from sim.errors import InputError

from ..transport import TcpServerLink, parse_host_port


class SessionServerLink(TcpServerLink):
    """TCP for one controller at a time, refusing others with a busy reply."""

    def __init__(self, host: str = "127.0.0.1", port: int = 10001):
        super().__init__(host, port)
        self._server.listen(8)  # newcomers are taken off the backlog and refused at once
        self._on_session = None
        self._busy_frame = None
        self._on_busy = None
        self.refused = 0
        self.discarded_bytes = 0
        self._session_bytes = 0  # bytes the current controller has sent

    def set_session_hooks(self, on_session, busy_frame, on_busy=None) -> None:
        """``on_session(n)``: a new controller is served (the board resets its parser);
        ``busy_frame()``: the bytes sent to a refused controller; ``on_busy()``: one was."""
        self._on_session, self._busy_frame, self._on_busy = on_session, busy_frame, on_busy

    def _current_gone(self) -> bool:
        """True when the served controller closed its end (peeked, nothing consumed)."""
        try:
            return self._client.recv(1, socket.MSG_PEEK) == b""
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return True

    def _accept(self) -> None:
        try:
            client, _ = self._server.accept()
        except (BlockingIOError, InterruptedError, OSError):
            return
        if self._client is not None and not self._current_gone():
            self._refuse(client)
            return
        # a takeover: the newcomer was waiting when a controller (one that had sent frames,
        # not a bare connect-and-close probe) left -- it may have connected while that one
        # was served, so what it sent before this accept is discarded
        takeover = self._client is not None and self._session_bytes > 0
        if self._client is not None:
            self._drop()
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client.setblocking(False)
        while takeover:  # what it sent before we served it: discarded, never parsed
            try:
                data = client.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                data = b""
            if not data:
                client.close()  # gone already (its queued frames with it)
                return
            self.discarded_bytes += len(data)
        self._client = client
        self._session_bytes = 0
        self.connections += 1
        if self._on_session is not None:
            self._on_session(self.connections)

    def _refuse(self, client: socket.socket) -> None:
        self.refused += 1
        try:
            client.setblocking(False)
            if self._busy_frame is not None:
                client.send(self._busy_frame())
            client.shutdown(socket.SHUT_WR)
        except OSError:
            pass
        finally:
            client.close()
        if self._on_busy is not None:
            self._on_busy()

    def read(self, timeout: float) -> bytes:
        socks = [self._server] if self._client is None else [self._client, self._server]
        ready, _, _ = select.select(socks, [], [], timeout)
        if not ready:
            return b""
        if self._server in ready:
            self._accept()  # refuses the newcomer unless the current one has gone
            if self._client is None or self._client not in ready:
                return b""
        sock = self._client
        if sock is None:
            return b""
        data = self._receive(sock)
        self._session_bytes += len(data)
        return data


def listen(url: str) -> SessionServerLink:
    """The board's server for ``socket://HOST:PORT`` (PORT 0: any free port)."""
    if not url.lower().startswith("socket://"):
        raise InputError(f"--listen takes socket://HOST:PORT, got {url!r}")
    host, port = parse_host_port(url, allow_zero=True)
    return SessionServerLink(host, port)
