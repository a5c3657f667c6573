"""``sim identify`` on a tlog of a ``sim excite`` plan flown through ``mavlink serve`` against
the sensor-level board (issue 26's Must-show), beside the same run's truth (the floor).

1. a hidden truth: the model4 preset with its six drag and damping coefficients (Cx, Cy, Cz,
   Cφ, Cθ, Cψ, Eq. 4.26) each scaled by a seeded ×0.85 or ×1.15, so recovering the preset
   fails the 5 % criterion by three times over;
2. a plan: ``squidctl sim excite --duration D --seed S --box 8,4,4`` (a towing-tank-sized box,
   designed on the preset as a user would); its caudal commands (pitch and mixed segments)
   are not flown -- the bridge takes none from a GCS -- so those segments fly their waves with
   the caudal at 0°, which is what the tlog then says;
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
   with ``--no-heading-offset`` and with ``--heading-offset`` (a constant heading offset per
   log estimated with the coefficients, the default); beside them, the same rows and commands
   (the tlog reader's) with (a) the tlog's pose but its heading moved by its mean error
   against the truth (what the BNO055's heading bias costs, a diagnostic that uses the
   truth) and (b) the board's true pose (the floor, also with the offset estimated: it
   should find ≈ 0), identified the same way.

Printed: per coefficient truth, preset and the five estimates with their errors; the
identified heading offsets against the tlog heading's mean error against the truth; the
tlog pose's RMS error against the truth (what the estimator adds).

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
    from sim.model.params import dumps_toml, load_preset

    base = load_preset()
    rng = np.random.default_rng(3000 + seed)
    values = {k: float(getattr(base, k) * rng.choice([0.85, 1.15])) for k in DRAG}
    path.write_text(dumps_toml(base.replace(
        source=f"hidden truth, seed {seed} (benchmarks/identify_from_tlog.py)", **values)),
        encoding="utf-8")
    return values


def plan_waves(plan: Path):
    """The plan's segments as (duration s, the 8 SQUID_FIN_WAVE fields), and the seconds of
    it whose caudal command is not flown: the bridge takes no caudal command from a GCS, so
    those segments fly their fin waves with the caudal at 0° -- what the board applies and
    the tlog reader says (the flight is not the plan there, the log is still the flight)."""
    from sim.runs.scenario import load_scenario

    out, caudal_s = [], 0.0
    for seg in load_scenario(plan).segments:
        c = seg.command
        if c.caudal_deg != 0.0:
            caudal_s += seg.duration_s
        out.append((seg.duration_s, (c.right.freq_hz, c.right.amplitude_deg, c.right.center_deg,
                                     c.right.wave_number, c.left.freq_hz, c.left.amplitude_deg,
                                     c.left.center_deg, c.left.wave_number)))
    return out, caudal_s


def fly(port: int, waves, coast_s: float = 5.0) -> dict:
    """Be the ground station on udpin:127.0.0.1:PORT and fly ``waves``; returns counts."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    from protocols.wire.dialect import load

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
        proc.send_signal(signal.SIGTERM)  # both end as on Ctrl-C: logs closed and renamed
        # (not SIGINT: a process started in the background ignores it)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err


def _write_log_csv(out: Path, time_s, pose, commands) -> None:
    from sim.model import sixdof

    c = commands
    table = np.column_stack([time_s, pose[:, :3], np.degrees(pose[:, 3:]),
                             c[:, sixdof.C_NR], np.degrees(c[:, sixdof.C_AMP_R]),
                             np.degrees(c[:, sixdof.C_CEN_R]), c[:, sixdof.C_NL],
                             np.degrees(c[:, sixdof.C_AMP_L]), np.degrees(c[:, sixdof.C_CEN_L])])
    header = ("time_s,X_m,Y_m,Z_m,phi_deg,theta_deg,psi_deg,right_freq_hz,right_amplitude_deg,"
              "right_center_deg,left_freq_hz,left_amplitude_deg,left_center_deg")
    np.savetxt(out, table, delimiter=",", header=header, comments="", fmt="%.9g")


def diagnostic_logs(tlog: Path, truth: Path, work: Path):
    """The tlog reader's rows and commands (1) with the truth's pose (the floor:
    ``truth_pose.csv``) and (2) with the tlog's pose but its heading moved by its mean error
    against the truth (``tlog_heading_fixed.csv``: what the IMU's heading bias costs).
    Returns the tlog pose's RMS error (m ×3, deg ×3) and mean heading error (deg)."""
    from protocols.board.sensors.simulated import read_truth
    from protocols.ground.tlog import read_tlog_on_vehicle_clock
    from sim.model.params import load_preset

    start_s, log = read_tlog_on_vehicle_clock(tlog, load_preset())
    t, states = read_truth(truth)
    board_t = start_s + log.time_s
    keep = board_t <= t[-1]
    pose = np.column_stack([np.interp(board_t[keep], t, states[:, i]) for i in range(6)])
    _write_log_csv(work / "truth_pose.csv", log.time_s[keep], pose, log.commands[keep])
    error = log.pose[keep] - pose
    fixed = log.pose[keep].copy()
    fixed[:, 5] -= error[:, 5].mean()
    _write_log_csv(work / "tlog_heading_fixed.csv", log.time_s[keep], fixed, log.commands[keep])
    rms = np.sqrt(np.mean(error ** 2, axis=0))
    return rms[:3], np.degrees(rms[3:]), float(np.degrees(error[:, 5].mean()))


def identify(log: Path, keys: str, heading_offset: bool) -> dict:
    started = time.perf_counter()
    out = json.loads(squidctl("sim", "identify", str(log), "--estimate", keys, "--format", "json",
                              "--heading-offset" if heading_offset else "--no-heading-offset"))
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
        waves, caudal_s = plan_waves(plan)
        print(f"plan: {len(waves)} segments; {caudal_s:.1f} s of them command the caudal fin, "
              "flown with it at 0° (no caudal command through the bridge)")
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
        pos_rms, att_rms, heading_bias = diagnostic_logs(tlog, work / "truth.csv", work)
        print("tlog pose (the bridge's estimate) against the truth, RMS: position "
              + ", ".join(f"{v * 1000:.1f}" for v in pos_rms) + " mm; attitude "
              + ", ".join(f"{v:.2f}" for v in att_rms)
              + f" deg (heading mean {heading_bias:+.2f}°)")
        keys = ",".join(DRAG)
        results = {"tlog": identify(tlog, keys, False),
                   "tlog +offset": identify(tlog, keys, True),
                   "heading fixed": identify(work / "tlog_heading_fixed.csv", keys, False),
                   "truth pose": identify(work / "truth_pose.csv", keys, False),
                   "truth +offset": identify(work / "truth_pose.csv", keys, True)}
        from sim.model.params import load_preset

        base = load_preset()
        print("identify wall (whole processes): " + ", ".join(
            f"{name} {r['wall_s']:.1f} s" for name, r in results.items()))
        print(f"  {'coefficient':20s} {'truth':>9s} {'preset':>9s} {'p. err':>7s}"
              + "".join(f" {name:>14s} {'err':>7s}" for name in results))
        worst = 0.0
        for key in DRAG:
            t = truth[key]
            row = (f"  {key:20s} {t:9.4g} {getattr(base, key):9.4g} "
                   f"{getattr(base, key) / t - 1:+7.1%}")
            for r in results.values():
                est = r["coefficients"][key]["estimate"]
                row += f" {est:14.4g} {est / t - 1:+7.2%}"
            worst = max(worst, abs(results["tlog +offset"]["coefficients"][key]["estimate"] / t
                                   - 1))
            print(row)
        for name, result in results.items():
            for entry in result.get("heading_offset") or []:
                truth_offset = heading_bias if name.startswith("tlog") else 0.0
                print(f"  heading offset ({name}): {entry['estimate']:+.3f}° [{entry['ci95'][0]:+.3f}"
                      f", {entry['ci95'][1]:+.3f}] (first estimate {entry['first_estimate']:+.3f}°)"
                      f"; the logged heading's mean error against the truth {truth_offset:+.3f}°")
        for name, result in results.items():
            for warning in result["warnings"]:
                print(f"  warning ({name}): {warning}")
            e = result["fit_replay"][0]
            print(f"  replay ({name}): position RMS base {e['base_position_rms_m']:.4f} m, "
                  f"fitted {e['fitted_position_rms_m']:.4f} m; attitude base "
                  f"{e['base_attitude_rms_deg']:.2f}°, fitted {e['fitted_attitude_rms_deg']:.2f}°")
        print(f"worst drag error from the tlog, heading offset estimated, {worst:.2%}: "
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
