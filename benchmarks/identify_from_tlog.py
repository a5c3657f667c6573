"""``sim identify`` on a tlog of a ``sim excite`` plan flown through ``mavlink serve`` against
the sensor-level board (issue 26's Must-show), beside the same run's truth (the floor).

1. a hidden truth: the model4 preset with its six drag and damping coefficients (Cx, Cy, Cz,
   Cφ, Cθ, Cψ, Eq. 4.26) each scaled by a seeded ×0.85 or ×1.15, so recovering the preset
   fails the 5 % criterion by three times over;
2. a plan: ``squidctl sim excite --duration D --seed S --box 8,4,4`` (a towing-tank-sized box,
   designed on the preset as a user would);
3. ``squidctl board emulate --listen socket://127.0.0.1:0 --sensors sim:SENSORS.toml --truth
   truth.csv --params truth.toml`` -- the board that measures like the real one (its own clock;
   MS5837 depth, BNO055 attitude with its 2° heading bias and drift) with a tank tracker
   enabled in SENSORS.toml (``[position]``: 10 Hz, 5 mm, 50 ms latency, an optical tracker's
   class; the default 1 Hz / 5 cm fix is a USBL's), ``--dvl`` to add the DVL;
4. ``squidctl mavlink serve --target socket://... --gcs udpout:127.0.0.1:PORT --tlog
   flight.tlog``, its estimator on the preset (it does not know the truth);
5. this script is the ground station (pymavlink, as QGC or a user's script would be): GCS
   heartbeats, LOCAL_POSITION_NED asked at 10 Hz (MAV_CMD_SET_MESSAGE_INTERVAL), arm, then
   each plan segment's fin wave sent as SQUID_FIN_WAVE at 20 Hz for its duration, then flat
   fins for a few seconds and disarm;
6. ``squidctl sim identify flight.tlog --estimate <the six> --format json`` from the preset,
   and the floor: the same rows and commands (the tlog reader's) with the board's true pose
   in place of the bridge's estimate, identified the same way (``truth_pose.csv``).

Printed: per coefficient truth, preset, estimate from the tlog and from the truth, the errors;
the tlog pose's RMS error against the truth (what the estimator adds).

    python benchmarks/identify_from_tlog.py                     # 300 s plan, ~7 min
    python benchmarks/identify_from_tlog.py --dvl --keep /tmp/ift

Not a test: it flies in real time.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DRAG = ("drag_x_kg_m", "drag_y_kg_m", "drag_z_kg_m", "roll_damping_kg_m2",
        "pitch_damping_kg_m2", "yaw_damping_kg_m2")
MSG_LOCAL_POSITION_NED = 32
SEND_HZ = 20.0
TRACKER = """# a tank's optical tracker (benchmarks/identify_from_tlog.py): position fixes at 10 Hz
[position]
enabled = true
rate_hz = 10.0
noise_m = 0.005
latency_s = 0.05
"""
DVL = """[dvl]
enabled = true
"""


def squidctl_args(*args: str) -> list[str]:
    return [sys.executable, "-m", "squidctl", *args]


def squidctl(*args: str) -> str:
    done = subprocess.run(squidctl_args(*args), capture_output=True, text=True,
                          env={**os.environ, "COLUMNS": "160"})
    if done.returncode != 0:
        raise SystemExit(f"squidctl {' '.join(args)} failed: {done.stderr.strip()}")
    return done.stdout


def truth_params(path: Path, seed: int) -> dict[str, float]:
    from sim.params import dumps_toml, load_preset

    base = load_preset()
    rng = np.random.default_rng(3000 + seed)
    values = {k: float(getattr(base, k) * rng.choice([0.85, 1.15])) for k in DRAG}
    path.write_text(dumps_toml(base.replace(
        source=f"hidden truth, seed {seed} (benchmarks/identify_from_tlog.py)", **values)),
        encoding="utf-8")
    return values


def plan_waves(plan: Path):
    """The plan's segments as (duration s, the 8 SQUID_FIN_WAVE fields); a caudal command is
    refused (the bridge takes none from a GCS)."""
    from sim.scenario import load_scenario

    out = []
    for seg in load_scenario(plan).segments:
        c = seg.command
        if c.caudal_deg != 0.0:
            raise SystemExit(f"{plan}: a segment moves the caudal fin, which a ground station "
                             "cannot command through the bridge: use another --seed")
        out.append((seg.duration_s, (c.right.freq_hz, c.right.amplitude_deg, c.right.center_deg,
                                     c.right.wave_number, c.left.freq_hz, c.left.amplitude_deg,
                                     c.left.center_deg, c.left.wave_number)))
    return out


def fly(port: int, waves, coast_s: float = 5.0) -> dict:
    """Be the ground station on udpin:127.0.0.1:PORT and fly ``waves``; returns counts."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    from protocols.dialect_module import load

    mavutil.set_dialect("ardupilotmega")
    squid = load()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190)
    try:
        if conn.recv_match(type="HEARTBEAT", blocking=True, timeout=30) is None:
            raise SystemExit("no HEARTBEAT from mavlink serve")

        def heartbeat():
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)

        def command(number, *params, timeout=3.0):
            for _ in range(5):
                heartbeat()
                conn.mav.command_long_send(1, 1, number, 0, *params, *[0] * (7 - len(params)))
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout,
                                      condition=f"COMMAND_ACK.command=={number}")
                if ack is not None:
                    return ack.result
            raise SystemExit(f"no COMMAND_ACK for {number}")

        command(511, MSG_LOCAL_POSITION_NED, 1e6 / 10.0)
        time.sleep(2.0)  # the estimator's first fixes, at rest
        if command(400, 1) != 0:
            raise SystemExit("arming refused (see mavlink serve's STATUSTEXT)")
        sent = 0
        period = 1.0 / SEND_HZ
        due = time.monotonic()
        for duration, wave in waves + [(coast_s, (0.0, 45.0, 0.0, 1.0, 0.0, 45.0, 0.0, 1.0))]:
            end = due + duration
            while due < end - 1e-9:
                conn.mav.send(squid.MAVLink_squid_fin_wave_message(1, 1, *wave))
                if sent % int(SEND_HZ) == 0:
                    heartbeat()
                sent += 1
                due += period
                while conn.recv_match(blocking=False) is not None:
                    pass  # keep the socket drained
                time.sleep(max(0.0, due - time.monotonic()))
        command(400, 0)
        return {"waves_sent": sent}
    finally:
        conn.close()


def start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(squidctl_args(*args), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)  # as Ctrl-C: logs closed and renamed
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err


def truth_pose_csv(tlog: Path, truth: Path, out: Path) -> tuple[np.ndarray, np.ndarray]:
    """The tlog reader's rows and commands with the truth's pose (the floor); returns the
    tlog pose's RMS error against the truth (m, deg) per channel."""
    from protocols.sensors.simulated import read_truth
    from protocols.tlog import read_tlog_on_vehicle_clock
    from sim import sixdof
    from sim.params import load_preset

    start_s, log = read_tlog_on_vehicle_clock(tlog, load_preset())
    t, states = read_truth(truth)
    board_t = start_s + log.time_s
    keep = board_t <= t[-1]
    pose = np.column_stack([np.interp(board_t[keep], t, states[:, i]) for i in range(6)])
    c = log.commands[keep]
    table = np.column_stack([log.time_s[keep], pose[:, :3], np.degrees(pose[:, 3:]),
                             c[:, sixdof.C_NR], np.degrees(c[:, sixdof.C_AMP_R]),
                             np.degrees(c[:, sixdof.C_CEN_R]), c[:, sixdof.C_NL],
                             np.degrees(c[:, sixdof.C_AMP_L]), np.degrees(c[:, sixdof.C_CEN_L])])
    header = ("time_s,X_m,Y_m,Z_m,phi_deg,theta_deg,psi_deg,right_freq_hz,right_amplitude_deg,"
              "right_center_deg,left_freq_hz,left_amplitude_deg,left_center_deg")
    np.savetxt(out, table, delimiter=",", header=header, comments="", fmt="%.9g")
    error = log.pose[keep] - pose
    rms = np.sqrt(np.mean(error ** 2, axis=0))
    return rms[:3], np.degrees(rms[3:])


def identify(log: Path, keys: str) -> dict:
    started = time.perf_counter()
    out = json.loads(squidctl("sim", "identify", str(log), "--estimate", keys, "--format", "json"))
    out["wall_s"] = time.perf_counter() - started
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--duration", type=float, default=300.0, help="the plan [s]")
    parser.add_argument("--dvl", action="store_true", help="enable the simulated DVL too")
    parser.add_argument("--keep", type=Path, help="keep the files under this folder")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="identify_tlog_"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"identify from a tlog of mavlink serve (load average {os.getloadavg()[0]:.2f}, "
          f"{os.cpu_count()} cores): plan {args.duration:g} s seed {args.seed}, box 8x4x4 m, "
          f"sensors: depth, IMU, tank tracker 10 Hz / 5 mm{', DVL' if args.dvl else ''}")
    emulator = serve = None
    try:
        truth = truth_params(work / "truth.toml", args.seed)
        plan = work / "plan.toml"
        squidctl("sim", "excite", "--duration", f"{args.duration:g}", "--seed", str(args.seed),
                 "--box", "8,4,4", "--out", str(plan), "--format", "json")
        waves = plan_waves(plan)
        sensors = work / "sensors.toml"
        sensors.write_text(TRACKER + (DVL if args.dvl else ""), encoding="utf-8")
        emulator = start(["board", "emulate", "--listen", "socket://127.0.0.1:0", "--sensors",
                          f"sim:{sensors}", "--truth", str(work / "truth.csv"), "--params",
                          str(work / "truth.toml")])
        ready, _, _ = select.select([emulator.stdout], [], [], 60)
        if not ready:
            raise SystemExit("board emulate did not start")
        url = emulator.stdout.readline().strip()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))  # a free UDP port for the ground station
            port = probe.getsockname()[1]
        tlog = work / "flight.tlog"
        serve = start(["mavlink", "serve", "--target", url, "--gcs", f"udpout:127.0.0.1:{port}",
                       "--tlog", str(tlog)])
        flown = fly(port, waves)
        serve_err = stop(serve)
        serve = None
        emulator_err = stop(emulator)
        emulator = None
        if not tlog.exists() or not (work / "truth.csv").exists():
            raise SystemExit(f"logs missing: serve said {serve_err[-400:]}; emulator said "
                             f"{emulator_err[-400:]}")
        print(f"flown: {flown['waves_sent']} SQUID_FIN_WAVE at {SEND_HZ:g} Hz; tlog "
              f"{tlog.stat().st_size / 1e6:.1f} MB")
        pos_rms, att_rms = truth_pose_csv(tlog, work / "truth.csv", work / "truth_pose.csv")
        print("tlog pose (the bridge's estimate) against the truth, RMS: position "
              + ", ".join(f"{v * 1000:.1f}" for v in pos_rms) + " mm; attitude "
              + ", ".join(f"{v:.2f}" for v in att_rms) + " deg")
        keys = ",".join(DRAG)
        from_tlog = identify(tlog, keys)
        floor = identify(work / "truth_pose.csv", keys)
        from sim.params import load_preset

        base = load_preset()
        print(f"identify: tlog {from_tlog['wall_s']:.1f} s, truth pose {floor['wall_s']:.1f} s "
              "(whole processes)")
        print(f"  {'coefficient':20s} {'truth':>9s} {'preset':>9s} {'preset err':>10s} "
              f"{'from tlog':>10s} {'error':>8s} {'from truth':>10s} {'error':>8s}")
        worst = 0.0
        for key in DRAG:
            t = truth[key]
            est = from_tlog["coefficients"][key]["estimate"]
            flo = floor["coefficients"][key]["estimate"]
            worst = max(worst, abs(est / t - 1))
            print(f"  {key:20s} {t:9.4g} {getattr(base, key):9.4g} "
                  f"{getattr(base, key) / t - 1:+10.1%} {est:10.4g} {est / t - 1:+8.2%} "
                  f"{flo:10.4g} {flo / t - 1:+8.2%}")
        for name, result in (("tlog", from_tlog), ("truth pose", floor)):
            for warning in result["warnings"]:
                print(f"  warning ({name}): {warning}")
            e = result["fit_replay"][0]
            print(f"  replay ({name}): position RMS base {e['base_position_rms_m']:.4f} m, "
                  f"fitted {e['fitted_position_rms_m']:.4f} m; attitude base "
                  f"{e['base_attitude_rms_deg']:.2f}°, fitted {e['fitted_attitude_rms_deg']:.2f}°")
        print(f"worst drag error from the tlog {worst:.2%}: "
              f"{'within' if worst <= 0.05 else 'NOT within'} 5 % of the truth")
    finally:
        for proc in (serve, emulator):
            if proc is not None:
                stop(proc)
        print(f"load average now {os.getloadavg()[0]:.2f}")
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
