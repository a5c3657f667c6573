"""The conformance suite passes against ``board emulate`` (signed and unsigned) and against
``board serve --servos sim``, and fails -- naming the check -- against a board whose failsafe
is disabled by a test-only switch (a subclass here, never a flag of the product)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from protocols.board.link import SessionServerLink
from protocols.conformance import run
from protocols.emulator import BoardEmulator

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
KEY = bytes(range(32))


class NoFailsafeEmulator(BoardEmulator):
    """TEST ONLY: the watchdog never trips (what a firmware port that forgot it does)."""

    def watchdog(self, now):
        pass


def _table(checks):
    return "\n".join(f"{c.result:5} {c.name}: {c.figure} {c.detail}" for c in checks)


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_passes_against_the_emulator(signed):
    from protocols import codec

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
    assert len(checks) == 22


def test_passes_against_board_serve_with_the_sim_driver():
    from protocols.board.runtime import BoardRuntime
    from protocols.servos.calibration import Calibration
    from protocols.servos.sim import SimDriver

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


def test_fails_naming_the_check_against_a_board_without_failsafe():
    link = SessionServerLink("127.0.0.1", 0)
    emu = NoFailsafeEmulator(link, physics=False)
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
    failed = [c for c in report["checks"] if c["result"] == "FAIL"]
    print(json.dumps(failed, indent=1))
    assert [c["check"] for c in failed] == ["failsafe: fins flat ≤ 0.5 s"]
    assert "never flat" in failed[0]["figure"]
    assert report["passed"] is False
