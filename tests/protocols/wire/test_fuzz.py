"""The fuzz/validation script's checks at small counts (benchmarks/protocol_fuzz.py runs 10⁶)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # fuzzes the codec and the board in processes (tests/conftest.py)

_PATH = Path(__file__).resolve().parents[3] / "benchmarks" / "protocol_fuzz.py"
_spec = importlib.util.spec_from_file_location("protocol_fuzz", _PATH)
fuzz = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fuzz)


@pytest.mark.parametrize("signed", [False, True])
def test_bit_error_stream_decodes_intact_frames_and_accepts_no_corrupted_one(signed):
    r = fuzz.ber_stream(4000, 1e-3, seed=11, signed=signed, stock=not signed)
    assert r["bit_flips"] > 100  # the stream really was corrupted
    assert r["intact"] < r["frames"]
    assert r["ours_decoded_intact"] >= 0.95 * r["intact"]
    assert r["ours_corrupted_accepted"] == 0
    if not signed:
        # the comparison figure is measured, and pymavlink does no better than we do
        assert r["stock_decoded_intact"] <= r["ours_decoded_intact"]


def test_mutated_frames_never_raise_never_lose_resync_and_detected_classes_are_zero():
    r = fuzz.mutated_frames(20000, seed=5)
    assert r["exceptions"] == 0
    counts = r["counts"]
    assert sum(c["frames"] for c in counts.values()) >= 19000
    assert all(c["sentinels_lost"] == 0 for c in counts.values())
    # CRC-16/MCRF4XX detects every 1-3 bit error, every odd count, every burst <= 16 bits
    for kind in ("bitflip1-3", "bitflip-odd", "burst16"):
        assert counts[kind]["frames"] > 1000 and counts[kind]["accepted"] == 0
    # arbitrary corruption: at most CRC-16's miss rate (2^-16) plus generous slack
    total = sum(c["accepted"] for c in counts.values())
    assert total <= 2


def test_every_mutation_kind_changes_the_frame():
    import random

    rnd = random.Random(1)
    frame = fuzz._encoder(False).encode(fuzz.unique_messages(1)[0])
    for kind in fuzz.MUTATIONS:
        assert any(fuzz.mutate(frame, kind, rnd) != frame for _ in range(5)), kind
