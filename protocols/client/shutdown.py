"""Neutral, then exit: the one way a process that can move a fin turns a signal into an
orderly stop -- the board (``board emulate``, ``board serve``) and its clients (``teleop``,
``mavlink serve``, the bench tools).

:func:`stop_on_signals` installs a handler that only *requests* the stop (the caller's
``request_stop(signal name)``: a flag its loop reads, so the loop's own ``finally`` puts the
servos at neutral, disarms, prints its summary and closes), and puts the previous handlers
back when the block ends.  Python runs signal handlers on the main thread only and refuses to
install one from another thread, so off the main thread (an embedded use, a test's worker)
it installs nothing and says so in what it yields.

``request_stop`` runs inside a signal handler, between two bytecodes of the main thread:
it must not take a lock the main thread may hold (a ``threading.Event.set`` there deadlocked
``board serve``: ``protocols.board.runtime.BoardRuntime.request_stop``).  A tool that blocks
in a read or a sleep rather than polling a flag passes :func:`interrupt` instead: the signal
then acts as Ctrl-C does, and the tool's ``finally`` writes neutral.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

# What a terminal's or a service manager's end sends: SIGTERM (systemd, a test harness,
# `kill`), SIGHUP (a closed terminal, an ssh session gone).  SIGINT is Ctrl-C, which most
# callers leave to Python's KeyboardInterrupt; one that wants it adds it.
DEFAULT_SIGNALS = (signal.SIGTERM, signal.SIGHUP)

# Every signal that ends the process by default and can be caught, less the ones a fault
# raises (SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT, SIGSYS, SIGTRAP: the interpreter is
# in no state to run the stop then) and the ones ignored now (SIGPIPE, which Python ignores
# so that a write to a closed socket is an error, not a death; SIGHUP under nohup) --
# SIGHUP (a closed terminal, an ssh session gone), SIGTERM (systemd), SIGINT, SIGQUIT,
# SIGUSR1/2, SIGALRM, SIGXCPU, SIGXFSZ, the real-time signals...: each is a stop, servos to
# neutral first, then exit.
_NOT_ENDING = {"SIGCHLD", "SIGCONT", "SIGSTOP", "SIGTSTP", "SIGTTIN", "SIGTTOU", "SIGURG",
               "SIGWINCH", "SIGKILL", "SIGSEGV", "SIGBUS", "SIGFPE", "SIGILL", "SIGABRT",
               "SIGSYS", "SIGTRAP", "SIGIOT"}


def signal_name(sig: int) -> str:
    try:
        return signal.Signals(sig).name
    except ValueError:  # a real-time signal without a name of its own
        return f"SIGRT{sig}"


def ending_signals() -> list[int]:
    """Every signal that would end this process and can be caught (the board's set: no
    signal may leave the servos at their last pose)."""
    out = []
    for sig in sorted(signal.valid_signals()):
        if signal_name(sig) in _NOT_ENDING:
            continue
        try:
            if signal.getsignal(sig) is signal.SIG_IGN:
                continue
        except (OSError, ValueError):
            continue
        out.append(sig)
    return out


@dataclass(frozen=True)
class Handled:
    """What :func:`stop_on_signals` did: the signals it handles, or why it handles none."""

    signals: tuple[str, ...]
    skipped: str | None = None  # e.g. "not the main thread: no signal handlers installed"


def interrupt(signame: str) -> None:
    """A ``request_stop`` for a tool that blocks (a prompt, a sweep): raise Ctrl-C's
    KeyboardInterrupt, so the read or sleep ends and the tool's ``finally`` runs."""
    raise KeyboardInterrupt(signame)


@contextmanager
def stop_on_signals(request_stop: Callable[[str], None],
                    signals: Iterable[int] | None = None) -> Iterator[Handled]:
    """Within the block, each of ``signals`` (default :data:`DEFAULT_SIGNALS`) calls
    ``request_stop(name)``; on leaving it, the handlers it replaced are back.  A signal the
    process ignores (nohup's SIGHUP) stays ignored; one the platform will not let Python
    handle is left out.  Off the main thread nothing is installed and :class:`Handled` says
    so."""
    if threading.current_thread() is not threading.main_thread():
        yield Handled((), "not the main thread: no signal handlers installed (Python runs "
                          "them on the main thread only)")
        return

    def handler(signum, frame):
        request_stop(signal_name(signum))

    previous: dict[int, object] = {}
    try:
        for sig in DEFAULT_SIGNALS if signals is None else signals:
            try:
                if signal.getsignal(sig) is signal.SIG_IGN:
                    continue
                previous[sig] = signal.signal(sig, handler)
            except (OSError, ValueError, RuntimeError):  # SIGKILL-like, or reserved
                continue
        yield Handled(tuple(signal_name(s) for s in previous))
    finally:
        for sig, old in previous.items():
            # None: a handler installed outside Python, which cannot be put back; the
            # default is the nearest to what the process had
            signal.signal(sig, signal.SIG_DFL if old is None else old)
