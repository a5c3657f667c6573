"""Every operator key against boards that measure like the real one (issue 23): ``board
serve --servos sim`` (no sensors at all) and the emulator's sensor-level board (``--sensors
sim``: pressure and attitude only).  Each key works or is refused with a reason, none crashes
the session, SPACE always stops the fins, and nothing unknown is shown or logged as a value."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import time

import numpy as np
import pytest

from sim.operator.realtime import read_log
from tests.support.boards import board_process, ready_line

SQUIDCTL = shutil.which("squidctl")


def test_every_key_against_board_serve_without_sensors(cli, tmp_path):
    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.links.board_server import SessionServerLink

    link = SessionServerLink("127.0.0.1", 0)
    driver = SimDriver(Calibration.default())
    runtime = BoardRuntime(link, driver, rate_hz=50.0).start()
    seen = []
    write = driver.write

    def spy(outputs):  # every update the servos were sent, with its time
        seen.append((time.monotonic(), np.array(outputs, dtype=float)))
        return write(outputs)

    driver.write = spy
    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n0 w\n0 w\n0 w\n0 w\n2.0 space\n3.0 h\n3.2 j\n3.4 k\n3.6 w\n4.0 space\n")
    log = tmp_path / "log.csv"
    try:
        result = cli("teleop", "--keys", str(keys), "--duration", "5", "--target", link.url,
                     "--record", str(log), "--format", "json")
    finally:
        runtime.stop()
        link.close()
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    events = summary["events"]
    assert any(e.startswith("brake OPEN LOOP") for e in events), events
    for mode in ("heading hold", "depth hold", "station keeping"):
        assert any(e.startswith(f"refused: {mode} needs attitude") for e in events), events
    assert summary["final_state"]["u"] is None  # unknown, not 0
    # SPACE (2 s after the script armed and swam off) -> flat fins: the reversed wave for
    # the predicted time, then the servos' ramp to neutral
    rays = np.array([s[1][:34] for s in seen])
    moving = np.abs(rays - 1500.0).max(axis=1) > 5.0
    t = np.array([s[0] for s in seen])
    t = t - t[np.argmax(moving)]  # 0: the fins' first move (the script's 0 s, plus the link)
    braked = next(float(e.split(" for ")[1].split(" s")[0]) for e in events
                  if e.startswith("brake OPEN LOOP"))
    flat_after = t[(t > 2.0) & ~moving]
    assert len(flat_after), "the fins never went flat after SPACE"
    print(f"SPACE -> flat fins {flat_after[0] - 2.0:.3f} s (reversed wave {braked:.2f} s)")
    assert flat_after[0] - 2.0 < braked + 0.5  # the ramp to neutral and the link's lag
    run = read_log(log)
    assert np.all(np.isnan(run.states))  # every state unknown: empty cells, never 0.0


def _sensor_board(tmp_path, extra: str = ""):
    settings = tmp_path / "sensors.toml"
    settings.write_text(extra)
    truth = tmp_path / "truth.csv"
    proc = board_process("emulate", "--listen", "socket://127.0.0.1:0", "--sensors",
                         f"sim:{settings}", "--truth", str(truth), "--duration", "60",
                         exe=SQUIDCTL or "squidctl")
    url = ready_line(proc)
    assert url.startswith("socket://127.0.0.1:"), proc.stderr.read()
    return proc, url, truth


@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
def test_every_key_against_the_sensor_level_board(cli, tmp_path):
    proc, url, truth = _sensor_board(tmp_path)
    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n0 w\n0 w\n0 w\n0 w\n3.0 h\n4.0 j\n4.5 k\n5.0 space\n")
    log = tmp_path / "log.csv"
    try:
        result = cli("teleop", "--keys", str(keys), "--duration", "8", "--target", url,
                     "--record", str(log), "--format", "json")
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    events = summary["events"]
    assert "assist: heading hold" in events and "assist: depth hold" in events, events
    assert any(e.startswith("refused: station keeping needs a position") for e in events)
    assert "assist: auto brake" in events, events
    assert "ESTIMATED from attitude, depth" in summary["link"]
    run = read_log(log)
    assert not np.isnan(run.states).any()  # estimated: values with their σ
    with open(log) as f:
        header = f.readline().strip().split(",")
    assert "sigma_u_m_s" in header
    # the estimate against the truth the session never saw
    from protocols.board.sensors.simulated import read_truth

    tt, states = read_truth(truth)
    i = np.searchsorted(tt, run.time_s).clip(0, len(tt) - 1)
    u_err = run.states[:, 6] - states[i, 6]
    assert math.sqrt(np.mean(u_err ** 2)) < 0.02


@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
def test_sim_run_on_the_sensor_level_board_and_an_until_it_cannot_see(cli, tmp_path):
    """``sim run --target`` on a board's own clock: paced, rows from what it measures; on a
    board without sensors an ``until`` on the speed is refused before anything moves."""
    scenario = tmp_path / "brake.toml"
    scenario.write_text('name = "brake"\ndt = 0.01\n[[segment]]\nduration = 2.0\nfreq_hz = 1.0\n'
                        'amplitude_deg = 45.0\n[[segment]]\nuntil = "u <= 0"\nmax_duration = 3.0\n'
                        'freq_hz = -1.0\n[[segment]]\nduration = 0.5\nfreq_hz = 0.0\n')
    proc, url, truth = _sensor_board(tmp_path)
    try:
        started = time.monotonic()
        result = cli("sim", "run", str(scenario), "--target", url, "--format", "json")
        wall = time.monotonic() - started
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert wall > 2.5  # paced by the wall clock
    assert summary["segments"][1]["stopped_by_condition"] is True
    assert 0.1 < summary["final_state"]["X_m"] < 1.0

    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.links.board_server import SessionServerLink

    link = SessionServerLink("127.0.0.1", 0)
    runtime = BoardRuntime(link, SimDriver(Calibration.default()), rate_hz=50.0).start()
    try:
        refused = cli("sim", "run", str(scenario), "--target", link.url)
    finally:
        runtime.stop()
        link.close()
    assert refused.exit_code == 2
    assert "until u <= 0 needs the surge speed" in refused.stderr


@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
def test_after_the_board_restarts_the_session_is_disarmed_and_does_not_rearm_it(cli, tmp_path):
    """A board that restarts boots disarmed: the session follows its fresh status (the banner
    must not say ARMED over it) and never arms it again by itself."""
    import socket
    import threading

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"socket://127.0.0.1:{port}"

    def board():
        return subprocess.Popen([SQUIDCTL, "board", "emulate", "--listen", url, "--sensors", "sim",
                                 "--duration", "30", "--events"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    first = board()
    assert first.stdout.readline().strip() == url
    second = []

    def restart():
        time.sleep(3.0)
        first.kill()
        first.wait(timeout=10)
        second.append(board())

    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n0 w\n0 w\n")
    restarter = threading.Thread(target=restart)
    restarter.start()
    try:
        result = cli("teleop", "--keys", str(keys), "--duration", "9", "--target", url,
                     "--format", "json")
    finally:
        restarter.join()
        for proc in second:
            proc.terminate()
            _, events = proc.communicate(timeout=10)
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["armed"] is False
    assert any(e.startswith("the board is disarmed") for e in summary["events"]), summary
    assert '"event": "armed"' not in events  # the restarted board was never re-armed


def test_board_serve_with_simulated_sensors_swims_a_model_the_client_can_estimate():
    """``board serve --sensors sim``: the servo loop's applied wave drives a 6-DOF model whose
    simulated sensors the client turns into an estimate (a dry run on the robot's computer)."""
    from protocols.board.runtime import BoardRuntime
    from protocols.board.sensors.simulated import PhysicsSensorSet, SensorConfig
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.client.vehicle import BoardVehicle
    from protocols.links.board_server import SessionServerLink
    from protocols.links.transport import open_link
    from sim.core.commands import FinCommand
    from sim.model.estimation import Quality

    link = SessionServerLink("127.0.0.1", 0)
    sensors = PhysicsSensorSet(SensorConfig.load())
    runtime = BoardRuntime(link, SimDriver(Calibration.default()), rate_hz=50.0,
                           sensors=sensors, telemetry_hz=50.0)
    sensors.attach(runtime.core)
    runtime.start()
    vehicle = BoardVehicle(open_link(link.url), dt=0.01)
    try:
        vehicle.status()
        time.sleep(0.5)  # disarmed at the surface: the surface pressure
        assert vehicle.arm()
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            vehicle.set_command(FinCommand.both(1.0, 45.0))
            time.sleep(0.05)
        est = vehicle.estimate()
        truth = sensors.sim.state
    finally:
        vehicle.close()
        runtime.stop()
        link.close()
    assert est.quality[2] == Quality.MEASURED and est.quality[5] == Quality.MEASURED
    assert truth[6] > 0.1  # the model swam with what the servos were sent
    assert abs(est.mean[6] - truth[6]) < 0.03
