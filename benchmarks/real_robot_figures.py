"""Issue 23's figures against a board that measures like the real one, its truth log the referee.

The board is the emulator with simulated sensors on its own clock (``board emulate --sensors
sim``: MS5837 pressure, BNO055 attitude, default noise; a 1 Hz position fix where asked), in this
process over a loop:// pair; ``mavlink serve``'s bridge (``protocols.ground.gcs_bridge.GcsBridge``) serves
it to a pymavlink ground station on 127.0.0.1, which flies each case with MANUAL_CONTROL and
DO_SET_MODE as QGroundControl or MAVProxy would.  Scores come from the emulator's true state
(the controller never sees it):

* depth hold: MANUAL x 700, z 200 for 10 s (a dive, as issue 23 reports it), then ALT_HOLD with
  neutral sticks for 40 s: the largest distance from the depth at engagement, and the rms
  after 15 s of settling; the heading's rms change over the same hold (ALT_HOLD holds it);
* estimation: IMU + depth only, MANUAL straight (x 700, 20 s), turn (x 500, r 400, 15 s) and
  brake (x -1000, 2 s, then neutral 8 s): rms error of the estimated surge speed, and the
  dead-reckoned position's drift at 60 s;
* station keeping: the 1 Hz fix (σ 5 cm) enabled; swim 10 s, then POSHOLD with neutral sticks
  for 40 s: the largest distance from where it engaged after 15 s of settling.

Each case runs nominal, in a 0.05 m/s current (depth hold and station keeping), and with the
emulator's model perturbed (drag, lift and added mass x U(0.7, 1.3), seeds 1-3) while the
estimator and the autopilot use the preset.  About 4 minutes a case set on 2 cores.

    python benchmarks/real_robot_figures.py [--cases depth,estimate,station] [--seeds 1,2,3]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import threading
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)  # the repository: its tests package holds the ground station

from protocols.board.sensors.simulated import SensorConfig, TruthLog, read_truth  # noqa: E402
from protocols.client.vehicle import in_process_sensor_board  # noqa: E402
from protocols.ground.gcs_bridge import GcsBridge, GcsLink  # noqa: E402
from sim.model.params import load_preset  # noqa: E402
from sim.runs.assist import perturbed_params  # noqa: E402
from tests.support.ground import Client  # noqa: E402
from tests.support.net import free_udp_port  # noqa: E402


class Flight:
    """A sensor-level board + the bridge in a thread + a pymavlink station; the estimate the
    bridge acts on is sampled at 10 Hz beside the board's clock."""

    def __init__(self, config, board_params=None, current=None):
        self.dir = tempfile.mkdtemp(prefix="squid_fig_")
        self.truth_path = os.path.join(self.dir, "truth.csv")
        self.vehicle = in_process_sensor_board(config, board_params=board_params,
                                               current=current, truth=TruthLog(self.truth_path))
        port = free_udp_port()
        self.client = Client(port)
        self.bridge = GcsBridge(self.vehicle, GcsLink(f"udpout:127.0.0.1:{port}"))
        self.thread = threading.Thread(target=self.bridge.serve, kwargs={"duration_s": 600},
                                       daemon=True)
        self.thread.start()
        self.client.wait("HEARTBEAT", 5.0)
        self.samples: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.marks: dict[str, float] = {}

    def board_time(self) -> float:
        return self.vehicle.emulator.model_time_s

    def fly(self, seconds: float, **sticks) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.client.manual(**sticks)
            self.client.heartbeat()
            est = self.vehicle.estimate()
            self.samples.append((est.time_s, est.mean.copy(), est.sigma.copy()))
            time.sleep(0.1)
            self.client.pump()

    def mode(self, number: int) -> int:
        for _ in range(3):
            self.client.conn.mav.command_long_send(1, 1, 176, 0, 1, number, 0, 0, 0, 0, 0)
            try:
                ack = self.client.wait("COMMAND_ACK", 2.0, lambda m: m.command == 176)
                return ack.result
            except AssertionError:
                continue
        raise RuntimeError("no answer to DO_SET_MODE")

    def mark(self, name: str) -> None:
        self.marks[name] = self.board_time()

    def close(self):
        self.bridge.stop()
        self.thread.join(5)
        self.client.close()
        self.bridge.close()
        self.vehicle.close()  # also commits the truth log
        return read_truth(self.truth_path)


def _arm(f: Flight) -> None:
    if f.client.arm().result != 0:
        raise RuntimeError("the board did not arm")


def depth_case(config, board_params=None, current=None) -> dict:
    f = Flight(config, board_params, current)
    try:
        f.fly(1.5)  # disarmed at the surface: the surface pressure is taken
        _arm(f)
        f.fly(10.0, x=700, z=200)
        if f.mode(2) != 0:
            raise RuntimeError("ALT_HOLD refused")
        f.mark("engage")  # the depth to hold: where the vehicle was when the mode engaged
        f.fly(40.0)
        f.mark("end")
    finally:
        t, s = f.close()
    engage = np.searchsorted(t, f.marks["engage"])
    hold = (t >= f.marks["engage"]) & (t <= f.marks["end"])
    settled = (t >= f.marks["engage"] + 15.0) & (t <= f.marks["end"])
    depth = -s[:, 2]
    err = depth - depth[engage]
    psi = np.degrees(s[:, 5] - s[engage, 5])
    return {"engaged_at_depth_m": float(depth[engage]),
            "largest_depth_error_cm": float(100 * np.abs(err[hold]).max()),
            "rms_after_settling_cm": float(100 * math.sqrt(np.mean(err[settled] ** 2))),
            "heading_rms_deg": float(math.sqrt(np.mean(psi[hold] ** 2)))}


def estimate_case(config, board_params=None, current=None) -> dict:
    f = Flight(config, board_params, current)
    try:
        f.fly(1.5)
        _arm(f)
        f.mark("start")
        f.fly(20.0, x=700)
        f.fly(15.0, x=500, r=400)
        f.fly(2.0, x=-1000)
        f.fly(23.0)
        f.mark("end")
    finally:
        t, s = f.close()
    times = np.array([x[0] for x in f.samples])
    mean = np.array([x[1] for x in f.samples])
    use = (times >= f.marks["start"]) & (times <= f.marks["end"])
    i = np.searchsorted(t, times[use]).clip(0, len(t) - 1)
    u_err = mean[use, 6] - s[i, 6]
    drift = np.hypot(mean[use, 0] - s[i, 0], mean[use, 1] - s[i, 1])
    elapsed = times[use] - f.marks["start"]
    at60 = drift[np.searchsorted(elapsed, 60.0) - 1] if elapsed[-1] >= 59.0 else drift[-1]
    return {"surge_rms_error_m_s": float(math.sqrt(np.mean(u_err ** 2))),
            "surge_largest_error_m_s": float(np.abs(u_err).max()),
            "position_drift_at_60s_m": float(at60),
            "track_length_m": float(np.sum(np.hypot(np.diff(s[:, 0]), np.diff(s[:, 1]))))}


def station_case(config, board_params=None, current=None) -> dict:
    f = Flight(config, board_params, current)
    try:
        f.fly(1.5)
        _arm(f)
        f.fly(10.0, x=600)
        if f.mode(16) != 0:
            raise RuntimeError("POSHOLD refused")
        f.mark("engage")
        f.fly(40.0)
        f.mark("end")
    finally:
        t, s = f.close()
    engage = np.searchsorted(t, f.marks["engage"])
    settled = (t >= f.marks["engage"] + 15.0) & (t <= f.marks["end"])
    drift = np.hypot(s[:, 0] - s[engage, 0], s[:, 1] - s[engage, 1])
    settle_point = np.argmax(settled)
    wander = np.hypot(s[:, 0] - s[settle_point, 0], s[:, 1] - s[settle_point, 1])
    return {"largest_distance_from_engagement_after_settling_m": float(drift[settled].max()),
            "largest_drift_after_settling_m": float(wander[settled].max())}


CASES = {"depth": depth_case, "estimate": estimate_case, "station": station_case}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cases", default="depth,estimate,station")
    parser.add_argument("--seeds", default="1,2,3")
    args = parser.parse_args()
    preset = load_preset()
    base = SensorConfig.load()
    with_fix = SensorConfig.load(position={"enabled": True})
    for name in args.cases.split(","):
        config = with_fix if name == "station" else base
        runs = [("nominal", None, None)]
        if name in ("depth", "station"):
            runs.append(("current 0.05 m/s", None, (0.05, 0.0, 0.0)))
        for seed in (int(s) for s in args.seeds.split(",") if s):
            runs.append((f"perturbed seed {seed}", perturbed_params(preset, seed)[0], None))
        for label, board_params, current in runs:
            started = time.monotonic()
            result = CASES[name](config, board_params, current)
            figures = ", ".join(f"{k} {v:.4g}" for k, v in result.items())
            print(f"{name:8s} {label:20s} {figures}  ({time.monotonic() - started:.0f} s)",
                  flush=True)


if __name__ == "__main__":
    main()
