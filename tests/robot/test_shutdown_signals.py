"""protocols.client.shutdown: the one "neutral, then exit" signal helper the board and every client
use -- a signal only requests the stop, the handlers before it are back afterwards, off the
main thread it installs nothing and says so, an ignored signal stays ignored."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from protocols.client.shutdown import ending_signals, interrupt, stop_on_signals


def _deliver(sig, until, timeout=2.0):
    """Send ``sig`` to this process and let the main thread run its handler."""
    os.kill(os.getpid(), sig)
    deadline = time.monotonic() + timeout
    while not until() and time.monotonic() < deadline:
        time.sleep(0.001)  # handlers run between bytecodes of the main thread


@pytest.fixture
def sentinels():
    """A recording handler on SIGTERM and SIGHUP beforehand, the originals put back after."""
    seen = []

    def before(signum, frame):
        seen.append(("before", signum))

    saved = {s: signal.signal(s, before) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield before, seen
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


def test_a_signal_requests_the_stop_and_the_old_handlers_come_back(sentinels):
    before, seen = sentinels
    asked = []
    with stop_on_signals(asked.append) as handled:
        assert handled.signals == ("SIGTERM", "SIGHUP") and handled.skipped is None
        _deliver(signal.SIGTERM, lambda: asked)
        _deliver(signal.SIGHUP, lambda: len(asked) == 2)
    assert asked == ["SIGTERM", "SIGHUP"] and seen == []
    assert signal.getsignal(signal.SIGTERM) is before and signal.getsignal(signal.SIGHUP) is before
    _deliver(signal.SIGTERM, lambda: seen)  # the old handler answers again
    assert seen == [("before", signal.SIGTERM)] and asked == ["SIGTERM", "SIGHUP"]


def test_the_handlers_come_back_when_the_block_raises(sentinels):
    before, _ = sentinels
    with pytest.raises(RuntimeError), stop_on_signals(lambda name: None, (signal.SIGTERM,)):
        assert signal.getsignal(signal.SIGTERM) is not before
        raise RuntimeError("the loop failed")
    assert signal.getsignal(signal.SIGTERM) is before


def test_off_the_main_thread_it_installs_nothing_and_says_so(sentinels):
    before, _ = sentinels
    out = {}

    def worker():
        with stop_on_signals(lambda name: None) as handled:
            out["handled"] = handled
            out["inside"] = signal.getsignal(signal.SIGTERM)

    t = threading.Thread(target=worker)
    t.start()
    t.join(5)
    assert out["handled"].signals == () and "not the main thread" in out["handled"].skipped
    assert out["inside"] is before and signal.getsignal(signal.SIGTERM) is before


def test_an_ignored_signal_stays_ignored():
    saved = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as under nohup
    try:
        with stop_on_signals(lambda name: None) as handled:
            assert "SIGHUP" not in handled.signals
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        assert signal.SIGHUP not in ending_signals()
    finally:
        signal.signal(signal.SIGHUP, saved)


def test_the_boards_set_is_every_ending_signal():
    sigs = set(ending_signals())
    assert {signal.SIGTERM, signal.SIGINT, signal.SIGQUIT, signal.SIGUSR1} <= sigs
    assert not sigs & {signal.SIGCHLD, signal.SIGWINCH, signal.SIGSEGV, signal.SIGKILL,
                       signal.SIGPIPE}  # SIGPIPE: Python ignores it


def test_interrupt_turns_a_signal_into_ctrl_c(sentinels):
    with pytest.raises(KeyboardInterrupt, match="SIGTERM"), stop_on_signals(interrupt):
        _deliver(signal.SIGTERM, lambda: False, timeout=2.0)


# --- the bench tools on a signal: every servo at neutral, like Ctrl-C -----------------------------
@pytest.mark.parametrize("tool, sig", [("calibrate", signal.SIGTERM), ("servo-test", signal.SIGHUP)])
def test_a_bench_tool_ends_at_neutral_on_a_signal(tool, sig, tmp_path):
    import subprocess
    import sys

    from tests.support.fakes import MaestroPty

    far = MaestroPty().start()
    try:
        args = (["--out", str(tmp_path / "servos.toml")] if tool == "calibrate" else
                ["--ray", "right.r1", "--amplitude", "5", "--period", "1", "--cycles", "100"])
        proc = subprocess.Popen([sys.executable, "-m", "squidctl", "board", tool, "--servos",
                                 f"maestro:{far.path}", *args], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            if tool == "calibrate":
                proc.stdin.write("++\n++\n")  # right.r1 to 1550 µs, then the prompt waits
                proc.stdin.flush()

            def moved():
                with far.lock:
                    return abs(far.targets.get((12, 0), 6000) - 6000) >= 100  # >= 25 µs off
            deadline = time.monotonic() + 20
            while not moved() and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.01)
            assert moved(), "the servo never moved"
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
        with far.lock:
            last = dict(far.targets)
    finally:
        far.close()
    assert proc.returncode == 130 and "squidctl: aborted" in err and "Traceback" not in err
    assert len(last) == 38 and all(q == 6000 for q in last.values())  # all at 1500 µs
