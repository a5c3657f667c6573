"""The MAVLink 2 codec: round trips, pymavlink interoperability, resynchronisation, signing."""

from __future__ import annotations

import math
import random
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocols.wire import codec
from protocols.wire import messages as m
from protocols.wire.dialect import generate, generated_path, load
from sim.core.commands import FinCommand, FinWave
from sim.core.errors import InputError

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def f32s(lo, hi, **kw):
    return st.floats(lo, hi, width=32, allow_nan=False, allow_infinity=False, **kw)


fin_waves = st.builds(
    m.FinWaveSet, f32s(-5, 5), f32s(0, 89), f32s(-90, 90), f32s(0.0625, 4),
    f32s(-5, 5), f32s(0, 89), f32s(-90, 90), f32s(0.0625, 4))
ray_setpoints = st.builds(
    m.RaySetpoints, st.lists(st.integers(-9000, 9000), min_size=36, max_size=36).map(tuple),
    st.integers(0, m.ALL_SERVOS_MASK))
opt = lambda s: st.none() | s  # noqa: E731
trims = st.builds(m.Trim, opt(f32s(-500, 500)), opt(f32s(-500, 500)), opt(f32s(-500, 500)),
                  opt(f32s(-500, 500)), opt(f32s(0, 50)))
statuses = st.builds(
    m.BoardStatus, st.integers(0, 2**32 - 1), st.booleans(), st.sampled_from(list(m.Failsafe)),
    fin_waves, f32s(-45, 45), opt(st.integers(0, 65534).map(lambda mv: mv / 1000.0)),
    st.sampled_from([m.Fault(0), m.Fault.RATE_LIMITED, m.Fault.RATE_LIMITED | m.Fault.UNDERVOLTAGE]),
    opt(st.integers(0, 2**32 - 2)), st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1),
    f32s(0, 90))
any_message = st.one_of(
    fin_waves, ray_setpoints, trims, statuses,
    st.builds(m.CaudalAngles, f32s(-90, 90), f32s(-90, 90)),
    st.builds(m.ArmDisarm, st.booleans()),
    st.builds(m.AllStop, st.integers(0, 255)),
    st.builds(m.SimStep, st.integers(0, 2**32 - 1), st.integers(0, 65535)),
    st.builds(m.Heartbeat, st.integers(0, 255), st.integers(0, 255), st.integers(0, 255),
              st.integers(0, 2**32 - 1), st.integers(0, 255)),
    st.builds(m.CommandAck, st.integers(0, 65535), st.integers(0, 255)),
    st.builds(m.BoardInfo, st.integers(1, 10**6).map(lambda us: us / 1e6),
              opt(st.integers(1, 2**32 - 1)), f32s(0, 180), f32s(0, 2000), f32s(0, 90),
              st.integers(0, 255), st.booleans(), st.booleans()),
    st.builds(m.Timesync, st.integers(-2**63, 2**63 - 1), st.integers(-2**63, 2**63 - 1)),
    st.builds(m.RayAngles, st.integers(0, 2**32 - 1),
              st.lists(st.integers(-32768, 32767), min_size=36, max_size=36).map(tuple)),
    st.builds(m.Attitude, st.integers(0, 2**32 - 1), *[f32s(-3, 3)] * 6),
    st.builds(m.LocalPositionNed, st.integers(0, 2**32 - 1), *[f32s(-1e4, 1e4)] * 3,
              *[f32s(-50, 50)] * 3),
)


def stream(msgs, **kw) -> bytes:
    enc = codec.Encoder(**kw)
    return b"".join(enc.encode(x) for x in msgs)


# --- round trips ------------------------------------------------------------------------------
@FAST
@given(any_message)
def test_decode_of_encode_is_identity(msg):
    assert codec.decode(codec.encode(msg)) == [msg]


@FAST
@given(st.lists(any_message, min_size=1, max_size=12), st.randoms(use_true_random=False))
def test_random_chunking_gives_the_same_messages(msgs, rnd):
    data = stream(msgs)
    parser = codec.Parser()
    out, i = [], 0
    while i < len(data):
        k = rnd.randint(1, 40)
        out += [r.msg for r in parser.feed(data[i:i + k])]
        i += k
    assert out == msgs
    assert parser.stats.rejected == 0


@FAST
@given(st.lists(any_message, min_size=1, max_size=8), st.lists(st.binary(max_size=60), min_size=9,
                                                                max_size=9))
def test_frames_between_garbage_are_all_recovered(msgs, garbage):
    enc = codec.Encoder()
    data = b"".join(g + enc.encode(x) for g, x in zip(garbage, msgs, strict=False)) + garbage[-1]
    # a garbage tail may hold a partial header the parser still waits on; the frames before
    # it must all be out
    assert codec.decode(data) == msgs


@FAST
@given(any_message, st.data())
def test_any_single_bit_flip_is_rejected_and_the_next_frame_survives(msg, data):
    enc = codec.Encoder()
    first = bytearray(enc.encode(msg))
    bit = data.draw(st.integers(0, 8 * len(first) - 1))
    first[bit // 8] ^= 1 << (bit % 8)
    follower = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0)
    got = codec.decode(bytes(first) + enc.encode(follower) + enc.encode(follower))
    assert got[-2:] == [follower, follower]
    assert msg not in got[:-2] or msg == follower


def test_fin_command_round_trip_through_the_wire():
    cmd = FinCommand(right=FinWave(1.25, 45.0, -10.0, 1.0), left=FinWave(-0.5, 30.0, 5.0, 1.0),
                     caudal_deg=12.5, bg_m=0.003)
    wave, caudal, trim = codec.decode(stream(m.messages_from_command(cmd)))
    back = wave.to_fin_command(caudal_deg=caudal.mean_deg, bg_m=trim.bg_mm / 1000.0)
    assert back == cmd


# --- pymavlink interoperability -----------------------------------------------------------------
def test_frames_are_byte_identical_to_pymavlink():
    mod = load()
    mav = mod.MAVLink(None, 255, 190)
    ours = codec.Encoder(system_id=255, component_id=190)
    wave = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, -0.5, 30.0, 10.0, 1.0)
    theirs = mod.MAVLink_squid_fin_wave_message(1, 1, 1.0, 45.0, 0.0, 1.0, -0.5, 30.0, 10.0, 1.0)
    assert ours.encode(wave) == theirs.pack(mav)
    hb = mod.MAVLink_heartbeat_message(12, 8, 128, 0, 4, 3)
    mav.seq = 1  # pymavlink advances seq in send(), not in pack()
    assert ours.encode(m.Heartbeat(12, 8, 128, 0, 4)) == hb.pack(mav)


@settings(max_examples=60, deadline=None)
@given(any_message)
def test_pymavlink_decodes_every_frame_we_send(msg):
    mav = load().MAVLink(None, 1, 1)
    frame = codec.encode(msg)
    got = mav.parse_buffer(frame)
    assert got is not None and len(got) == 1
    assert got[0].get_msgId() == codec.Parser().feed(frame)[0].msg_id


def test_crc_is_mcrf4xx():
    assert codec.crc_mcrf4xx(b"123456789") == 0x6F91  # the catalogue check value


# --- resynchronisation rule -----------------------------------------------------------------------
def test_corrupted_length_does_not_swallow_the_frames_behind_it():
    good = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0)
    frames = [codec.Encoder().encode(good) for _ in range(6)]
    bad = bytearray(frames[0])
    bad[1] = 255  # the length byte now claims the next five frames
    data = bytes(bad) + b"".join(frames[1:])
    parser = codec.Parser()
    # the good frames come out at once: no waiting for the 255 bytes the bad length claims
    got = parser.feed(data)
    assert [r.msg for r in got] == [good] * 5
    assert parser.stats.bad_header + parser.stats.bad_crc >= 1
    # pymavlink's stock parser takes the claimed length as given and loses frames
    mav = load().MAVLink(None, 1, 1)
    mav.robust_parsing = True
    stock = [x for x in (mav.parse_buffer(data + bytes(300)) or []) if x.get_type() == "SQUID_FIN_WAVE"]
    assert len(stock) < 5


def test_valid_crc_with_impossible_values_is_rejected():
    mod = load()
    mav = mod.MAVLink(None, 255, 190)
    bad = mod.MAVLink_squid_fin_wave_message(1, 1, math.nan, 45.0, 0, 1, 1, 45, 0, 1).pack(mav)
    fast = mod.MAVLink_squid_fin_wave_message(1, 1, 50.0, 45.0, 0, 1, 1, 45, 0, 1).pack(mav)
    parser = codec.Parser()
    assert parser.feed(bad + fast) == []
    assert parser.stats.invalid == 2
    with pytest.raises(InputError, match="exceeds"):
        codec.encode(m.FinWaveSet(50.0, 45.0, 0.0, 1.0, 0, 0, 0, 1))


def test_parser_ids_filter_counts_others_as_unknown():
    parser = codec.Parser(ids=set(codec.CONTROLLER_IDS))
    data = codec.encode(m.BoardStatus()) + codec.encode(m.ArmDisarm(True))
    assert [r.msg for r in parser.feed(data)] == [m.ArmDisarm(True)]
    assert parser.stats.unknown_id >= 1


# --- signing --------------------------------------------------------------------------------------
KEY = bytes(range(32))


def test_signed_round_trip_and_pymavlink_interop():
    mod = load()
    wave = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0)
    frame = codec.Encoder(signing=codec.Signing(KEY)).encode(wave)
    assert frame[2] & codec.INCOMPAT_SIGNED and len(frame) == 12 + 34 + 13
    rx = codec.Parser(signing=codec.Signing(KEY))
    assert [r.msg for r in rx.feed(frame)] == [wave]
    mav = mod.MAVLink(None, 1, 1)
    mav.signing.secret_key = KEY
    assert mav.parse_char(frame) is not None and mav.signing.goodsig_count == 1
    tx = mod.MAVLink(None, 255, 190)
    tx.signing.secret_key, tx.signing.sign_outgoing = KEY, True
    # as mavutil.setup_signing does: a bare MAVLink object would start its timestamps at 0,
    # which a receiver refuses as a stream more than a minute old
    tx.signing.timestamp = int((time.time() - codec.SIGNING_EPOCH_S) * 100_000)
    theirs = mod.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(tx)
    assert [r.msg for r in codec.Parser(signing=codec.Signing(KEY)).feed(theirs)] == [m.Heartbeat()]


def test_wrong_key_replay_and_unsigned_are_refused():
    wave = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0)
    frame = codec.Encoder(signing=codec.Signing(KEY)).encode(wave)
    wrong = codec.Parser(signing=codec.Signing(bytes(32)))
    assert wrong.feed(frame) == [] and wrong.stats.bad_signature == 1
    rx = codec.Parser(signing=codec.Signing(KEY))
    assert len(rx.feed(frame)) == 1
    assert rx.feed(frame) == [] and rx.stats.bad_signature == 1  # replay
    assert rx.feed(codec.encode(wave)) == [] and rx.stats.unsigned_rejected == 1
    lenient = codec.Parser(signing=codec.Signing(KEY, accept_unsigned=True))
    assert len(lenient.feed(codec.encode(wave))) == 1


def test_load_key_formats(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexed = tmp_path / "hex.key"
    hexed.write_text(KEY.hex() + "\n")
    assert codec.load_key(raw) == KEY == codec.load_key(hexed)
    short = tmp_path / "short.key"
    short.write_text("abc")
    with pytest.raises(InputError, match="32 bytes"):
        codec.load_key(short)
    with pytest.raises(InputError, match="cannot read"):
        codec.load_key(tmp_path / "missing.key")


# --- link quality -------------------------------------------------------------------------------
def test_sequence_tracker_counts_gaps_across_wraparound():
    t = codec.SequenceTracker()
    for seq in [250, 251, 253, 254, 255, 0, 3, 4]:
        t.update(1, 1, seq)
    assert (t.received, t.lost) == (8, 1 + 2)
    assert t.loss_fraction == pytest.approx(3 / 11)


# --- generated code -----------------------------------------------------------------------------
def test_generation_is_deterministic_and_the_cache_matches(tmp_path):
    a = generate(tmp_path / "a").read_bytes()
    b = generate(tmp_path / "b").read_bytes()
    assert a == b
    assert generated_path().read_bytes() == a
    assert b"MAVLINK_MSG_ID_SQUID_FIN_WAVE = 42100" in a
    assert b'WIRE_PROTOCOL_VERSION = "2.0"' in a


def test_custom_ids_are_unused_by_pymavlink_all_xml():
    from pathlib import Path

    import pymavlink

    all_xml = (Path(pymavlink.__file__).parent / "dialects" / "v20").glob("*.xml")
    import re

    used = set()
    for path in all_xml:
        used |= {int(x) for x in re.findall(r'<message id="(\d+)"', path.read_text())}
    ours = {i for i in codec.specs() if 42100 <= i < 42200}
    assert len(ours) == 10  # 42100-42109
    assert not ours & used  # squid.xml is not among pymavlink's files: any overlap is a clash


def test_random_bytes_never_raise():
    rnd = random.Random(7)
    parser = codec.Parser()
    for _ in range(200):
        parser.feed(bytes(rnd.getrandbits(8) for _ in range(rnd.randint(0, 300))))
    assert parser.stats.frames == 0


def test_a_corrupted_signature_timestamp_does_not_poison_the_replay_guard():
    """The replay guard moves only on a verified signature: one bit error in a timestamp
    must not make every later frame look like a replay (pymavlink 2.4.50's stock parser
    stops decoding the stream in exactly this case; docs/notes/protocol.md)."""
    enc = codec.Encoder(signing=codec.Signing(KEY))
    wave = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0)
    frames = [bytearray(enc.encode(wave)) for _ in range(10)]
    frames[0][-8] ^= 0x80  # high byte of the 48-bit timestamp
    got = codec.Parser(signing=codec.Signing(KEY)).feed(b"".join(bytes(f) for f in frames))
    assert len(got) == 9


def test_a_new_stream_more_than_a_minute_old_is_refused(monkeypatch):
    old = codec.Signing(KEY)
    monkeypatch.setattr(codec.time, "time", lambda: 1_700_000_000.0)
    frame = codec.Encoder(signing=old).encode(m.Heartbeat())
    monkeypatch.setattr(codec.time, "time", lambda: 1_700_000_000.0 + 61.0)
    rx = codec.Parser(signing=codec.Signing(KEY))
    assert rx.feed(frame) == [] and rx.stats.bad_signature == 1
    monkeypatch.setattr(codec.time, "time", lambda: 1_700_000_000.0 + 30.0)
    assert len(codec.Parser(signing=codec.Signing(KEY)).feed(frame)) == 1


def test_a_char_array_message_decodes_instead_of_killing_the_reader():
    """STATUSTEXT's char[50] packs as one "50s" value; the codec took it for 50 values and
    raised IndexError in the client's reader thread on the first STATUSTEXT."""
    from protocols.wire import codec

    spec = codec.specs()[253]
    payload = spec.packer.pack(*codec._flatten(spec, {"severity": 6, "text": b"Armed"}))
    (received,) = list(codec.Parser().feed(codec.Encoder().frame(253, payload)))
    assert received.msg.name == "STATUSTEXT"
    assert received.msg.fields["text"].rstrip(b"\0") == b"Armed"
