"""Transports: bytes over a link, nothing about frames or messages.

Client side, every URL but ``socket://`` goes through pyserial's ``serial_for_url``:

* a device path or COM port with a baud rate (``/dev/ttyUSB0``, ``/dev/pts/5``, ``COM3``),
* ``socket://HOST:PORT`` -- Model-4's Lantronix XPort raw TCP tunnel (the XPort passes the
  TCP byte stream to the board's UART unchanged); a plain socket (:class:`_TcpPort` says why
  not pyserial's handler),
* ``rfc2217://HOST:PORT`` -- a serial port served over Telnet RFC 2217,
* ``loop://`` -- pyserial's loopback; :class:`LoopPair` joins two of them back to back so
  an in-process emulator sits on the other end,

and ``sim`` names the in-process simulator, which has no wire (``protocols.client.vehicle``).

Board side (the emulator): :class:`TcpServerLink` (accepts one controller at a time, like the
XPort) and :class:`PtyLink` (a pseudo-terminal whose slave path a client opens as a serial
port).

Ground-station links (``squidctl mavlink serve --gcs``, ``teleop --pilot``): :class:`GcsLink`
over the schemes of :data:`GCS_SCHEMES` -- ``udpout:HOST:PORT`` (send to a ground station
listening there), ``udpin:HOST:PORT`` (listen; answer the last sender), ``tcpin:HOST:PORT``
(listen; one at a time) -- a registry of its own because such a link returns datagrams to a
select loop, not a byte stream (see its section below).

A dropped TCP link is reopened with exponential backoff (:class:`SerialLink`); every open
failure becomes an :class:`sim.core.errors.InputError` with one clear line: malformed URL,
missing port, refused connection, unreachable host, permission denied, wrong baud rate,
busy port.
"""

from __future__ import annotations

import errno
import os
import re
import select
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from sim.core.errors import InputError

# What Model-4's board UART and the XPort's serial side run at (XPort: 300-921600 baud).
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
DEFAULT_BAUD = 115200
CONNECT_TIMEOUT_S = 2.0
WRITE_TIMEOUT_S = 2.0  # a write the link cannot take within this is a dropped link


class Link:
    """Bytes over a link.  ``read`` waits at most ``timeout`` s and returns b'' on silence."""

    url: str = ""

    def write(self, data: bytes) -> None:
        raise NotImplementedError

    def read(self, timeout: float) -> bytes:
        raise NotImplementedError

    def close(self) -> None:
        pass

    @property
    def connected(self) -> bool:
        return True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --- URL checks -----------------------------------------------------------------------------
_HOSTPORT = re.compile(r"^(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-]+):(?P<port>[^/?]+)(?P<rest>[/?].*)?$")


def parse_host_port(url: str, allow_zero: bool = False) -> tuple[str, int]:
    """HOST and PORT of ``socket://HOST:PORT`` or ``rfc2217://HOST:PORT``, checked
    (PORT 0, "any free port", only for a server)."""
    scheme, _, rest = url.partition("://")
    match = _HOSTPORT.match(rest)
    if not match:
        raise InputError(f"malformed URL {url!r}: expected {scheme}://HOST:PORT")
    port_text = match.group("port")
    if not port_text.isdigit() or not (0 if allow_zero else 1) <= int(port_text) <= 65535:
        raise InputError(f"malformed URL {url!r}: port must be 1-65535, got {port_text!r}")
    return match.group("host").strip("[]"), int(port_text)


def check_baud(baud: int) -> int:
    if baud not in BAUD_RATES:
        raise InputError(f"baud rate {baud} is not one the board runs at "
                         f"({', '.join(str(b) for b in BAUD_RATES)})")
    return baud


@dataclass(frozen=True)
class Scheme:
    """One kind of target: how its URL is recognised and what the client link does with it
    (python-can's interface registry is the model: a new kind is one registration, not a
    branch in every function that looks at a URL)."""

    name: str
    matches: Callable[[str], bool]
    example: str
    wire: bool = True          # False: in-process, no link of its own (protocols.client.vehicle.connect)
    reconnects: bool = False   # a dropped link is reopened with backoff (TCP)
    checks_baud: bool = False  # a real UART: the baud rate must be one the board runs at
    check: Callable[[str], object] | None = None  # raises InputError for a malformed URL


SCHEMES: list[Scheme] = []


def register_scheme(scheme: Scheme) -> Scheme:
    """Add a kind of target (first match wins, in registration order)."""
    SCHEMES.append(scheme)
    return scheme


def _url_scheme(url: str) -> str | None:
    return url.split("://", 1)[0].lower() if "://" in url else None


for _scheme in (
    Scheme("sim", lambda u: u == "sim", "sim", wire=False),
    Scheme("socket", lambda u: _url_scheme(u) == "socket", "socket://HOST:PORT",
           reconnects=True, check=parse_host_port),
    Scheme("rfc2217", lambda u: _url_scheme(u) == "rfc2217", "rfc2217://HOST:PORT",
           reconnects=True, check=parse_host_port),
    Scheme("loop", lambda u: _url_scheme(u) == "loop", "loop://", wire=False),
    Scheme("serial", lambda u: _url_scheme(u) is None and (
        re.fullmatch(r"COM\d+", u, re.IGNORECASE) is not None or u.startswith("/dev/")
        or u.startswith("\\\\.\\")), "/dev/ttyUSB0 or COM3", checks_baud=True),
):
    register_scheme(_scheme)


def scheme_for(url: str) -> Scheme:
    """The registered :class:`Scheme` of ``url``; InputError naming the known ones."""
    for scheme in SCHEMES:
        if scheme.matches(url):
            if scheme.check is not None:
                scheme.check(url)
            return scheme
    known = ", ".join(s.example for s in SCHEMES)
    if _url_scheme(url) is not None:
        raise InputError(f"unsupported URL scheme {_url_scheme(url)!r} in {url!r} (use {known})")
    raise InputError(f"malformed target {url!r}: not one of {known}")


def classify(url: str) -> str:
    """The name of ``url``'s scheme: 'sim', 'socket', 'rfc2217', 'loop', 'serial', ..."""
    return scheme_for(url).name


def _open_error(url: str, exc: Exception) -> InputError:
    """One clear line for a pyserial/socket open failure."""
    text = str(exc)
    code = getattr(exc, "errno", None)
    for arg in getattr(exc, "args", ()):  # pyserial wraps the OSError in its message
        if isinstance(arg, int):
            code = code or arg
    m = re.search(r"\[Errno (\d+)\]", text)
    if code is None and m:
        code = int(m.group(1))
    if "exclusively lock" in text or code in (errno.EBUSY, errno.EAGAIN):
        return InputError(f"port {url} is busy: another program has it open")
    if code == errno.ECONNREFUSED or "refused" in text.lower():
        return InputError(f"connection refused by {url} (is the emulator or XPort listening?)")
    if code in (errno.EACCES, errno.EPERM):
        return InputError(f"permission denied opening {url} (on Linux: join the 'dialout' group)")
    if code == errno.ENOENT or "could not open port" in text.lower() and "no such" in text.lower():
        return InputError(f"no such port {url}")
    if isinstance(exc, socket.timeout) or "timed out" in text.lower() or code in (
            errno.ETIMEDOUT, errno.EHOSTUNREACH, errno.ENETUNREACH):
        return InputError(f"cannot reach {url}: no answer within {CONNECT_TIMEOUT_S:g} s")
    if isinstance(exc, socket.gaierror) or "Name or service not known" in text:
        return InputError(f"unknown host in {url}")
    if "baud" in text.lower():
        return InputError(f"baud rate not supported by {url}: {text}")
    if "expected a string in the form" in text:
        return InputError(f"malformed URL {url!r}")
    return InputError(f"cannot open {url}: {' '.join(text.split())}")


# --- client links ---------------------------------------------------------------------------
class _TcpPort:
    """A ``socket://`` client connection: a plain TCP socket, not pyserial's socket handler.

    pyserial's ``socket://`` open() flushes whatever the peer has sent by then
    (``reset_input_buffer``, "a clean start"), and a board speaks first: a busy board answers a
    second controller with SQUID_BOARD_BUSY the moment it accepts.  Measured with a server that
    greets on accept and closes: pyserial's open lost the greeting in 50 of 200 connections,
    and 77 of 100 when the client also wrote (the write failing on the peer's reset closed the
    socket with the greeting unread: :meth:`write` now leaves that to the reader);
    this one in none (``tests/protocols/links/test_transport.py``).  pyserial's open also waits 5 s
    on a dead host, which needed a probe connection first -- one more connect-and-close for
    the board to see.
    """

    def __init__(self, sock: socket.socket):
        self._socket = sock

    @classmethod
    def connect(cls, url: str) -> _TcpPort:
        host, port = parse_host_port(url)
        try:
            sock = socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S)
        except OSError as exc:
            raise _open_error(url, exc) from None
        # low latency: a 34-byte fin wave must not wait for Nagle
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(WRITE_TIMEOUT_S)  # bounds sendall; reads select first
        return cls(sock)

    def fileno(self) -> int:
        return self._socket.fileno()

    def write(self, data: bytes) -> None:
        try:
            self._socket.sendall(data)
        except OSError:
            if self._unread():
                return  # the frame is lost; the reader drops the link after the peer's last words
            raise

    def read(self, timeout: float) -> bytes:
        """What has arrived within ``timeout`` s (b'' on silence); ConnectionResetError once
        the peer closed."""
        ready, _, _ = select.select([self._socket], [], [], timeout)
        if not ready:
            return b""
        data = self._socket.recv(65536)
        if not data:
            raise ConnectionResetError("connection closed by the peer")
        return data

    def _unread(self) -> bool:
        """Bytes from the peer are waiting (a reset after them does not erase them)."""
        try:
            ready, _, _ = select.select([self._socket], [], [], 0)
            return bool(ready) and self._socket.recv(1, socket.MSG_PEEK) != b""
        except OSError:
            return False

    def close(self) -> None:
        self._socket.close()


class SerialLink(Link):
    """Any pyserial URL; reopens a dropped ``socket://`` link with exponential backoff."""

    def __init__(self, url: str, baud: int = DEFAULT_BAUD, reconnect: bool = True,
                 backoff_s: tuple[float, float] = (0.05, 2.0)):
        self.url = url
        scheme = scheme_for(url)
        self.kind = scheme.name
        if not scheme.wire:
            raise InputError(f"{url} has no wire of its own (use protocols.client.vehicle.connect)")
        self.baud = check_baud(baud) if scheme.checks_baud else baud
        self.reconnect = reconnect and scheme.reconnects
        self._backoff = backoff_s
        self._delay = backoff_s[0]
        self._next_try = 0.0
        self.reconnects = 0
        self._lock = threading.Lock()
        self._port = self._open()

    def _open(self):
        import serial

        if self.kind == "socket":
            return _TcpPort.connect(self.url)
        kwargs = {"baudrate": self.baud, "timeout": 0}
        if self.kind != "rfc2217":  # pyserial's rfc2217 client has no write timeout
            kwargs["write_timeout"] = WRITE_TIMEOUT_S
        if self.kind == "serial" and os.name == "posix":
            kwargs["exclusive"] = True  # a second opener is told the port is busy
        try:
            return serial.serial_for_url(self.url, **kwargs)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise _open_error(self.url, exc) from None

    @property
    def connected(self) -> bool:
        return self._port is not None

    def _drop(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # noqa: BLE001 - closing a dead link; nothing to report
                pass
        if not self.reconnect:
            raise ConnectionError(f"link {self.url} closed")
        self._next_try = time.monotonic() + self._delay

    def _ensure(self) -> bool:
        if self._port is not None:
            return True
        if not self.reconnect or time.monotonic() < self._next_try:
            return False
        try:
            self._port = self._open()
        except InputError:
            self._delay = min(self._delay * 2, self._backoff[1])
            self._next_try = time.monotonic() + self._delay
            return False
        self._delay = self._backoff[0]
        self.reconnects += 1
        return True

    def write(self, data: bytes) -> None:
        import serial

        with self._lock:
            if not self._ensure():
                return  # link down: the frame is lost, as it would be on the wire
            try:
                self._port.write(data)
            except (serial.SerialException, OSError):
                self._drop()

    def read(self, timeout: float) -> bytes:
        import serial

        port = self._port
        if port is None:
            with self._lock:
                up = self._ensure()
            if not up:
                # outside the lock: a reader sleeping inside it, then taking it straight back,
                # starved the writers (Python's lock is not fair) -- after a board died the
                # operator's last commands and the safe stop waited forever behind it
                time.sleep(min(timeout, 0.02))
                return b""
            port = self._port
        try:
            if isinstance(port, _TcpPort):  # reads whatever has arrived, no pyserial buffer
                return port.read(timeout)
            try:
                fd = port.fileno()
            except Exception:  # noqa: BLE001 - rfc2217 has no fileno
                fd = None
            if fd is not None:
                ready, _, _ = select.select([fd], [], [], timeout)
                if not ready:
                    return b""
                return port.read(max(1, port.in_waiting))
            deadline = time.monotonic() + timeout
            while True:
                n = port.in_waiting
                if n:
                    return port.read(n)
                if time.monotonic() >= deadline:
                    return b""
                time.sleep(0.001)
        except (serial.SerialException, OSError, TypeError, AttributeError):
            with self._lock:
                if self._port is port:
                    self._drop()
            return b""

    def close(self) -> None:
        self.reconnect = False
        port, self._port = self._port, None
        if port is not None:
            port.close()


class _LoopEnd(Link):
    def __init__(self, rx, tx, url):
        self._rx, self._tx, self.url = rx, tx, url

    def write(self, data: bytes) -> None:
        self._tx.write(data)

    def read(self, timeout: float) -> bytes:
        self._rx.timeout = timeout
        first = self._rx.read(1)  # blocks up to timeout on pyserial's loop queue
        if not first:
            return b""
        return first + self._rx.read(self._rx.in_waiting)

    def close(self) -> None:
        pass


class LoopPair:
    """Two pyserial ``loop://`` ports back to back: ``a`` writes what ``b`` reads and back."""

    def __init__(self):
        import serial

        self._ab = serial.serial_for_url("loop://", timeout=0)
        self._ba = serial.serial_for_url("loop://", timeout=0)
        self.a = _LoopEnd(self._ba, self._ab, "loop://")
        self.b = _LoopEnd(self._ab, self._ba, "loop://")

    def close(self) -> None:
        self._ab.close()
        self._ba.close()


# --- board-side links -----------------------------------------------------------------------
# TCP keepalive on the board's accepted connections: a peer that vanished without a FIN (power
# lost, cable pulled, a half-open connection) is found in KEEPIDLE + KEEPCNT x KEEPINTVL s,
# and data the peer no longer acknowledges ends the connection after TCP_USER_TIMEOUT.
KEEPALIVE_IDLE_S = 1
KEEPALIVE_INTERVAL_S = 1
KEEPALIVE_COUNT = 3
USER_TIMEOUT_MS = 3000


def set_keepalive(sock: socket.socket) -> None:
    """Keepalive probes (and, on Linux, TCP_USER_TIMEOUT) on an accepted connection; options
    a platform lacks are skipped."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    for name, value in (("TCP_KEEPIDLE", KEEPALIVE_IDLE_S), ("TCP_KEEPINTVL", KEEPALIVE_INTERVAL_S),
                        ("TCP_KEEPCNT", KEEPALIVE_COUNT), ("TCP_USER_TIMEOUT", USER_TIMEOUT_MS)):
        opt = getattr(socket, name, None)
        if opt is not None:
            try:
                sock.setsockopt(socket.IPPROTO_TCP, opt, value)
            except OSError:
                pass


class TcpServerLink(Link):
    """A TCP server for one controller at a time, like the XPort's tunnel."""

    def __init__(self, host: str = "127.0.0.1", port: int = 10001):
        self._server = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._server.bind((host, port))
        except OSError as exc:
            self._server.close()
            if exc.errno == errno.EADDRINUSE:
                raise InputError(f"port {port} on {host} is busy: another server listens there") from None
            if exc.errno in (errno.EACCES, errno.EPERM):
                raise InputError(f"permission denied listening on {host}:{port}") from None
            raise InputError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
        self._server.listen(1)
        self._server.setblocking(False)
        self.host, self.port = self._server.getsockname()[:2]
        self.url = f"socket://{self.host}:{self.port}"
        self._client: socket.socket | None = None
        self.connections = 0

    @property
    def connected(self) -> bool:
        return self._client is not None

    def _drop(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def read(self, timeout: float) -> bytes:
        sock = self._client or self._server
        ready, _, _ = select.select([sock], [], [], timeout)
        if not ready:
            return b""
        if sock is self._server:
            try:
                client, _ = self._server.accept()
            except BlockingIOError:
                return b""
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client.setblocking(False)
            self._client = client
            self.connections += 1
            return b""
        return self._receive(sock)

    def _receive(self, sock) -> bytes:
        """What the controller sent ("" if nothing yet); a closed or broken connection is
        dropped, and the next controller may connect."""
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:
            self._drop()  # the controller went away: wait for the next one
        return data

    def write(self, data: bytes) -> None:
        if self._client is None:
            return
        try:
            self._client.sendall(data)
        except (BlockingIOError, InterruptedError):
            pass  # the controller is not reading: drop telemetry rather than block the loop
        except OSError:
            self._drop()

    def close(self) -> None:
        self._drop()
        self._server.close()


class PtyLink(Link):
    """A pseudo-terminal the emulator owns; ``slave_path`` is what a client opens."""

    def __init__(self):
        import tty

        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # binary frames: no echo, no line editing, no CR/LF mapping
        os.set_blocking(self._master, False)
        self.slave_path = os.ttyname(self._slave)
        self.url = self.slave_path

    def read(self, timeout: float) -> bytes:
        ready, _, _ = select.select([self._master], [], [], timeout)
        if not ready:
            return b""
        try:
            return os.read(self._master, 65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: no process has the slave open (we keep it open; a guard)
            time.sleep(min(timeout, 0.01))
            return b""

    def write(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):
            pass  # nobody reading: the tty buffer is full; telemetry is dropped

    def close(self) -> None:
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


def open_link(url: str, baud: int = DEFAULT_BAUD, reconnect: bool = True) -> SerialLink:
    """The client link for a URL (not ``sim`` or ``loop://``: see :func:`protocols.client.vehicle.connect`)."""
    return SerialLink(url, baud, reconnect=reconnect)


def listen(url: str) -> TcpServerLink:
    """The emulator's server for ``socket://HOST:PORT``."""
    if not url.lower().startswith("socket://"):
        raise InputError(f"--listen takes socket://HOST:PORT, got {url!r}")
    host, port = parse_host_port(url, allow_zero=True)
    return TcpServerLink(host, port)


# --- ground-station links -------------------------------------------------------------------
# A second registry, built like SCHEMES, not entries of it: a board link is a byte stream to
# one board (``read(timeout) -> bytes``, reopened with backoff, ``scheme://`` URLs, a dropped
# link is an error to report), a ground-station link is a non-blocking endpoint that the
# bridge's loop selects on (``read() -> [datagram, ...]``, the peer learnt from the last
# sender, a listener that waits for whoever comes, ``kind:HOST:PORT`` URLs as MAVProxy writes
# them).  In SCHEMES, ``--target udpin:...`` would classify as a board link it cannot open.
@dataclass(frozen=True)
class GcsScheme:
    """One kind of ground-station link (``udpout``, ``udpin``, ``tcpin``): a new kind is one
    registration; :class:`GcsLink` reads its flags, never its name."""

    name: str
    role: str              # what it does, for help texts
    listens: bool          # binds HOST:PORT (PORT 0: any free port); else sends to HOST:PORT
    stream: bool = False   # TCP, one ground station at a time (the newest wins); else datagrams

    @property
    def example(self) -> str:
        return f"{self.name}:HOST:PORT"


GCS_SCHEMES: list[GcsScheme] = []
GCS_HOST = "127.0.0.1"  # an omitted or empty HOST: nothing listens on another interface


def register_gcs_scheme(scheme: GcsScheme) -> GcsScheme:
    if scheme.stream and not scheme.listens:
        raise ValueError(f"{scheme.name}: a stream link that connects out is not implemented")
    GCS_SCHEMES.append(scheme)
    return scheme


for _gcs in (
    GcsScheme("udpout", "send to a ground station listening there", listens=False),
    GcsScheme("udpin", "listen; answer the last sender", listens=True),
    GcsScheme("tcpin", "listen; one ground station at a time", listens=True, stream=True),
):
    register_gcs_scheme(_gcs)


def gcs_schemes(kinds: tuple[str, ...] | None = None) -> list[GcsScheme]:
    """The registered ground-station schemes named in ``kinds`` (all: None), in its order."""
    if kinds is None:
        return list(GCS_SCHEMES)
    by_name = {s.name: s for s in GCS_SCHEMES}
    return [by_name[k] for k in kinds]


def gcs_expected(kinds: tuple[str, ...] | None = None) -> str:
    """'udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT' for the schemes in ``kinds``."""
    examples = [s.example for s in gcs_schemes(kinds)]
    return examples[0] if len(examples) == 1 else ", ".join(examples[:-1]) + " or " + examples[-1]


_GCS_URL = re.compile(r"^(?P<kind>[a-z]+):(?:(?P<host>[A-Za-z0-9_.\-]*):)?(?P<port>[^:]*)$")


def parse_gcs_url(url: str, flag: str = "--gcs", kinds: tuple[str, ...] | None = None,
                  ) -> tuple[str, str, int]:
    """(kind, host, port) of a ground-station URL given to ``flag`` (--gcs: every scheme;
    teleop's --pilot allows fewer ``kinds``); InputError, one line, if malformed.  An omitted
    or empty host is 127.0.0.1; port 0 (listeners only) picks a free port."""
    schemes = {s.name: s for s in gcs_schemes(kinds)}
    m = _GCS_URL.match(url.strip())
    if not m or m.group("kind") not in schemes:
        raise InputError(f"malformed {flag} {url!r}: expected {gcs_expected(kinds)}")
    scheme, host, port_text = schemes[m.group("kind")], m.group("host") or GCS_HOST, m.group("port")
    lowest = 0 if scheme.listens else 1
    if not port_text.isdigit() or not lowest <= int(port_text) <= 65535:
        raise InputError(f"malformed {flag} {url!r}: port must be {lowest}-65535, "
                         f"got {port_text!r}")
    return scheme.name, host, int(port_text)


_TIMEVAL = struct.Struct("@ll")  # struct timeval: the SO_TIMESTAMP receive time
# Python's socket module does not name it; Linux's value (asm-generic and x86, arm, mips,
# sparc alike; parisc differs and falls back to the reading time)
SO_TIMESTAMP = getattr(socket, "SO_TIMESTAMP",
                       29 if sys.platform.startswith("linux") and os.uname().machine[:6] != "parisc"
                       else None)


class GcsLink:
    """Datagrams or a TCP stream to one ground station; non-blocking.  ``flag`` names the
    option in error lines, ``kinds`` the schemes it allows; ``timestamps``: the kernel stamps
    each datagram on arrival (SO_TIMESTAMP, :meth:`read_stamped`), so a frame's age is known
    even when the loop read it late."""

    def __init__(self, url: str, flag: str = "--gcs", kinds: tuple[str, ...] | None = None,
                 timestamps: bool = False):
        self.url = url
        self.kind, host, self.port = parse_gcs_url(url, flag, kinds)
        self.scheme = next(s for s in GCS_SCHEMES if s.name == self.kind)
        try:
            self.addr = socket.gethostbyname(host)
        except (socket.gaierror, UnicodeError):
            raise InputError(f"unknown host {host!r} in {flag} {url}") from None
        self.peer: tuple[str, int] | None = None
        self._client: socket.socket | None = None
        self.sock = socket.socket(socket.AF_INET,
                                  socket.SOCK_STREAM if self.scheme.stream else socket.SOCK_DGRAM)
        try:
            if self.scheme.stream:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if self.scheme.listens:
                self.sock.bind((self.addr, self.port))
            else:
                # answer on loopback only when the ground station is on loopback
                self.sock.bind(("127.0.0.1" if self.addr.startswith("127.") else "", 0))
                self.peer = (self.addr, self.port)
            if self.scheme.stream:
                self.sock.listen(1)
        except OSError as exc:
            self.sock.close()
            raise InputError(f"cannot open {flag} {url}: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self._timestamps = False
        if timestamps and SO_TIMESTAMP is not None and not self.scheme.stream:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMP, 1)
                self._timestamps = True
            except OSError:  # without it a frame is as old as its reading
                pass

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    @property
    def where(self) -> str:
        """kind:ADDRESS:PORT with the host resolved and a listener's port 0 made the real one."""
        return f"{self.kind}:{self.addr}:{self.local_port if self.scheme.listens else self.port}"

    def fds(self) -> list[socket.socket]:
        return [self.sock] + ([self._client] if self._client is not None else [])

    def read(self) -> list[bytes]:
        return [data for data, _ in self.read_stamped()]

    def read_stamped(self) -> list[tuple[bytes, float | None]]:
        """What has arrived, with the kernel's receive time of each datagram (None: not known)."""
        return self._read_stream() if self.scheme.stream else self._read_datagrams()

    def _read_stream(self) -> list[tuple[bytes, float | None]]:
        try:
            client, _ = self.sock.accept()
            if self._client is not None:
                self._client.close()  # the newest GCS wins, as a serial port would
            client.setblocking(False)
            self._client = client
        except (BlockingIOError, InterruptedError):
            pass
        if self._client is None:
            return []
        try:
            data = self._client.recv(65536)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data = b""
        if not data:
            self._client.close()
            self._client = None
            return []
        return [(data, None)]

    def _read_datagrams(self) -> list[tuple[bytes, float | None]]:
        out: list[tuple[bytes, float | None]] = []
        for _ in range(256):  # bounded: a flood must not starve the physics
            try:
                if self._timestamps:
                    data, ancillary, _, addr = self.sock.recvmsg(65536, socket.CMSG_SPACE(16))
                else:
                    data, addr = self.sock.recvfrom(65536)
                    ancillary = []
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable from an earlier send: nobody listening yet
                continue
            received = None
            for level, kind, payload in ancillary:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMP:
                    seconds, micros = _TIMEVAL.unpack_from(payload)
                    received = seconds + micros * 1e-6
            if self.scheme.listens:
                self.peer = addr
            out.append((data, received))
        return out

    def write(self, data: bytes) -> None:
        try:
            if self.scheme.stream:
                if self._client is not None:
                    self._client.send(data)  # a stalled GCS loses frames, never the loop
            elif self.peer is not None:
                self.sock.sendto(data, self.peer)
        except (BlockingIOError, InterruptedError, OSError):
            pass

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        self.sock.close()


def tcp_exchange(url: str, payload: bytes, seconds: float) -> tuple[bytes, bool, float]:
    """A second TCP connection to ``socket://HOST:PORT``: send ``payload``, read what comes
    back for up to ``seconds`` or until the peer closes; (bytes, closed, seconds until the
    close or the end).  ``board conformance``'s busy check (a board serves one controller)."""
    host, port = parse_host_port(url)
    conn = socket.create_connection((host, port), timeout=2.0)
    t0 = time.monotonic()
    data, closed = b"", False
    try:
        conn.sendall(payload)
        conn.settimeout(0.2)
        while time.monotonic() - t0 < seconds:
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                closed = True
                break
            if not chunk:
                closed = True
                break
            data += chunk
    finally:
        conn.close()
    return data, closed, time.monotonic() - t0
