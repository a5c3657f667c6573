"""``teleop --tlog FILE``: the session's link to the board, the board's frames and ours, as a
pymavlink telemetry log (protocols.ground.tlog), read back by pymavlink itself; refused with
``--target sim`` (no link)."""

from __future__ import annotations

import json
import os


def _read_tlog(path):
    """Every message pymavlink reads from ``path``, decoded with the squid dialect (pymavlink's
    generated module of protocols/wire/squid.xml: common.xml + the SQUID_* messages)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    from protocols.wire.dialect import load

    log = mavutil.mavlink_connection(str(path))
    log.mav = load().MAVLink(log)  # the dialect the board speaks
    log.mav.robust_parsing = True
    msgs = []
    while (msg := log.recv_match()) is not None:
        msgs.append(msg)
    return msgs


def test_teleop_tlog_records_both_directions_and_pymavlink_reads_it(cli, tmp_path):
    keys = tmp_path / "k.txt"
    keys.write_text("0.2 m\n0.3 w\n1.0 m\n")
    path = tmp_path / "session.tlog"
    result = cli("teleop", "--target", "loop://", "--keys", str(keys), "--duration", "1.5",
                 "--tlog", str(path), "--format", "json")
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["tlog"] == str(path) and summary["arming"] == "armed during the session"
    assert path.exists() and not (tmp_path / "session.tlog.partial").exists()
    msgs = _read_tlog(path)
    types = {}
    for msg in msgs:
        types[msg.get_type()] = types.get(msg.get_type(), 0) + 1
    assert types.get("ATTITUDE", 0) >= 10, types          # the board's
    squid = {t for t in types if t.startswith("SQUID_")}
    assert "SQUID_BOARD_STATUS" in squid, types           # the board's own messages
    # both directions: the board's (system 1) and ours (255, the controller)
    senders = {(m.get_srcSystem(), m.get_type()) for m in msgs}
    assert {(1, "SQUID_BOARD_STATUS"), (255, "HEARTBEAT"), (1, "ATTITUDE"), (1, "COMMAND_ACK"),
            (255, "SQUID_FIN_WAVE")} <= senders, senders
    arms = [m for m in msgs if m.get_type() == "COMMAND_LONG" and m.command == 400]
    assert [m.param1 for m in arms][:1] == [1.0] and 0.0 in [m.param1 for m in arms]  # m, m
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps)
    assert not [m for m in msgs if m.get_type() == "BAD_DATA"]


def test_teleop_tlog_with_target_sim_is_refused_in_one_line(cli, tmp_path):
    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n")
    result = cli("teleop", "--target", "sim", "--keys", str(keys), "--tlog",
                 str(tmp_path / "x.tlog"))
    assert result.exit_code != 0
    lines = [ln for ln in result.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "--tlog" in lines[0] and "--target sim" in lines[0], lines
    assert not list(tmp_path.glob("x.tlog*"))


def test_the_frame_splitter_keeps_whole_frames_through_noise_and_any_chunking():
    from protocols.wire import codec
    from protocols.wire import messages as m
    from protocols.wire.codec import FrameSplitter

    enc = codec.Encoder()
    frames = [enc.encode(m.ArmDisarm(True)), enc.encode(m.AllStop()) if hasattr(m, "AllStop")
              else enc.encode(m.ArmDisarm(False)), enc.encode(m.ArmDisarm(False))]
    corrupt = bytearray(frames[1])
    corrupt[-1] ^= 0xFF  # a bad CRC: dropped, never logged
    stream = b"\x00\xfd\x01" + frames[0] + bytes(corrupt) + b"noise" + frames[2]
    for chunk in (1, 3, 7, len(stream)):
        splitter = FrameSplitter()
        got = []
        for i in range(0, len(stream), chunk):
            got += splitter.feed(stream[i:i + chunk])
        assert got == [frames[0], frames[2]], chunk
