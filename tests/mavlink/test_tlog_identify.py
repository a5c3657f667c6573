"""``sim identify`` on a tlog of ``mavlink serve`` (issue 26): the reader
(``protocols.ground.tlog.read_tlog``) on a tlog recorded through the bridge against the sensor-level
board, its frames against the board's truth, its refusals, and the safety rules of the
bridge's direct fin command (our SQUID_FIN_WAVE from a ground station)."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from protocols.ground.tlog import TlogWriter, read_tlog, read_tlog_on_vehicle_clock, tlog_records
from sim.core.errors import InputError
from sim.model.params import load_preset
from tests.support.ground import start_bridge, stop_bridge
from tests.support.net import free_udp_port

pytestmark = pytest.mark.slow  # bridges on the wall clock (tests/conftest.py)

MSG_LOCAL_POSITION_NED = 32
TTL_S = 0.6  # FS_PILOT_TIMEOUT set for the recording: a short flight still shows the expiry
# two waves that turn, dive and roll: every axis of the conversion moves
WAVE_A = (1.5, 40.0, 15.0, 1.0, 0.5, 40.0, 15.0, 1.0)
WAVE_B = (0.5, 35.0, -10.0, 1.0, 1.5, 35.0, 10.0, 1.0)
REFUSED = (1.2, 30.0, 0.0, 1.0, 1.2, 30.0, 0.0, 1.0)  # sent before arming: must do nothing


def _dialect():
    from protocols.wire.dialect import load

    return load()


def _send_wave(conn, wave, target_system=1, target_component=1):
    conn.mav.send(_dialect().MAVLink_squid_fin_wave_message(target_system, target_component,
                                                            *wave))


def _fly(client, wave, seconds):
    """The wave at 20 Hz and a GCS heartbeat every 0.1 s, as a script flying a plan does."""
    end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < end:
        _send_wave(client.conn, wave)
        if k % 2 == 0:
            client.heartbeat()
        k += 1
        time.sleep(0.05)
        client.pump()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 6 s tlog of the bridge over the in-process sensor-level board with a tank tracker,
    and that board's truth."""
    from protocols.board.sensors.simulated import SensorConfig, TruthLog
    from protocols.client.vehicle import in_process_sensor_board

    root = tmp_path_factory.mktemp("tlog")
    tlog, truth = root / "flight.tlog", root / "truth.csv"
    config = SensorConfig.load(position={"enabled": True, "rate_hz": 10.0, "noise_m": 0.005,
                                         "latency_s": 0.05})
    served = start_bridge(vehicle=in_process_sensor_board(config, truth=TruthLog(truth)),
                          tlog=TlogWriter(tlog))
    try:
        c = served.client
        c.heartbeat()
        c.conn.mav.param_set_send(1, 1, b"FS_PILOT_TIMEOUT", TTL_S, 9)
        c.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "FS_PILOT_TIMEOUT")
        c.conn.mav.command_long_send(1, 1, 511, 0, MSG_LOCAL_POSITION_NED, 100_000, 0, 0, 0, 0, 0)
        c.wait("COMMAND_ACK", 2.0, lambda m: m.command == 511)
        _fly(c, REFUSED, 0.3)
        assert c.arm().result == 0
        _fly(c, WAVE_A, 1.5)
        _fly(c, WAVE_B, 1.5)
        end = time.monotonic() + 1.5  # the GCS stops sending waves, keeps its heartbeat
        while time.monotonic() < end:
            c.heartbeat()
            time.sleep(0.1)
        c.pump()
        events = [text for _, text in served.bridge.events]
    finally:
        stop_bridge(served)
    return tlog, truth, events


def test_the_bridge_refused_the_wave_before_arming_once(recorded):
    _, _, events = recorded
    refusals = [e for e in events if e.startswith("SQUID_FIN_WAVE ignored")]
    assert refusals == ["SQUID_FIN_WAVE ignored: disarmed"]  # six frames, one STATUSTEXT
    assert any("lost manual control" in e for e in events)  # the waves stopped: failsafe too


def test_tlog_pose_is_the_truth_in_the_models_frame(recorded):
    from protocols.board.sensors.simulated import read_truth

    tlog, truth, _ = recorded
    params = load_preset()
    start, log = read_tlog_on_vehicle_clock(tlog, params)
    assert log.sample_s == pytest.approx(0.1)  # the LOCAL_POSITION_NED interval asked for
    t_truth, states = read_truth(truth)
    board_t = start + log.time_s
    # the estimator's first second after its first position fix is its transient (up to 3 cm
    # ahead, measured), not the reader's: compared from then on
    inside = (board_t <= t_truth[-1]) & (log.time_s >= 1.0)
    expected = np.column_stack([np.interp(board_t[inside], t_truth, states[:, i])
                                for i in range(6)])
    error = log.pose[inside] - expected
    excursion = np.ptp(expected, axis=0)
    # the flight moves every channel well beyond the error, so a flipped sign would show
    position_rms = np.sqrt(np.mean(error[:, :3] ** 2, axis=0))
    angle_rms_deg = np.degrees(np.sqrt(np.mean(error[:, 3:] ** 2, axis=0)))
    # the tracker's 5 mm at 10 Hz, filtered by the estimator (measured 2-15 mm RMS in X, most
    # of it its lag behind a vehicle gathering speed)
    assert np.all(position_rms < 0.025), position_rms
    # the heading carries the simulated BNO055's bias (2°) and drift; roll and pitch its noise
    assert np.all(angle_rms_deg < [0.2, 0.2, 3.0]), angle_rms_deg
    # every channel moved well beyond its error less its mean (a constant offset is the
    # compass's bias, not the reader's): a flipped sign or axis would show.  The heading's
    # excursion varies with how the own-clock flight falls (7-15 degrees measured)
    scatter = np.sqrt(np.mean((error - error.mean(axis=0)) ** 2, axis=0))
    assert np.all(scatter < 0.25 * excursion), (scatter, excursion)
    assert math.degrees(excursion[5]) > 5 and excursion[0] > 0.2


def test_tlog_fin_commands_are_the_waves_in_force(recorded):
    from sim.model import sixdof

    tlog, _, _ = recorded
    log = read_tlog(tlog, load_preset())
    freq = log.commands[:, [sixdof.C_NR, sixdof.C_NL]]
    runs = []  # (right N, left N, rows) in order
    for row in freq:
        key = (round(float(row[0]), 3), round(float(row[1]), 3))
        if runs and runs[-1][:2] == key:
            runs[-1] = (*key, runs[-1][2] + 1)
        else:
            runs.append((*key, 1))
    # the refused wave never counts; A for 1.5 s, B for 1.5 s + the timeout it is held after
    # the GCS stops, then flat (the rows start at the position's first fix, or 1 s before the
    # first wave in force)
    if runs[0][:2] == (0.0, 0.0):
        runs = runs[1:]
    assert [r[:2] for r in runs] == [(WAVE_A[0], WAVE_A[4]), (WAVE_B[0], WAVE_B[4]), (0.0, 0.0)]
    assert abs(runs[1][2] - (15 + TTL_S * 10)) <= 2 and runs[2][2] >= 5
    b = log.commands[len(log.commands) - runs[2][2] - 1]
    assert math.degrees(b[sixdof.C_CEN_R]) == pytest.approx(WAVE_B[2], abs=1e-4)
    assert math.degrees(b[sixdof.C_CEN_L]) == pytest.approx(WAVE_B[6], abs=1e-4)
    assert math.degrees(b[sixdof.C_AMP_R]) == pytest.approx(WAVE_B[1], abs=1e-4)
    assert np.all(log.commands[:, sixdof.C_BG] == load_preset().bg_m)


def _without(tlog, out, drop):
    """A copy of ``tlog`` without the frames ``drop(message)`` picks (what a tlog of a board
    that never sent them holds)."""
    mav = _dialect().MAVLink(None)
    kept = bytearray()
    for stamp, frame in tlog_records(tlog):
        try:
            msg = mav.decode(bytearray(frame))
        except Exception:
            msg = None
        if msg is None or not drop(msg):
            kept += struct.pack(">Q", int(stamp * 1e6)) + frame
    out.write_bytes(bytes(kept))
    return out


def test_a_tlog_without_position_says_how_to_get_one(recorded, tmp_path):
    tlog, _, _ = recorded
    bad = _without(tlog, tmp_path / "nopos.tlog", lambda m: m.get_type() == "LOCAL_POSITION_NED")
    with pytest.raises(InputError, match=r"no LOCAL_POSITION_NED.*enable \[position\]"):
        read_tlog(bad, load_preset())


def test_a_tlog_without_fin_commands_is_refused(recorded, tmp_path):
    tlog, _, _ = recorded
    bad = _without(tlog, tmp_path / "nowave.tlog", lambda m: m.get_type() == "SQUID_FIN_WAVE")
    with pytest.raises(InputError, match="no fin commands"):
        read_tlog(bad, load_preset())


def test_sim_identify_on_a_bad_tlog_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(b"\0" * 8 + b"not a frame at all" * 4)
    done = subprocess.run([sys.executable, "-m", "squidctl", "sim", "identify", str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a MAVLink telemetry log" in lines[0]


# --- the bridge's direct fin command: safety rules -------------------------------------------
class _Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


@pytest.fixture
def bridge():
    from protocols.client.vehicle import connect
    from protocols.ground.gcs_bridge import GcsBridge, GcsLink

    clock = _Clock()
    b = GcsBridge(connect("sim"), GcsLink(f"udpout:127.0.0.1:{free_udp_port()}"), clock=clock)
    b.test_clock = clock
    try:
        yield b
    finally:
        b.close()
        b.vehicle.close()


def _wave_msg(wave=WAVE_A, target_system=1, target_component=1):
    return _dialect().MAVLink_squid_fin_wave_message(target_system, target_component, *wave)


def _applied_hz(bridge):
    a = bridge.vehicle.status().applied
    return a.right_freq_hz, a.left_freq_hz


def test_a_wave_while_disarmed_moves_nothing_and_is_said_once(bridge):
    for _ in range(5):
        bridge.handle(_wave_msg())
        bridge.tick()
    assert _applied_hz(bridge) == (0.0, 0.0)
    said = [t for _, t in bridge.events if t.startswith("SQUID_FIN_WAVE")]
    assert said == ["SQUID_FIN_WAVE ignored: disarmed"]
    assert bridge.arm()
    bridge.tick()
    assert _applied_hz(bridge) == (0.0, 0.0)  # a wave from before the arming is not kept


def test_an_armed_wave_drives_and_goes_flat_when_the_gcs_stops(bridge):
    from protocols.ground import gcs_core

    bridge.failsafe.pilot_action = gcs_core.FS_PILOT_DISABLED  # the wave's own expiry alone
    assert bridge.arm()
    bridge.handle(_wave_msg())
    bridge.tick()
    assert _applied_hz(bridge) == pytest.approx((WAVE_A[0], WAVE_A[4]))
    timeout = bridge.failsafe.pilot_timeout_s
    bridge.test_clock.now += timeout - 0.05
    bridge.tick()
    assert _applied_hz(bridge) == pytest.approx((WAVE_A[0], WAVE_A[4]))  # still fresh
    bridge.test_clock.now += 0.1
    bridge.tick()
    assert _applied_hz(bridge) == (0.0, 0.0)  # stale: flat


def test_a_wave_is_dropped_by_a_disarm_and_not_revived_by_the_next_arm(bridge):
    assert bridge.arm()
    bridge.handle(_wave_msg())
    bridge.tick()
    bridge.disarm()
    bridge.tick()
    assert bridge.arm()
    bridge.tick()
    assert _applied_hz(bridge) == (0.0, 0.0)


def test_sticks_take_over_from_a_wave(bridge):
    d = _dialect()
    assert bridge.arm()
    bridge.handle(_wave_msg())
    bridge.tick()
    bridge.handle(d.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))  # centred sticks
    bridge.tick()
    assert _applied_hz(bridge) == (0.0, 0.0)


def test_waves_outside_the_envelope_or_not_for_us_are_ignored(bridge):
    from sim.model.envelope import envelope_for

    assert bridge.arm()
    bridge.handle(_wave_msg(target_system=0))  # a broadcast never moves a fin
    bridge.handle(_wave_msg(target_system=7))
    bridge.tick()
    assert _applied_hz(bridge) == (0.0, 0.0)
    env = envelope_for(bridge.param_table.params)
    too_wide = (1.0, 60.0, 40.0, 1.0, 0.5, 45.0, 0.0, 1.0)  # the codec's limits, not the servos'
    assert env.wave_problem("right", *too_wide[:4]) is not None
    bridge.handle(_wave_msg(too_wide))
    bridge.tick()
    assert _applied_hz(bridge) == (0.0, 0.0)
    assert any(t.startswith("SQUID_FIN_WAVE ignored: right") for _, t in bridge.events)


def test_a_wave_outside_manual_is_ignored(bridge):
    assert bridge.arm()
    assert bridge._set_mode(0)  # STABILIZE: the autopilot holds the attitude, not the GCS
    bridge.handle(_wave_msg())
    bridge.tick()
    assert any("MANUAL only" in t for _, t in bridge.events)
    assert _applied_hz(bridge) != pytest.approx((WAVE_A[0], WAVE_A[4]))


def test_a_motor_test_is_refused_while_a_gcs_wave_swims(bridge):
    d = _dialect()
    assert bridge.arm()
    bridge.handle(_wave_msg())
    bridge.tick()
    bridge.handle(d.MAVLink_command_long_message(1, 1, 209, 0, 1, 0, 1500, 0, 0, 2, 0))
    assert bridge.motor_test is None
    assert any("fins swimming (SQUID_FIN_WAVE)" in t for _, t in bridge.events)
