"""Calibration: the documented default, the TOML file, and the board core never commanding
a servo beyond its calibrated hard limits."""

from __future__ import annotations

import numpy as np
import pytest

from protocols.board.servos.calibration import OUTPUT_NAMES, Calibration, index_of
from protocols.wire import codec
from protocols.wire import messages as m
from sim.core.errors import InputError


def test_the_documented_default():
    cal = Calibration.default()
    assert list(cal.channels) == list(range(38))
    assert OUTPUT_NAMES[0] == "right.r1" and OUTPUT_NAMES[16] == "right.r17"
    assert OUTPUT_NAMES[17] == "left.r1" and OUTPUT_NAMES[33] == "left.r17"
    assert OUTPUT_NAMES[34:36] == ("caudal.upper", "caudal.lower")
    assert OUTPUT_NAMES[36:] == ("ballast.fore", "ballast.aft")
    out = cal.to_outputs(np.full(36, 10.0), np.array([5.0, -5.0]))
    assert np.all(out[:36] == 1600.0) and list(out[36:]) == [1550.0, 1450.0]  # 1500 + 10/deg
    lo, hi = cal.angle_limits()
    assert np.allclose(lo, -90.0) and np.allclose(hi, 90.0)
    pos = Calibration.default("position")
    assert pos.to_outputs(np.zeros(36), np.zeros(2))[0] == 2048.0
    assert pos.to_outputs(np.full(36, 90.0), np.zeros(2))[0] == pytest.approx(3072.0)


def test_file_round_trip_and_partial_file(tmp_path):
    cal = Calibration.default().with_output(index_of("left.r3"), direction=-1, neutral=1520.0,
                                            min=700.0, max=2300.0)
    path = tmp_path / "servos.toml"
    cal.save(path)
    back = Calibration.load(path)
    assert back.outputs == cal.outputs
    # a file naming only one servo keeps the default for the other 37
    path.write_text('units = "us"\n[servo."right.r1"]\nneutral = 1490.0\n')
    part = Calibration.load(path)
    assert part.outputs[0].neutral == 1490.0 and part.outputs[1:] == Calibration.default().outputs[1:]


@pytest.mark.parametrize("text, message", [
    ('[servo."right.r1"]\nchannel = 1\n', "channel 1 is used by right.r1 and right.r2"),
    ('[servo."right.r18"]\nneutral = 1500.0\n', "unknown output 'right.r18'"),
    ('[servo."left.r1"]\ndirection = 2\n', "direction must be 1 or -1"),
    ('[servo."left.r1"]\nneutral = 3000.0\n', "outside min..max"),
    ('[servo."left.r1"]\ngain = 3.0\n', "unknown keys gain"),
    ('units = "position"\n', "the driver needs 'us'"),
    ("not toml [", "not valid TOML"),
])
def test_bad_files_are_one_line(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        Calibration.load(path, units="us")


def test_binary_file_is_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(InputError, match="not a UTF-8"):
        Calibration.load(path)


def test_core_never_commands_beyond_the_calibration():
    """right.r9 may go only to +20° / −30° (hard stops at 1700 / 1200 µs, reversed): a 60°
    wave drives it to its stops and no further, and says RANGE_CLIPPED."""
    from protocols.board.core import BoardCore
    from protocols.board.servos.base import CalibratedSink
    from protocols.board.servos.sim import SimDriver
    from tests.support.boards import Sink

    i = index_of("right.r9")
    cal = Calibration.default().with_output(i, direction=-1, min=1300.0, max=1800.0)
    lo, hi = cal.angle_limits()
    assert (lo[i], hi[i]) == (-30.0, 20.0)
    driver = SimDriver(cal).open()
    core = BoardCore(Sink(), sink=CalibratedSink(driver), angle_limits=cal.angle_limits(),
                     piston_limits=cal.piston_limits())
    enc = codec.Encoder()
    for r in core.parser.feed(enc.encode(m.Heartbeat()) + enc.encode(m.ArmDisarm(True))
                              + enc.encode(m.FinWaveSet(1.0, 60.0, 0.0, 1.0, 1.0, 60.0, 0.0, 1.0))):
        core.handle(r, 0.0)
    seen = []
    for _ in range(200):
        core.tick()
        seen.append(driver.last.copy())
    seen = np.array(seen)
    assert seen[:, i].min() >= 1300.0 - 1e-9 and seen[:, i].max() <= 1800.0 + 1e-9
    assert seen[:, i].min() == pytest.approx(1300.0) and seen[:, i].max() == pytest.approx(1800.0)
    assert np.abs(seen[:, 0] - 1500.0).max() > 400.0  # right.r1 swings free (Θ(root) = 42°)
    assert m.Fault.RANGE_CLIPPED in core.status(0.0).faults
    # every output always inside its hard limits
    assert np.all(seen >= cal.min - 1e-9) and np.all(seen <= cal.max + 1e-9)


def test_limits_without_the_flat_fin_are_refused():
    """The board must always be able to go flat (0°): limits that exclude it are refused."""
    from protocols.board.core import BoardCore
    from tests.support.boards import Sink

    with pytest.raises(InputError, match="does not contain 0°"):
        BoardCore(Sink(), angle_limits=(np.full(36, 10.0), np.full(36, 90.0)))


@pytest.mark.parametrize("units, low, high", [("us", 499.0, 2400.0), ("us", 600.0, 2501.0),
                                              ("position", -1.0, 3072.0),
                                              ("position", 1024.0, 4096.0)])
def test_stops_beyond_what_the_hardware_takes_are_refused(units, low, high):
    """issue 24, item 6: min = -5000, max = 99999 µs was accepted and servo-test commanded
    -5000..16 500 µs."""
    with pytest.raises(InputError, match="outside"):
        Calibration.default(units).with_output(0, min=low, max=high)
    edge = {"us": (500.0, 2500.0), "position": (0.0, 4095.0)}[units]
    assert Calibration.default(units).with_output(0, min=edge[0], max=edge[1]).min[0] == edge[0]


# --- board calibrate's dialogue (protocols.board.servos.tools.CalibrationDialog) -----------------------
def _dialog(tmp_path, order=(0, 1)):
    from protocols.board.servos.sim import SimDriver
    from protocols.board.servos.tools import CalibrationDialog

    driver = SimDriver(Calibration.default()).open()
    return driver, CalibrationDialog(driver, list(order), tmp_path / "servos.toml")


def _script(keys):
    lines = iter(keys)

    def read_key():
        try:
            return next(lines)
        except StopIteration:
            raise EOFError from None
    return read_key


def test_scripted_keys_write_the_calibration_the_cli_wrote(tmp_path):
    """The keys tests/robot/test_bench_tools.py types into `board calibrate`, straight into
    the dialogue: the same file, every servo back at neutral, what the builder was shown."""
    driver, dialog = _dialog(tmp_path)
    keys = ["+", "+", "+", "n", "r", "++", "max", "next", "-", "-", "min", "next", "save", "quit"]
    shown, said = [], []
    saved = dialog.run(_script(keys), lambda s: shown.append((s.name, s.position)),
                       lambda text, refused: said.append((text, refused)))
    assert saved and dialog.done
    cal = Calibration.load(tmp_path / "servos.toml")
    r1, r2 = cal.outputs[0], cal.outputs[1]
    assert (r1.neutral, r1.direction, r1.max, r1.min) == (1515.0, -1, 1540.0, 600.0)
    assert (r2.neutral, r2.min, r2.max) == (1500.0, 1490.0, 2400.0)
    assert cal.outputs[2:] == Calibration.default().outputs[2:]
    assert np.all(driver.last == 1500.0)  # every servo at neutral at the end
    assert shown[0] == ("right.r1", 1500.0) and shown[3] == ("right.r1", 1515.0)
    assert shown[8] == ("right.r2", 1500.0) and len(shown) == len(keys)
    assert said == [("last output; 'save' to write the file", False),
                    (f"written {tmp_path / 'servos.toml'}", False)]


def test_refused_steps_and_unknown_keys_are_said_and_the_dialogue_goes_on(tmp_path):
    driver, dialog = _dialog(tmp_path, order=[0])
    said = []
    # 25 µs steps: the 41st would pass 2500 µs, the most a servo signal may be
    keys = ["++"] * 41 + ["nonsense", "--", "min", "max", "quit"]
    saved = dialog.run(_script(keys), lambda s: None, lambda t, r: said.append((t, r)))
    assert not saved and not (tmp_path / "servos.toml").exists()
    assert said == [("2525 is beyond what a servo signal may be (500..2500)", True),
                    ("unknown key 'nonsense'", False),
                    ("min must be at or below the neutral", True)]
    assert dialog.session.cal.outputs[0].max == 2475.0  # the stop where the servo was
    assert np.all(driver.last == 1500.0)


def test_the_end_of_input_quits_and_an_interrupt_still_ends_at_neutral(tmp_path):
    driver, dialog = _dialog(tmp_path)
    assert dialog.run(_script(["++", "++"]), lambda s: None, lambda t, r: None) is False
    assert np.all(driver.last == 1500.0)

    driver, dialog = _dialog(tmp_path)
    keys = iter(["++", "++"])

    def read_key():  # a signal turned into Ctrl-C (protocols.client.shutdown.interrupt) mid-prompt
        key = next(keys, None)
        if key is None:
            raise KeyboardInterrupt("SIGTERM")
        return key

    with pytest.raises(KeyboardInterrupt):
        dialog.run(read_key, lambda s: None, lambda t, r: None)
    assert dialog.session.position == 1550.0 and np.all(driver.last == 1500.0)
