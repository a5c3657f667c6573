"""Protocol benchmarks: fin-wave frame encode+decode rate, and round-trip time to the board
emulator over TCP on 127.0.0.1 -- each beside pymavlink's stock path measured in the same run.

    python benchmarks/protocol.py                # ~30 s
    python benchmarks/protocol.py --frames 200000 --pings 2000

Goals (issue 4): encode+decode >= 100k fin-wave frames/s; RTT median <= 200 µs.

Encode+decode: one SQUID_FIN_WAVE message -> frame -> message per iteration.
  ours:  protocols.wire.codec.Encoder.encode + Parser.feed (one frame per call, the worst case for a
         stream parser), and Parser.feed on a 1000-frame buffer (a busy link);
  stock: pymavlink's generated MAVLink_squid_fin_wave_message(...).pack(mav) + mav.parse_buffer.
RTT: TIMESYNC request -> answer from `squidctl board emulate` (6-DOF on, a separate process)
  ours:  a synchronous probe with our codec on a raw socket, and BoardVehicle.ping (through the
         client's reader thread, what `squidctl board ping` reports);
  stock: pymavlink.mavutil.mavlink_connection("tcp:...") + recv_match(type="TIMESYNC").
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from protocols.wire import codec  # noqa: E402
from protocols.wire import messages as m  # noqa: E402
from protocols.wire.dialect import generated_path, load  # noqa: E402

WAVE = m.FinWaveSet(1.0, 45.0, 0.0, 1.0, -0.5, 30.0, 10.0, 1.0)


def _best_rate(fn, n: int, repeats: int = 5) -> float:
    """Frames/s of ``fn(k)`` (k iterations), best of ``repeats`` runs: on a shared machine the
    best run is the one least disturbed by other processes; both paths are measured alike."""
    k = max(1, n // repeats)
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(k)
        best = max(best, k / (time.perf_counter() - t0))
    return best


def bench_codec(n: int) -> dict:
    enc = codec.Encoder()
    parser = codec.Parser()

    def ours(k):
        for _ in range(k):
            got = parser.feed(enc.encode(WAVE))
        assert got[0].msg == WAVE

    batch = b"".join(enc.encode(WAVE) for _ in range(1000))

    def ours_batch(k):
        for _ in range(max(1, k // 1000)):
            got = parser.feed(batch)
        assert len(got) == 1000

    mod = load()
    mav = mod.MAVLink(None, 255, 190)
    rx = mod.MAVLink(None, 1, 1)
    cls = mod.MAVLink_squid_fin_wave_message

    def stock(k):
        for _ in range(k):
            frame = cls(1, 1, 1.0, 45.0, 0.0, 1.0, -0.5, 30.0, 10.0, 1.0).pack(mav)
            msgs = rx.parse_buffer(frame)
        assert msgs[0].right_amplitude == 45.0

    return {"ours": _best_rate(ours, n), "stock": _best_rate(stock, n),
            "ours_batch_decode": _best_rate(ours_batch, max(n, 5000))}


def start_emulator() -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "squidctl", "board", "emulate", "--listen",
                             "socket://127.0.0.1:0", "--duration", "120"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    if not ready:
        proc.kill()
        raise SystemExit("emulator did not start")
    return proc, proc.stdout.readline().strip()


def rtt_ours_sync(url: str, n: int) -> list[float]:
    from protocols.links.transport import parse_host_port

    sock = socket.create_connection(parse_host_port(url), timeout=2)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    enc, parser = codec.Encoder(), codec.Parser()
    out = []
    try:
        for i in range(n + 20):
            stamp = time.perf_counter_ns()
            sock.sendall(enc.encode(m.Timesync(0, stamp)))
            done = False
            while not done:
                for r in parser.feed(sock.recv(65536)):
                    if isinstance(r.msg, m.Timesync) and r.msg.ts1 == stamp:
                        done = True
            if i >= 20:  # warm-up
                out.append((time.perf_counter_ns() - stamp) / 1e9)
    finally:
        sock.close()
    return out


def rtt_ours_client(url: str, n: int) -> list[float]:
    from protocols.client.vehicle import connect

    with connect(url) as v:
        v.ping(20)
        return v.ping(n)


def rtt_stock(url: str, n: int) -> list[float]:
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    from protocols.links.transport import parse_host_port

    host, port = parse_host_port(url)
    mod = load()
    conn = mavutil.mavlink_connection(f"tcp:{host}:{port}", source_system=255, source_component=190,
                                      dialect="common")
    # use our generated dialect so the custom messages the board streams decode too
    conn.mav = mod.MAVLink(conn, srcSystem=255, srcComponent=190)
    conn.mav.robust_parsing = True
    out = []
    try:
        for i in range(n + 20):
            stamp = time.perf_counter_ns()
            conn.mav.timesync_send(0, stamp)
            while True:
                msg = conn.recv_match(type="TIMESYNC", blocking=True, timeout=2)
                if msg is None:
                    raise SystemExit("pymavlink: no TIMESYNC answer")
                if msg.ts1 == stamp:
                    break
            if i >= 20:
                out.append((time.perf_counter_ns() - stamp) / 1e9)
    finally:
        conn.close()
    return out


def _us(xs):
    return f"median {statistics.median(xs) * 1e6:7.1f} µs, p90 {sorted(xs)[int(0.9 * len(xs))] * 1e6:7.1f} µs"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--pings", type=int, default=1000)
    args = ap.parse_args(argv)
    generated_path()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs")
    c = bench_codec(args.frames)
    print(f"load average {os.getloadavg()[0]:.2f} (rates: best of 5 runs each)")
    print(f"fin-wave encode+decode  ours {c['ours']:10.0f} frames/s   "
          f"pymavlink {c['stock']:10.0f} frames/s   ratio {c['ours'] / c['stock']:.2f}x   (goal >= 100000)")
    print(f"fin-wave decode, 1000-frame buffer  ours {c['ours_batch_decode']:10.0f} frames/s")
    proc, url = start_emulator()
    try:
        sync = rtt_ours_sync(url, args.pings)
        client = rtt_ours_client(url, args.pings)
        stock = rtt_stock(url, args.pings)
    finally:
        proc.terminate()
        proc.wait(10)
    print(f"RTT to emulator over TCP ({url}), {args.pings} TIMESYNC probes each:")
    print(f"  ours, synchronous codec probe   {_us(sync)}")
    print(f"  ours, BoardVehicle.ping         {_us(client)}")
    print(f"  pymavlink mavutil tcp           {_us(stock)}")
    print(f"  ratio of medians stock/ours: sync probe {statistics.median(stock) / statistics.median(sync):.2f}x, "
          f"BoardVehicle {statistics.median(stock) / statistics.median(client):.2f}x; goal median <= 200 µs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
