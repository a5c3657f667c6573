"""``board servo-test`` and ``board calibrate`` on a Maestro's far side (a pty decoding the
Pololu bytes): one servo moves, slowly and within its calibration, the rest hold neutral;
calibrate writes the file the builder set."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from protocols.board.servos.calibration import Calibration
from tests.support.fakes import MaestroPty

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _squidctl(*args, input=None, timeout=60):
    return subprocess.run([sys.executable, "-m", "squidctl", *args], cwd=ROOT, input=input,
                          capture_output=True, text=True, timeout=timeout)


def test_servo_test_moves_one_ray_slowly_and_the_rest_hold_neutral():
    far = MaestroPty().start()
    try:
        r = _squidctl("board", "servo-test", "--servos", f"maestro:{far.path}", "--ray", "3",
                      "--amplitude", "5", "--period", "0.4", "--format", "json")
        assert r.returncode == 0, r.stderr
        report = json.loads(r.stdout)
        with far.lock:
            log = list(far.log)
    finally:
        far.close()
    names = [o["output"] for o in report["outputs"]]
    assert names == ["right.r3", "left.r3"]  # ray 3 of both fins, one after the other
    for o in report["outputs"]:
        assert o["lowest"] == pytest.approx(1450.0, abs=0.5) and o["highest"] == pytest.approx(1550.0, abs=0.5)
    moving = set()
    prev = None
    for _, dev, first, values in log:
        for k, q in enumerate(values):
            out = (0 if dev == 12 else 24) + first + k
            if abs(q / 4 - 1500.0) > 0.25:
                moving.add(out)
            if out == 2 and prev is not None:
                # 50 Hz updates of a 5° sine at 0.4 s: at most 2π·5/0.4·0.02 = 1.6° a step
                assert abs(q / 4 - prev) <= 16.0
            if out == 2:
                prev = q / 4
    assert moving == {2, 19}  # right.r3 and left.r3 only
    last = {((0 if dev == 12 else 24) + first + k): q for _, dev, first, values in log
            for k, q in enumerate(values)}
    assert all(q == 6000 for q in last.values())  # everything back at 1500 µs


@pytest.mark.parametrize("args, words", [
    (["--amplitude", "45"], "--amplitude must be in"),
    (["--amplitude", "30", "--period", "0.5"], "lengthen --period"),
    (["--ray", "r18"], "--ray 'r18'"),
])
def test_servo_test_refuses_unsafe_sweeps_in_one_line(args, words):
    r = _squidctl("board", "servo-test", "--servos", "sim", *args)
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr


def test_calibrate_sets_neutral_direction_and_stops_and_writes_the_file(tmp_path):
    far = MaestroPty().start()
    out = tmp_path / "servos.toml"
    # right.r1: 3 small steps up, neutral here, reverse; stop up by one large step, max;
    # next servo (right.r2): two small steps down, min
    keys = "\n".join(["+", "+", "+", "n", "r", "++", "max", "next", "-", "-", "min", "save",
                      "quit"]) + "\n"
    try:
        r = _squidctl("board", "calibrate", "--servos", f"maestro:{far.path}", "--out", str(out),
                      input=keys)
        assert r.returncode == 0, r.stderr
        with far.lock:
            final = dict(far.targets)
    finally:
        far.close()
    cal = Calibration.load(out)
    r1, r2 = cal.outputs[0], cal.outputs[1]
    assert (r1.neutral, r1.direction, r1.max, r1.min) == (1515.0, -1, 1540.0, 600.0)
    assert (r2.neutral, r2.min, r2.max) == (1500.0, 1490.0, 2400.0)
    assert cal.outputs[2:] == Calibration.default().outputs[2:]
    assert all(q == 6000 for q in final.values())  # every servo back to 1500 µs at the end


def test_calibrate_quit_without_saving_writes_nothing(tmp_path):
    out = tmp_path / "servos.toml"
    r = _squidctl("board", "calibrate", "--servos", "sim", "--out", str(out), input="+\nquit\n")
    assert r.returncode == 0 and not out.exists() and "not written" in r.stderr
