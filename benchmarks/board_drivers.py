"""Servo drivers on their fakes (tests/support/fakes.py), each paced to its real bus:
Maestro at 115200 baud, PCA9685 at 400 kHz I²C, Dynamixel at 1 Mbps.  Per driver:

* bytes per update of all 38 outputs, and the update rate that bounds (bus bytes/s ÷ bytes);
* the update rate reached: the driver writing as fast as it can for ``--seconds``, counted
  at the far side (complete updates decoded per second) -- ratio to the bus bound;
* frame-in -> servo-write latency through ``board serve``'s runtime at ``--rate`` Hz: a
  SQUID_RAY_SETPOINTS frame is written into the board's link, and the time is taken when
  the far side has decoded that servo's new target (median, p99 over ``--samples``);
* the servo loop's rate and period p99 unloaded and with ``--hogs`` CPU-bound processes
  beside it (ratio loaded/unloaded).

Usage: python benchmarks/board_drivers.py [--seconds 2] [--samples 100] [--rate 50]
[--hogs 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import random
import sys
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))  # the repository: its tests package holds the fakes

from protocols.board.servos.calibration import N_OUTPUTS, Calibration  # noqa: E402
from protocols.wire import codec  # noqa: E402
from protocols.wire import messages as m  # noqa: E402
from tests.support.fakes import DynamixelPty, FakeI2CBus, MaestroPty  # noqa: E402

MAESTRO_BAUD, I2C_HZ, DXL_BAUD = 115200, 400_000, 1_000_000


class Setup:
    """A driver, its far side, and how to read the far side's state of output 0."""

    def __init__(self, kind: str, paced: bool = True):
        self.kind = kind
        if kind == "maestro":
            from protocols.board.servos.maestro import MaestroDriver

            self.cal = Calibration.default()
            self.far = MaestroPty(bytes_per_s=MAESTRO_BAUD / 10 if paced else None).start()
            self.driver = MaestroDriver(self.cal, [self.far.path], MAESTRO_BAUD)
        elif kind == "pca9685":
            from protocols.board.servos.pca9685 import PCA9685Driver

            self.cal = Calibration.default()
            self.far = FakeI2CBus((0x40, 0x41, 0x42), i2c_hz=I2C_HZ if paced else None)
            self.driver = PCA9685Driver(self.cal, 1, (0x40, 0x41, 0x42), i2c=self.far,
                                        i2c_frequency_hz=I2C_HZ)
        elif kind == "dynamixel":
            from protocols.board.servos.dynamixel import DynamixelDriver

            self.cal = Calibration.default("position")
            self.far = DynamixelPty(range(1, N_OUTPUTS + 1),
                                    bytes_per_s=DXL_BAUD / 10 if paced else None).start()
            self.driver = DynamixelDriver(self.cal, self.far.path, DXL_BAUD)
        else:
            from protocols.board.servos.sim import SimDriver

            self.cal = Calibration.default()
            self.far = None
            self.driver = SimDriver(self.cal)

    def updates_seen(self) -> int:
        if self.kind == "maestro":
            return len(self.far.log) // 2           # two Set Multiple Targets per update
        if self.kind == "pca9685":
            return len(self.far.writes) // N_OUTPUTS  # every channel changes in the sweep
        if self.kind == "dynamixel":
            return len(self.far.log)
        return self.driver.writes

    def arrival(self, t_in: float, want: float, tol: float) -> float | None:
        """When the far side first held output 0 at ``want`` after ``t_in`` (its own stamps:
        no polling, so the figure has no sampling error)."""
        if self.kind == "maestro":
            with self.far.lock:
                log = list(self.far.log)
            for t, dev, first, values in log:
                if t >= t_in and dev == 12 and first == 0 and abs(values[0] / 4.0 - want) <= tol:
                    return t
        elif self.kind == "pca9685":
            period_us = 1e6 / self.far.frequency_hz(0x40)
            for t, addr, reg, data in list(self.far.writes):
                if t >= t_in and addr == 0x40 and reg == 0x06:
                    off = data[2] | data[3] << 8
                    if abs(off * period_us / 4096 - want) <= tol:
                        return t
        elif self.kind == "dynamixel":
            with self.far.lock:
                log = list(self.far.log)
            for t, _, goals in log:
                if t >= t_in and 1 in goals and abs(goals[1] - want) <= tol:
                    return t
        else:
            for t, out in list(self.driver.history):
                if t >= t_in and abs(out[0] - want) <= tol:
                    return t
        return None

    def close(self):
        self.driver.close()
        if self.far is not None and hasattr(self.far, "close"):
            self.far.close()


def max_rate(kind: str, seconds: float) -> dict:
    """How fast the driver (our code and its library) produces complete 38-output updates,
    counted at an unpaced far side; the rate reached on the real bus is the smaller of that
    and the bus bound.  (A paced pty cannot stand in for the bus here: its 14 KB buffer
    lets the writer run ahead and then blocks it for half a second at a time.)"""
    s = Setup(kind, paced=False)
    try:
        s.driver.open()
        base = s.updates_seen()
        k, t0 = 0, time.monotonic()
        # a sweep where every output changes every update (the worst case for the PCA9685)
        while time.monotonic() - t0 < seconds:
            angles = np.full(36, 40.0 * np.sin(k * 0.05)) + (k % 2) * 0.5
            s.driver.write(s.cal.to_outputs(angles, np.zeros(2)))
            k += 1
        t_write = time.monotonic() - t0
        deadline = time.monotonic() + 2.0
        while s.updates_seen() - base < k and time.monotonic() < deadline:
            time.sleep(0.01)  # the far side decodes what is queued
        t_all = time.monotonic() - t0
        seen = s.updates_seen() - base
        cpu = seen / t_all
        bound = s.driver.bus_bytes_per_s / s.driver.bytes_per_update if s.driver.bus_bytes_per_s else None
        reached = cpu if bound is None else min(cpu, bound)
        return {"driver": kind, "bytes_per_update": s.driver.bytes_per_update,
                "bus_bytes_per_s": s.driver.bus_bytes_per_s, "bus_bound_hz": bound,
                "driver_hz": cpu, "updates_decoded": seen, "updates_written": k,
                "reached_hz": reached,
                "bound_by": "cpu" if bound is None or cpu < bound else "bus",
                "ratio_driver_to_bus": None if not bound else cpu / bound,
                "write_s": t_write}
    finally:
        s.close()


def paced_rate(kind: str, seconds: float) -> dict:
    """Updates a second through a fake paced to the real bus, for the drivers whose every
    transfer waits for the bus (I²C transactions; a Dynamixel Sync Write then Sync Read):
    the rate reached on that bus, against the bound from the bytes."""
    s = Setup(kind, paced=True)
    try:
        s.driver.open()
        k, failed, t0 = 0, 0, time.monotonic()
        while time.monotonic() - t0 < seconds:
            angles = np.full(36, 40.0 * np.sin(k * 0.05)) + (k % 2) * 0.5
            s.driver.write(s.cal.to_outputs(angles, np.zeros(2)))
            if kind == "dynamixel" and s.driver.read_outputs() is None:
                failed += 1  # the SDK's packet timeout (40 ms) ran out: a lost read
            k += 1
        rate = k / (time.monotonic() - t0)
        if kind == "dynamixel":
            bytes_per = s.driver.bytes_per_update + s.driver.bytes_per_read
        else:
            bytes_per = s.driver.bytes_per_update
        bound = s.driver.bus_bytes_per_s / bytes_per
        return {"driver": kind, "what": "sync write + sync read" if kind == "dynamixel" else
                "38 channels changed", "bytes": bytes_per, "bound_hz": bound, "reached_hz": rate,
                "ratio": rate / bound, "failed_reads": failed, "updates": k}
    finally:
        s.close()


def latency(kind: str, samples: int, rate_hz: float) -> dict:
    from protocols.board.runtime import BoardRuntime
    from protocols.links.transport import LoopPair

    s = Setup(kind)
    pair = LoopPair()
    runtime = BoardRuntime(pair.b, s.driver, rate_hz=rate_hz)
    runtime.start()
    enc = codec.Encoder()
    stop = threading.Event()
    lock = threading.Lock()  # one writer at a time on the loop:// port (and the encoder)

    def send(*msgs):
        with lock:
            data = b"".join(enc.encode(x) for x in msgs)
            t = time.monotonic()
            pair.a.write(data)
        return t

    def heartbeats():
        while not stop.is_set():
            send(m.Heartbeat())
            stop.wait(0.05)

    def drain():  # read the board's telemetry, as a controller does (loop:// holds 4 KB)
        while not stop.is_set():
            pair.a.read(0.05)

    drainer = threading.Thread(target=drain, daemon=True)
    drainer.start()

    try:
        send(m.Heartbeat(), m.ArmDisarm(True))
        hb = threading.Thread(target=heartbeats, daemon=True)
        hb.start()
        time.sleep(0.2)
        lat = []
        missed = 0
        angle = 5.0
        neutral = float(s.cal.neutral[0])
        per = float(s.cal.per_unit[0])
        for _ in range(samples):
            angle = -angle  # ±5°: one step at the servo rate (600°/s · 20 ms = 12°)
            want = neutral + per * angle
            t_in = send(m.RaySetpoints(tuple([int(angle * 100)] + [0] * 35)))
            time.sleep(random.uniform(0.06, 0.1))  # then look it up in the far side's log
            t_out = s.arrival(t_in, want, max(0.6, per * 0.6))
            if t_out is not None:
                lat.append(t_out - t_in)
            else:
                missed += 1
        stats = runtime.stats.summary()
        return {"driver": kind, "rate_hz_set": rate_hz, "samples": len(lat), "missed": missed,
                "errors": runtime.errors[:3],
                "latency_median_ms": float(np.median(lat)) * 1e3 if lat else None,
                "latency_p99_ms": float(np.percentile(lat, 99)) * 1e3 if lat else None,
                "board_latency_median_ms": stats["latency_median_ms"],
                "board_latency_p99_ms": stats["latency_p99_ms"],
                "write_median_ms": stats["write_median_ms"], "write_p99_ms": stats["write_p99_ms"],
                "loop_rate_hz": stats["rate_hz"], "period_p99_ms": stats["period_p99_ms"],
                "overruns": stats["overruns"]}
    finally:
        stop.set()
        runtime.stop()
        drainer.join(2)
        pair.close()
        s.close()


def _hog(seconds):
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        x += 1


def loop_under_load(rate_hz: float, seconds: float, hogs: int) -> dict:
    from protocols.board.runtime import BoardRuntime
    from protocols.links.transport import LoopPair

    out = {}
    for label, n in (("unloaded", 0), (f"{hogs} CPU hogs", hogs)):
        s = Setup("sim")
        pair = LoopPair()
        runtime = BoardRuntime(pair.b, s.driver, rate_hz=rate_hz).start()
        procs = [multiprocessing.Process(target=_hog, args=(seconds + 0.5,)) for _ in range(n)]
        for p in procs:
            p.start()
        time.sleep(seconds)
        st = runtime.stats.summary()
        runtime.stop()
        for p in procs:
            p.join()
        pair.close()
        out[label] = {"rate_hz": st["rate_hz"], "period_median_ms": st["period_median_ms"],
                      "period_p99_ms": st["period_p99_ms"], "overruns": st["overruns"]}
    loaded = out[f"{hogs} CPU hogs"]["rate_hz"]
    out["ratio_loaded_to_unloaded"] = loaded / out["unloaded"]["rate_hz"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--hogs", type=int, default=2)
    ap.add_argument("--json")
    args = ap.parse_args()
    print(f"load: {open('/proc/loadavg').read().split()[:3]}")
    report = {"max_rate": [], "latency": []}
    for kind in ("maestro", "pca9685", "dynamixel", "sim"):
        r = max_rate(kind, args.seconds)
        report["max_rate"].append(r)
        bound = "-" if r["bus_bound_hz"] is None else f"{r['bus_bound_hz']:.0f}"
        ratio = "-" if r["ratio_driver_to_bus"] is None else f"{r['ratio_driver_to_bus']:.2f}"
        print(f"{kind:9} {r['bytes_per_update']:4d} B/update  bus bound {bound:>6} Hz  "
              f"driver {r['driver_hz']:8.0f} updates/s (ratio to bus bound {ratio})  "
              f"-> reached {r['reached_hz']:.0f} Hz, bound by the {r['bound_by']}")
    report["paced"] = []
    for kind in ("pca9685", "dynamixel"):
        r = paced_rate(kind, args.seconds)
        report["paced"].append(r)
        print(f"{kind:9} on the paced bus ({r['what']}, {r['bytes']} B): {r['reached_hz']:.0f} "
              f"updates/s against the bound {r['bound_hz']:.0f} Hz (ratio {r['ratio']:.2f})"
              + (f", {r['failed_reads']} of {r['updates']} reads lost" if r["failed_reads"] else ""))
    for kind in ("maestro", "pca9685", "dynamixel", "sim"):
        r = latency(kind, args.samples, args.rate)
        report["latency"].append(r)
        print(f"{kind:9} frame-in -> far side: median {r['latency_median_ms']:.2f} ms, p99 "
              f"{r['latency_p99_ms']:.2f} ms ({r['samples']} samples, {r['missed']} missed, "
              f"{args.rate:g} Hz loop); "
              f"driver write median {r['write_median_ms']:.2f} ms p99 {r['write_p99_ms']:.2f} ms; "
              f"loop {r['loop_rate_hz']:.1f} Hz, overruns {r['overruns']}"
              + (f"; errors {r['errors']}" if r["errors"] else ""))
    r = loop_under_load(args.rate, 5.0, args.hogs)
    report["loop_under_load"] = r
    for label, v in r.items():
        if isinstance(v, dict):
            print(f"servo loop {label:12}: {v['rate_hz']:.2f} Hz, period median "
                  f"{v['period_median_ms']:.2f} ms, p99 {v['period_p99_ms']:.2f} ms, overruns {v['overruns']}")
    print(f"servo loop rate loaded / unloaded: {r['ratio_loaded_to_unloaded']:.4f}")
    print(f"load after: {open('/proc/loadavg').read().split()[:3]}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)


if __name__ == "__main__":
    main()
