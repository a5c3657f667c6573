"""The conformance suite passes against ``board emulate`` (signed and unsigned) and against
``board serve --servos sim``, and fails -- naming the check -- against a board whose failsafe
is disabled by a test-only switch (a subclass here, never a flag of the product)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from protocols.board.emulator import BoardEmulator
from protocols.client.conformance import run
from protocols.links.board_server import SessionServerLink
from protocols.wire import codec

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
KEY = bytes(range(32))


class NoFailsafeEmulator(BoardEmulator):
    """TEST ONLY: the watchdog never trips (what a firmware port that forgot it does)."""

    def watchdog(self, now):
        pass


class HeartbeatOnlyWatchdogEmulator(BoardEmulator):
    """TEST ONLY: no COMMAND_TIMEOUT -- it waves on as long as heartbeats come (the check
    that silences both together passed it)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.command_timeout_s = 1e9


class _StuckEncoder(codec.Encoder):
    def frame(self, msg_id, payload):
        self.seq = 7  # every frame the same number
        return super().frame(msg_id, payload)


class StuckSequenceEmulator(BoardEmulator):
    """TEST ONLY: its sequence number never advances (a loss counter sees no gap in it)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.encoder.__class__ = _StuckEncoder


class FixedWatchdogEmulator(BoardEmulator):
    """TEST ONLY: the old fixed 0.35 s threshold, not derived from its slower servos
    (400°/s: 0.225 s from 90°) -- flat in time from the 45° wave, late from full deflection."""

    def __init__(self, link, **kw):
        from sim.model.params import load_preset

        super().__init__(link, params=load_preset().replace(servo_rate_deg_s=400.0), **kw)
        self.command_timeout_s = self.heartbeat_timeout_s = 0.35


def _table(checks):
    return "\n".join(f"{c.result:5} {c.name}: {c.figure} {c.detail}" for c in checks)


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_passes_against_the_emulator(signed):
    from protocols.wire import codec

    link = SessionServerLink("127.0.0.1", 0)
    emu = BoardEmulator(link, physics=True, signing=codec.Signing(KEY) if signed else None)
    emu.warm_up()
    emu.start()
    try:
        checks = run(link.url, KEY if signed else None)
    finally:
        emu.stop()
        link.close()
    print(_table(checks))
    failed = [c.name for c in checks if c.passed is False]
    assert not failed, _table(checks)
    skipped = {c.name for c in checks if c.passed is None}
    assert skipped == (set() if signed else {"signing: unsigned refused", "signing: wrong key refused",
                                            "signing: replay refused"})
    assert len(checks) == 25


def test_passes_against_board_serve_with_the_sim_driver():
    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver

    link = SessionServerLink("127.0.0.1", 0)
    driver = SimDriver(Calibration.default())
    runtime = BoardRuntime(link, driver, rate_hz=50.0).start()
    try:
        checks = run(link.url)
    finally:
        runtime.stop()
        link.close()
    print(_table(checks))
    failed = [c.name for c in checks if c.passed is False]
    assert not failed, _table(checks)
    assert next(c for c in checks if c.name == "SQUID_SIM_STEP").figure == "no reply"
    # the servos saw the wave and ended at neutral
    assert driver.writes > 100 and (driver.last == 1500.0).all()


def _conformance_cli(board_cls):
    link = SessionServerLink("127.0.0.1", 0)
    emu = board_cls(link, physics=False)
    emu.start()
    try:
        r = subprocess.run([sys.executable, "-m", "squidctl", "board", "conformance", "--target",
                            link.url, "--format", "json"], cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
    finally:
        emu.stop()
        link.close()
    assert r.returncode == 1, r.stderr
    report = json.loads(r.stdout)
    assert report["passed"] is False
    failed = [c for c in report["checks"] if c["result"] == "FAIL"]
    print(json.dumps(failed, indent=1))
    return failed


def test_fails_naming_the_check_against_a_board_without_failsafe():
    failed = _conformance_cli(NoFailsafeEmulator)
    assert [c["check"] for c in failed] == ["failsafe: fins flat ≤ 0.5 s",
                                            "failsafe: COMMAND_TIMEOUT on heartbeats alone",
                                            "failsafe: flat ≤ 0.5 s from full deflection"]
    assert all("never flat" in c["figure"] for c in failed)


@pytest.mark.parametrize("board_cls, check, words", [
    (HeartbeatOnlyWatchdogEmulator, "failsafe: COMMAND_TIMEOUT on heartbeats alone", "never flat"),
    (StuckSequenceEmulator, "sequence number advances", "repeated or backward"),
    (FixedWatchdogEmulator, "failsafe: flat ≤ 0.5 s from full deflection", "max ray"),
], ids=["no-command-timeout", "stuck-sequence", "fixed-watchdog"])
def test_fails_naming_the_check_against_a_broken_board(board_cls, check, words):
    failed = _conformance_cli(board_cls)
    assert [c["check"] for c in failed] == [check]
    assert words in failed[0]["figure"] + failed[0]["detail"]
