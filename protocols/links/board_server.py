"""The board's TCP server with session hygiene: one controller at a time, a slot that is
earned, and nothing of a controller that was not being served is ever applied (issue 13,
item 4; issue 25, item 2).

:class:`protocols.links.transport.TcpServerLink` accepts the next client only when the current one
has gone, so a second controller's frames sat in the kernel's buffer while the first was
served and were applied, ARM included, the moment the first left; and any TCP client -- one
that sent nothing, one byte a second, a frozen or vanished one -- held the only slot without
a time limit.  Here:

* **the slot is earned**: a connection to a board that serves nobody is a *candidate*; it
  is served once it has sent one valid frame -- with a key, a correctly signed one that the
  replay guard accepts; without, a frame of the dialect with a good CRC and sane values
  (:class:`protocols.wire.codec.Parser` with the board's ids and signing, looking only:
  :class:`protocols.wire.codec.PeekSigning`).  Candidates wait side by side (at most
  ``MAX_CANDIDATES``; a newcomer beyond that evicts the oldest), so a connection that sends
  nothing or garbage keeps no one out; one that has earned nothing after ``claim_timeout_s``
  or buffered ``MAX_CLAIM_BYTES`` without a valid frame is closed.  When one earns the slot,
  the other candidates are told SQUID_BOARD_BUSY and closed, and the new controller's bytes,
  from its first, go to the board (nothing was parsed into the board before);
* **the slot is kept by talking**: a served controller that has sent no valid frame for
  ``idle_timeout_s`` (default 1.5 s: four watchdog periods; the fins went flat long before)
  loses it: the connection is closed, and the next controller (a client refused as busy
  retries at once) is served.  A frozen ground station (SIGSTOP), a half-open peer, a client
  dribbling one byte a second after one good frame: all lose the slot so;
* TCP keepalive (:func:`protocols.links.transport.set_keepalive`) finds a dead peer at the kernel's
  level as well;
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
import time

from protocols.links.transport import TcpServerLink, parse_host_port, set_keepalive
from protocols.wire import codec
from sim.core.errors import InputError

# A connection must send its first valid frame within this (a controller sends a heartbeat
# at once: squidctl within milliseconds of its connect).
CLAIM_TIMEOUT_S = 2.0
# A served controller that sent no valid frame for this long loses the slot (about four
# periods of the watchdog, which flattened the fins long before).
IDLE_TIMEOUT_S = 1.5
MAX_CANDIDATES = 8
MAX_CLAIM_BYTES = 4096  # a frame is at most 280 bytes: this much without one is not a controller


class _Candidate:
    __slots__ = ("sock", "since", "buf", "parser", "told")

    def __init__(self, sock: socket.socket, since: float, parser: codec.Parser):
        self.sock, self.since, self.parser = sock, since, parser
        self.buf = bytearray()
        self.told = False  # sent the board's signed heartbeat (its frames fail our signing)


class SessionServerLink(TcpServerLink):
    """TCP for one controller at a time, earned by a valid frame, kept by valid frames,
    refusing others with a busy reply."""

    def __init__(self, host: str = "127.0.0.1", port: int = 10001,
                 claim_timeout_s: float = CLAIM_TIMEOUT_S, idle_timeout_s: float = IDLE_TIMEOUT_S,
                 clock=time.monotonic):
        super().__init__(host, port)
        for name, value in (("claim timeout", claim_timeout_s), ("idle timeout", idle_timeout_s)):
            if not 0.05 <= value <= 3600:
                self.close()
                raise InputError(f"the {name} must be 0.05..3600 s, got {value:g}")
        self._server.listen(8)  # newcomers are taken off the backlog and refused at once
        self.claim_timeout_s = float(claim_timeout_s)
        self.idle_timeout_s = float(idle_timeout_s)
        self.clock = clock
        self._on_session = None
        self._busy_frame = None
        self._on_busy = None
        self._on_end = None
        self._signing: codec.Signing | None = None
        self._ids = codec.CONTROLLER_IDS
        self._system_id: int | None = None
        self._hint = None
        self._candidates: list[_Candidate] = []
        self._last_valid = 0.0
        self.refused = 0
        self.discarded_bytes = 0
        self.claims_expired = 0   # candidates closed without a valid frame
        self.idle_dropped = 0     # served controllers that went quiet and lost the slot
        self._session_bytes = 0   # bytes the current controller has sent

    def set_session_hooks(self, on_session, busy_frame, on_busy=None, on_end=None) -> None:
        """``on_session(n)``: a new controller is served (the board resets its parser);
        ``busy_frame()``: the bytes sent to a refused controller; ``on_busy()``: one was;
        ``on_end(reason)``: the served one lost the slot ("idle")."""
        self._on_session, self._busy_frame, self._on_busy = on_session, busy_frame, on_busy
        self._on_end = on_end

    def set_claim_rule(self, signing: codec.Signing | None, ids=None,
                       system_id: int | None = None, hint=None) -> None:
        """What earns the slot: a frame the board's own parser would accept (its signing,
        its ids, its system id).  ``hint()``: bytes sent once to a candidate whose frames
        are good but unsigned or signed with another key (the board's signed HEARTBEAT: its
        client then says "the board expects signed frames, give the key" instead of "no
        answer").  ``ids``: default the controller's (read here, not at import: the ids
        come from the dialect XML on first use)."""
        ids = codec.CONTROLLER_IDS if ids is None else ids
        self._signing, self._ids, self._system_id = signing, frozenset(ids), system_id
        self._hint = hint

    def note_valid(self) -> None:
        """The board decoded a valid frame of the served controller: it keeps the slot."""
        self._last_valid = self.clock()

    @property
    def candidates(self) -> int:
        return len(self._candidates)

    def _current_gone(self) -> bool:
        """True when the served controller closed its end (peeked, nothing consumed)."""
        try:
            return self._client.recv(1, socket.MSG_PEEK) == b""
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return True

    def _claim_parser(self) -> codec.Parser:
        signing = None if self._signing is None else codec.PeekSigning(self._signing)
        return codec.Parser(signing=signing, ids=set(self._ids), system_id=self._system_id)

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
        set_keepalive(client)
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
        if len(self._candidates) >= MAX_CANDIDATES:  # the oldest has had the longest to earn
            self._close_candidate(self._candidates[0])
        self._candidates.append(_Candidate(client, self.clock(), self._claim_parser()))

    def _close_candidate(self, cand: _Candidate, busy: bool = False) -> None:
        self._candidates.remove(cand)
        if busy:
            self._refuse(cand.sock)
        else:
            self.claims_expired += 1
            try:
                cand.sock.close()
            except OSError:
                pass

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

    def _serve(self, cand: _Candidate) -> bytes:
        """``cand`` earned the slot: the others are refused, its bytes go to the board."""
        self._candidates.remove(cand)
        for other in list(self._candidates):
            self._close_candidate(other, busy=True)
        self._client = cand.sock
        self._session_bytes = len(cand.buf)
        self._last_valid = self.clock()
        self.connections += 1
        if self._on_session is not None:
            self._on_session(self.connections)
        return bytes(cand.buf)

    def _read_candidate(self, cand: _Candidate) -> bytes:
        try:
            data = cand.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # gone before it earned anything
            self._candidates.remove(cand)
            cand.sock.close()
            return b""
        cand.buf += data
        if cand.parser.feed(data):
            return self._serve(cand)
        st = cand.parser.stats
        if (not cand.told and self._hint is not None
                and st.unsigned_rejected + st.bad_signature > 0):
            cand.told = True
            try:
                cand.sock.send(self._hint())
            except OSError:
                pass
        if len(cand.buf) > MAX_CLAIM_BYTES:
            self._close_candidate(cand)
        return b""

    def _expire(self) -> None:
        now = self.clock()
        for cand in list(self._candidates):
            if now - cand.since > self.claim_timeout_s:
                self._close_candidate(cand)
        if self._client is not None and now - self._last_valid > self.idle_timeout_s:
            self.idle_dropped += 1
            self._drop()
            if self._on_end is not None:
                self._on_end("idle")

    def read(self, timeout: float) -> bytes:
        self._expire()
        socks = [self._server] + [c.sock for c in self._candidates]
        if self._client is not None:
            socks.append(self._client)
        if self._candidates:  # wake up in time to close one that has not earned the slot
            first = min(c.since for c in self._candidates) + self.claim_timeout_s
            timeout = max(0.0, min(timeout, first - self.clock() + 0.001))
        ready, _, _ = select.select(socks, [], [], timeout)
        if not ready:
            return b""
        if self._server in ready:
            self._accept()  # refuses the newcomer unless the current one has gone
        if self._client is None:
            for cand in list(self._candidates):
                if cand.sock in ready and cand in self._candidates:
                    data = self._read_candidate(cand)
                    if self._client is not None:
                        return data
            return b""
        sock = self._client
        if sock not in ready:
            return b""
        data = self._receive(sock)
        self._session_bytes += len(data)
        return data

    def close(self) -> None:
        for cand in list(self._candidates):
            self._candidates.remove(cand)
            try:
                cand.sock.close()
            except OSError:
                pass
        super().close()


def listen(url: str, claim_timeout_s: float = CLAIM_TIMEOUT_S,
           idle_timeout_s: float = IDLE_TIMEOUT_S) -> SessionServerLink:
    """The board's server for ``socket://HOST:PORT`` (PORT 0: any free port)."""
    if not url.lower().startswith("socket://"):
        raise InputError(f"--listen takes socket://HOST:PORT, got {url!r}")
    host, port = parse_host_port(url, allow_zero=True)
    return SessionServerLink(host, port, claim_timeout_s=claim_timeout_s,
                             idle_timeout_s=idle_timeout_s)
