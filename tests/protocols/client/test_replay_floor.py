"""The signing replay guard kept on disk (issue 25, item 1): after a restart no frame at or
below the newest one ever accepted is accepted; the file is written atomically, at most a
few times a second, and always ahead of every frame accepted (a crash at any moment leaves
a floor no accepted frame is above)."""

from __future__ import annotations

import json

import pytest

from protocols.wire import codec
from protocols.wire import messages as m
from sim.core.errors import InputError

KEY = bytes(range(32))


def _board_parser(signing):
    return codec.Parser(signing=signing, ids=set(codec.CONTROLLER_IDS), system_id=1)


def test_a_recorded_session_is_refused_after_a_restart_and_fresh_frames_are_not(tmp_path):
    state = codec.ReplayFloor.for_key(tmp_path, KEY)
    board = _board_parser(codec.Signing(KEY, state=state))
    controller = codec.Encoder(signing=codec.Signing(KEY))
    recording = b"".join(controller.encode(x) for x in
                         (m.Heartbeat(), m.ArmDisarm(True), m.FinWaveSet(1.0, 45.0, 0.0, 1.0,
                                                                          1.0, 45.0, 0.0, 1.0)))
    assert len(board.feed(recording)) == 3  # accepted the first time
    on_disk = json.loads(state.path.read_text())["floor"]
    assert on_disk >= controller.signing._timestamp  # ahead of every accepted frame
    assert not list(tmp_path.glob("*.tmp"))       # the rename happened: no half-written file
    # the board restarts (a new process: a new Signing from the same directory)
    restarted = codec.Signing(KEY, state=codec.ReplayFloor.for_key(tmp_path, KEY))
    parser = _board_parser(restarted)
    assert parser.feed(recording) == []            # every frame of the recording refused
    assert parser.stats.bad_signature == 3
    # the legitimate controller goes on (its clock is past the floor once the lead is over)
    controller.signing._timestamp = on_disk
    assert [r.msg for r in parser.feed(controller.encode(m.ArmDisarm(True)))] == [m.ArmDisarm(True)]


def test_another_key_has_another_file(tmp_path):
    a = codec.ReplayFloor.for_key(tmp_path, KEY)
    b = codec.ReplayFloor.for_key(tmp_path, bytes(32))
    assert a.path != b.path and a.path.parent == b.path.parent == tmp_path


def test_writes_are_rate_limited_and_never_behind_an_accepted_frame(tmp_path):
    t = [0.0]
    state = codec.ReplayFloor(tmp_path / "floor.json", lead_s=1.0, min_interval_s=0.25,
                              clock=lambda: t[0])
    signing = codec.Signing(KEY, state=state)
    parser = _board_parser(signing)
    enc = codec.Encoder(signing=codec.Signing(KEY))
    base = enc.signing.next_timestamp() + 100_000_000  # ahead of the wall clock: ours to set
    accepted = 0
    for k in range(400):  # 20 s of a 20 Hz stream on the controller's clock
        t[0] = k * 0.05
        enc.signing._timestamp = base + int(k * 0.05 * 100_000) - 1
        if parser.feed(enc.encode(m.Heartbeat())):
            accepted += 1
            floor = json.loads(state.path.read_text())["floor"]
            assert floor >= enc.signing._timestamp  # what was accepted is under the floor
    assert accepted == 400
    assert 10 <= state.writes <= 22  # ~1 a second (the lead), not 20 a second
    # a key holder jumping ahead faster than the limit allows: refused, never unguarded
    t[0] += 1.0
    enc.signing._timestamp += 10 * 100_000
    assert parser.feed(enc.encode(m.Heartbeat()))          # a write now: accepted
    writes = state.writes
    t[0] += 0.01
    enc.signing._timestamp += 10 * 100_000
    assert parser.feed(enc.encode(m.Heartbeat())) == []    # would need a write 10 ms later
    assert state.writes == writes and signing.unpersisted_refused == 1
    t[0] += 0.3
    assert parser.feed(enc.encode(m.Heartbeat()))          # the limit has passed: written
    assert json.loads(state.path.read_text())["floor"] >= enc.signing._timestamp


def test_a_damaged_state_file_is_refused_with_one_line(tmp_path):
    path = tmp_path / "floor.json"
    path.write_text("{not json")
    with pytest.raises(InputError, match="damaged"):
        codec.ReplayFloor(path)


def test_an_unwritable_state_directory_is_refused_at_start(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="state directory|cannot write"):
        codec.ReplayFloor.for_key(blocker / "sub", KEY)
