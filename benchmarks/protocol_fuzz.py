"""Fuzz and validate the fin-command parser (protocols.wire.codec.Parser) against corrupted input.

Two parts, both on one long-lived parser as a receiver on a noisy link would run it:

1. **Bit-error stream.**  ``--ber-frames`` valid frames (fin waves, board status, attitude,
   timesync, ray set-points; every frame unique) are concatenated and each bit is flipped
   with probability ``--ber`` (default 1e-3).  A frame "arrived intact" when none of its bits
   was flipped.  Reported: the share of intact frames decoded (goal >= 95 %), how many
   decoded frames were not an intact original (goal 0), and pymavlink's stock parser
   (``MAVLink.parse_buffer``, robust_parsing) on the same bytes.
2. **Mutated and random frames.**  ``--mutations`` frames, each a valid frame mutated one of
   several ways (bit flips, a burst, byte substitutions, insertions, deletions, truncation,
   a random payload+CRC behind a valid header, pure random bytes), each followed by a clean
   sentinel frame.  Reported per kind: mutated frames accepted (should be 0; CRC-16 detects
   every 1-3 bit error, every odd number of bit errors and every burst <= 16 bits; for
   arbitrary corruption its miss rate is 2^-16 = 1.5e-5 before the value checks) and
   sentinels lost (resynchronisation; should be 0).  No exception may escape.

    python benchmarks/protocol_fuzz.py                      # 1.2e6 frames, ~1-2 minutes
    python benchmarks/protocol_fuzz.py --signed             # the same with MAVLink 2 signing

Not a test: tests/protocols/wire/test_fuzz.py runs the same functions with small counts.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from protocols.wire import codec  # noqa: E402
from protocols.wire import messages as m  # noqa: E402

KEY = bytes(range(32))


def unique_messages(n: int, seed: int = 1) -> list:
    """``n`` distinct valid messages of the kinds that share the link."""
    rnd = random.Random(seed)
    out = []
    for i in range(n):
        kind = i % 5
        if kind in (0, 1):
            out.append(m.FinWaveSet(m.f32(rnd.uniform(-2, 2)), m.f32(rnd.uniform(0, 60)),
                                    m.f32((i % 1000) * 0.05 - 25.0), 1.0,
                                    m.f32(rnd.uniform(-2, 2)), m.f32(rnd.uniform(0, 60)),
                                    m.f32((i // 1000) * 0.01 - 25.0), 1.0))
        elif kind == 2:
            out.append(m.BoardStatus(time_boot_ms=i, armed=True, failsafe=m.Failsafe.NONE,
                                     applied=m.FinWaveSet(1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0),
                                     supply_voltage_v=7.4, last_command_age_ms=i % 50,
                                     commands_received=i, max_ray_angle_deg=44.0))
        elif kind == 3:
            out.append(m.Attitude(i, *[m.f32(rnd.uniform(-1, 1)) for _ in range(6)]))
        else:
            out.append(m.Timesync(0, i * 1000 + 1))
    return out


def key(raw) -> bytes:
    """A frame's identity: header without the incompat flag, and payload (a signed frame's
    timestamp cannot be re-created; its header and payload can)."""
    return bytes(raw[1:2]) + bytes(raw[3:10 + raw[1]]) if len(raw) > 2 else bytes(raw)


def _reencoded_key(reenc: codec.Encoder, r: codec.Received) -> bytes:
    reenc.seq, reenc.system_id, reenc.component_id = r.seq, r.sysid, r.compid
    return key(reenc.encode(r.msg))


def _encoder(signed: bool) -> codec.Encoder:
    return codec.Encoder(system_id=1, component_id=1,
                         signing=codec.Signing(KEY) if signed else None)


def _parser(signed: bool) -> codec.Parser:
    return codec.Parser(signing=codec.Signing(KEY) if signed else None)


def ber_stream(n_frames: int, ber: float, seed: int = 2, signed: bool = False, stock: bool = True,
               chunk: int = 4096) -> dict:
    """Part 1.  Returns counts for our parser and (if ``stock``) pymavlink's."""
    import numpy as np

    enc = _encoder(signed)
    frames = [enc.encode(x) for x in unique_messages(n_frames, seed)]
    clean = b"".join(frames)
    ends = np.cumsum([len(f) for f in frames])
    starts = ends - np.array([len(f) for f in frames])
    rng = np.random.default_rng(seed)
    n_bits = 8 * len(clean)
    flips = np.unique(rng.choice(n_bits, size=rng.binomial(n_bits, ber), replace=True)) if ber else np.array([], int)
    data = np.frombuffer(clean, dtype=np.uint8).copy()
    np.bitwise_xor.at(data, flips // 8, (1 << (flips % 8)).astype(np.uint8))
    noisy = data.tobytes()
    hit_bytes = np.unique(flips // 8)
    # a frame is intact when no flipped byte falls inside it
    first_hit = np.searchsorted(hit_bytes, starts)
    intact = (first_hit >= len(hit_bytes)) | (hit_bytes[np.minimum(first_hit, len(hit_bytes) - 1)] >= ends)
    intact_keys = {key(frames[i]) for i in np.flatnonzero(intact)}

    parser = _parser(signed)
    reenc = _encoder(False)
    t0 = time.perf_counter()
    received = []
    for i in range(0, len(noisy), chunk):
        received += parser.feed(noisy[i:i + chunk])
    t_ours = time.perf_counter() - t0
    got_intact = wrong = 0
    for r in received:
        if _reencoded_key(reenc, r) in intact_keys:
            got_intact += 1
        else:
            wrong += 1
    out = {"frames": n_frames, "bytes": len(noisy), "bit_flips": int(len(flips)),
           "intact": int(intact.sum()), "ours_decoded_intact": got_intact,
           "ours_corrupted_accepted": wrong, "ours_s": t_ours,
           "ours_stats": parser.stats}
    if stock:
        from protocols.wire.dialect import load

        mod = load()
        mav = mod.MAVLink(None, 255, 190)
        mav.robust_parsing = True
        if signed:
            mav.signing.secret_key = KEY
        s_intact = s_wrong = s_unknown = 0
        t0 = time.perf_counter()
        msgs = []
        for i in range(0, len(noisy), chunk):
            try:
                msgs += mav.parse_buffer(noisy[i:i + chunk]) or []
            except Exception:  # noqa: BLE001 - the stock parser may raise; count, go on
                out["stock_exceptions"] = out.get("stock_exceptions", 0) + 1
        out["stock_s"] = time.perf_counter() - t0
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            if msg.get_type().startswith("UNKNOWN_"):
                s_unknown += 1  # corrupted id: pymavlink passes it up with its CRC unchecked
                continue
            if key(msg.get_msgbuf()) in intact_keys:
                s_intact += 1
            else:
                s_wrong += 1
        out["stock_decoded_intact"] = s_intact
        out["stock_corrupted_accepted"] = s_wrong
        out["stock_unknown_passed"] = s_unknown
    return out


MUTATIONS = ("bitflip1-3", "bitflip-odd", "burst16", "bitflip-4-8", "bytes-sub", "insert",
             "delete", "truncate", "random-body", "random-bytes")


def mutate(frame: bytes, kind: str, rnd: random.Random) -> bytes:
    b = bytearray(frame)
    nbits = 8 * len(b)
    if kind in ("bitflip1-3", "bitflip-odd", "bitflip-4-8"):
        k = {"bitflip1-3": rnd.randint(1, 3), "bitflip-odd": rnd.choice((5, 7, 9, 11)),
             "bitflip-4-8": rnd.randint(4, 8)}[kind]
        for bit in rnd.sample(range(nbits), k):
            b[bit // 8] ^= 1 << (bit % 8)
    elif kind == "burst16":
        start = rnd.randrange(nbits - 16)
        b[start // 8] ^= 1 << (start % 8)  # a burst starts and ends with an error bit
        end = start + rnd.randint(1, 15)
        b[end // 8] ^= 1 << (end % 8)
        for bit in range(start + 1, end):
            if rnd.random() < 0.5:
                b[bit // 8] ^= 1 << (bit % 8)
    elif kind == "bytes-sub":
        for pos in rnd.sample(range(len(b)), rnd.randint(1, 4)):
            b[pos] = rnd.randrange(256)
    elif kind == "insert":
        pos = rnd.randrange(1, len(b))
        b[pos:pos] = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 3)))
    elif kind == "delete":
        pos = rnd.randrange(1, len(b) - 1)
        del b[pos:pos + rnd.randint(1, 3)]
    elif kind == "truncate":
        del b[rnd.randrange(1, len(b) - 1):]
    elif kind == "random-body":
        b[10:] = rnd.randbytes(len(b) - 10)
    else:
        b = bytearray(rnd.randbytes(rnd.randint(1, 300)))
    return bytes(b)


def mutated_frames(n: int, seed: int = 3, signed: bool = False) -> dict:
    """Part 2.  Returns per-kind counts: mutated frames accepted, sentinels lost."""
    rnd = random.Random(seed)
    enc = _encoder(signed)
    pool = [enc.encode(x) for x in unique_messages(500, seed)]
    pool_set = set(pool)
    sentinel_msg = m.Timesync(0, -1)
    parser = _parser(signed)
    counts = {k: {"frames": 0, "accepted": 0, "sentinels_lost": 0} for k in MUTATIONS}
    exceptions = 0
    examples: list = []
    reenc = _encoder(False)
    batch = 64  # feed several (mutated, sentinel) pairs at once: fewer calls, same parser
    t0 = time.perf_counter()
    done = 0
    while done < n:
        pairs = []
        for _ in range(min(batch, n - done)):
            kind = MUTATIONS[rnd.randrange(len(MUTATIONS))]
            original = pool[rnd.randrange(len(pool))]
            bad = mutate(original, kind, rnd)
            if bad == original or bad in pool_set:
                continue
            # the sentinel is encoded fresh each time: its seq (and signature timestamp)
            # move on like a live stream
            pairs.append((kind, original, bad, enc.encode(sentinel_msg)))
        done += len(pairs)
        try:
            got = parser.feed(b"".join(p[2] + p[3] for p in pairs))
        except Exception:  # noqa: BLE001 - the point of the fuzz: count, never let through
            exceptions += 1
            parser = _parser(signed)
            continue
        for p in pairs:
            counts[p[0]]["frames"] += 1
        originals = {key(p[1]) for p in pairs}
        sentinels = sum(1 for r in got if r.msg == sentinel_msg)
        # a mutation may leave the original intact behind inserted junk: decoding that is
        # resynchronisation working, not a corrupted frame accepted
        suspicious = [r for r in got if r.msg != sentinel_msg
                      and _reencoded_key(reenc, r) not in originals]
        if sentinels < len(pairs) or suspicious:
            # attribute exactly: re-run this batch pair by pair on fresh parsers
            for kind, original, bad, sent in pairs:
                res = _parser(signed).feed(bad + sent)
                wrong = [r for r in res if r.msg != sentinel_msg
                         and _reencoded_key(reenc, r) != key(original)]
                counts[kind]["accepted"] += len(wrong)
                if wrong and len(examples) < 5:
                    examples.append((kind, original.hex(), bad.hex(), repr(wrong[0].msg)))
                counts[kind]["sentinels_lost"] += 0 if any(r.msg == sentinel_msg for r in res) else 1
    elapsed = time.perf_counter() - t0
    return {"counts": counts, "exceptions": exceptions, "examples": examples, "seconds": elapsed,
            "stats": parser.stats}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ber-frames", type=int, default=200_000)
    ap.add_argument("--ber", type=float, default=1e-3)
    ap.add_argument("--mutations", type=int, default=1_000_000)
    ap.add_argument("--signed", action="store_true", help="sign every frame (MAVLink 2 signing)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)

    print(f"== bit-error stream: {args.ber_frames} frames, BER {args.ber:g}"
          f"{', signed' if args.signed else ''}")
    r = ber_stream(args.ber_frames, args.ber, seed=args.seed, signed=args.signed)
    share = r["ours_decoded_intact"] / max(r["intact"], 1)
    stock_share = r["stock_decoded_intact"] / max(r["intact"], 1)
    print(f"bytes {r['bytes']}, bit flips {r['bit_flips']}, frames intact {r['intact']}")
    print(f"ours:      decoded {r['ours_decoded_intact']} of the intact = {100 * share:.2f} %, "
          f"corrupted accepted {r['ours_corrupted_accepted']}, {r['ours_s']:.2f} s")
    print(f"pymavlink: decoded {r['stock_decoded_intact']} of the intact = {100 * stock_share:.2f} %, "
          f"corrupted accepted {r['stock_corrupted_accepted']} (+ {r['stock_unknown_passed']} "
          f"passed up as UNKNOWN_<id>, CRC unchecked), {r['stock_s']:.2f} s"
          + (f", exceptions {r['stock_exceptions']}" if r.get("stock_exceptions") else ""))
    if args.signed:
        print("           (pymavlink moves its replay timestamp on a frame whose signature fails:"
              " one flipped timestamp bit makes every later frame a 'replay')")
    print(f"\n== mutated frames: {args.mutations}, each followed by a clean sentinel frame")
    mr = mutated_frames(args.mutations, seed=args.seed + 2, signed=args.signed)
    total = accepted = lost = 0
    print(f"{'mutation':<14}{'frames':>10}{'accepted':>10}{'sentinels lost':>16}")
    for kind, c in mr["counts"].items():
        print(f"{kind:<14}{c['frames']:>10}{c['accepted']:>10}{c['sentinels_lost']:>16}")
        total += c["frames"]
        accepted += c["accepted"]
        lost += c["sentinels_lost"]
    print(f"{'all':<14}{total:>10}{accepted:>10}{lost:>16}   exceptions escaped: {mr['exceptions']}"
          f", {mr['seconds']:.1f} s")
    for kind, orig, bad, msg in mr["examples"]:
        print(f"accepted ({kind}): sent {orig}\n           mutated {bad}\n           -> {msg}")
    frames_in = args.ber_frames + total
    print(f"\nframes into the parser: {frames_in}; corrupted accepted: "
          f"{accepted + r['ours_corrupted_accepted']}; intact decoded {100 * share:.2f} % "
          f"(pymavlink {100 * stock_share:.2f} %)")
    ok = mr["exceptions"] == 0 and share >= 0.95
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
