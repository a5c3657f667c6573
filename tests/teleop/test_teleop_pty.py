"""Drive the real ``squidctl teleop`` in a pseudo-terminal, as an operator would."""

import os
import shutil
import time

import numpy as np
import pexpect
import pytest

from sim.operator.realtime import read_log
from tests.support.boards import board_process, ready_line

pytestmark = pytest.mark.slow  # drives teleop in a terminal (pexpect) (tests/conftest.py)

SQUIDCTL = shutil.which("squidctl")


def _watch(child, seconds: float) -> None:
    """Keep reading the screen while time passes (a terminal that is not read blocks the
    program's writes, as a real one would not)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            child.read_nonblocking(1 << 16, timeout=0.05)
        except pexpect.TIMEOUT:
            pass


@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
def test_operator_session_in_a_terminal(tmp_path):
    log = tmp_path / "session.csv"
    before, after = tmp_path / "before.txt", tmp_path / "after.txt"
    script = (f"stty -a > {before}; {SQUIDCTL} teleop --record {log}; echo rc=$?; "
              f"stty -a > {after}")
    # The test runner may export COLUMNS/LINES; the program must size itself from the pty.
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    child = pexpect.spawn("/bin/sh", ["-c", script], dimensions=(40, 140), timeout=30,
                          encoding="utf-8", env=env)
    try:
        child.expect("DISARMED")  # the live view is up, disarmed
        child.send("m")  # arm
        child.expect(" ARMED ")
        for _ in range(4):
            child.send("w")  # four surge steps: 1 Hz on both fins
        _watch(child, 4.0)
        child.send("a")  # turn left
        _watch(child, 1.5)
        child.send(" ")  # brake
        _watch(child, 2.5)
        child.send("x")  # all stop
        _watch(child, 0.3)
        child.send("q")
        child.expect(r"rc=(\d+)")
        rc = int(child.match.group(1))
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    assert rc == 0
    run = read_log(log)
    keys = {k: i for i, k in enumerate(run.keys) if k}
    u, r = run.states[:, 6], run.states[:, 11]
    assert u[keys["a"]] > 0.15  # forward: close to the 0.23 m/s steady speed after 4 s
    assert r[keys["space"]] > 0.01  # the turn had started before the brake
    assert run.commands[keys["space"]].right.freq_hz < 0  # brake = reversed wave
    assert abs(u[keys["x"]]) < 0.02  # stopped by the brake
    assert run.commands[-1].right.freq_hz == 0.0 and run.commands[-1].left.freq_hz == 0.0
    assert not any(run.armed[:keys["m"]]) and run.armed[keys["m"]] and not run.armed[-1]
    # The terminal is handed back as it was found (canonical mode and echo restored).
    modes = lambda text: {w for w in text.split() if w.lstrip("-") in ("icanon", "echo")}  # noqa: E731
    assert modes(after.read_text()) == modes(before.read_text()) == {"icanon", "echo"}


def test_teleop_without_a_terminal_is_a_clear_error(cli):
    result = cli("teleop")
    assert result.exit_code == 2
    assert "needs a terminal" in result.stderr and "--keys" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_headless_keys_json_and_replay(cli, tmp_path):
    import json

    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n0 w\n0 w\n0 w\n0 w\n5 z\n5.5 z\n")
    log = tmp_path / "log.csv"
    result = cli("teleop", "--keys", str(keys), "--record", str(log), "--duration", "8",
                 "--format", "json")
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["sim_time_s"] == pytest.approx(8.0)
    assert data["final_state"]["X"] > 0.5
    replayed = json.loads(cli("teleop", "--replay", str(log), "--format", "json").stdout)
    assert replayed["steps"] == 800 and replayed["max_abs_state_difference"] <= 1e-9
    png = tmp_path / "session.png"
    drawn = cli("sim", "plot", str(log), "--out", str(png))  # the simulator's plot draws a session
    assert drawn.exit_code == 0, drawn.stderr
    assert png.stat().st_size > 20_000




@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP"])
def test_signals_leave_the_vehicle_flat_and_the_terminal_restored(tmp_path, signame):
    import signal
    import subprocess

    log = tmp_path / "session.csv"
    after = tmp_path / "after.txt"
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    child = pexpect.spawn("/bin/sh", ["-c", f"{SQUIDCTL} teleop --record {log}; echo rc=$?; "
                                      f"stty -a > {after}"],
                          dimensions=(40, 140), timeout=30, encoding="utf-8", env=env)
    try:
        child.expect("DISARMED")
        child.send("m")
        for _ in range(4):
            child.send("w")
        _watch(child, 1.5)
        pids = subprocess.run(["pgrep", "-P", str(child.pid)], capture_output=True, text=True)
        (pid,) = [int(p) for p in pids.stdout.split()]
        os.kill(pid, getattr(signal, signame))
        child.expect(r"rc=(\d+)")
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    run = read_log(log)
    assert run.commands[-2].right.freq_hz == 1.0  # it was swimming when the signal came
    last = run.commands[-1]
    assert last.right.freq_hz == 0.0 and last.left.freq_hz == 0.0  # flat fins at the end
    text = after.read_text().split()
    assert "icanon" in text and "echo" in text


def test_same_keys_on_the_emulator_over_tcp_give_the_same_track(cli, tmp_path):
    import subprocess

    import numpy as np

    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n0 w\n0 w\n0 w\n0 w\n4 a\n7 space\n")
    emulator = subprocess.Popen([SQUIDCTL or "squidctl", "board", "emulate", "--listen",
                                 "socket://127.0.0.1:0", "--duration", "60"],
                                stdout=subprocess.PIPE, text=True)
    try:
        url = emulator.stdout.readline().strip()
        assert url.startswith("socket://127.0.0.1:")
        for target, name in (("sim", "sim.csv"), (url, "tcp.csv")):
            result = cli("teleop", "--keys", str(keys), "--duration", "10", "--target", target,
                         "--record", str(tmp_path / name), "--format", "json")
            assert result.exit_code == 0, result.stderr
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)
    a, b = read_log(tmp_path / "sim.csv"), read_log(tmp_path / "tcp.csv")
    assert len(a.time_s) == len(b.time_s) == 1000
    path = np.sum(np.hypot(np.diff(a.states[:, 0]), np.diff(a.states[:, 1])))
    gap = np.max(np.hypot(a.states[:, 0] - b.states[:, 0], a.states[:, 1] - b.states[:, 1]))
    assert path > 1.0 and gap / path < 0.02


@pytest.mark.parametrize("target,words", [("socket://127.0.0.1:1", "refused"),
                                          ("bogus", "malformed target")])
def test_unreachable_or_malformed_target(cli, tmp_path, target, words):
    keys = tmp_path / "k.txt"
    keys.write_text("0 w\n")
    result = cli("teleop", "--keys", str(keys), "--target", target)
    assert result.exit_code == 2 and words in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_teleop_drives_a_board_on_its_own_clock(cli, tmp_path):
    """The real board's path: the emulator with --no-lockstep runs on its wall clock and
    ignores SQUID_SIM_STEP, as the firmware does.  The key script is paced to the wall clock
    (a note says so), the vehicle swims, the session ends with flat fins, and a replay -- which
    needs lockstep -- is refused in one line."""
    import json
    import subprocess

    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n0 w\n0 w\n0 w\n0 w\n")
    emulator = subprocess.Popen([SQUIDCTL or "squidctl", "board", "emulate", "--listen",
                                 "socket://127.0.0.1:0", "--duration", "60", "--no-lockstep",
                                 "--events"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = emulator.stdout.readline().strip()
        assert url.startswith("socket://127.0.0.1:")
        log = tmp_path / "board.csv"
        result = cli("teleop", "--keys", str(keys), "--duration", "3", "--target", url,
                     "--record", str(log), "--format", "json")
        assert result.exit_code == 0, result.stderr
        assert "own clock" in result.stderr
        summary = json.loads(result.stdout)
        # paced: the 3 s script took about 3 s of wall time (unpaced it takes ~0.2 s), and the
        # board's clock ran with it.  Measured 2.91–2.98 s (the pacer catches up after a late
        # tick, so a loaded machine ends a little early: 2.9 was a flaky bound in one of ~8
        # runs of the teleop, mavlink and protocol tests beside two CPU hogs)
        assert 2.5 < summary["wall_time_s"] < 5.0, summary
        assert summary["sim_time_s"] > 2.0, summary
        assert summary["final_state"]["u"] > 0.05, summary  # it swam on the board's model
        # the board's log replays on the model, step by step at the rate it was driven; its
        # time_s is the board's clock at each step (its last stamp plus the time since: never
        # the 10 Hz status time repeated, never going back)
        board_log = read_log(log)
        assert len(set(board_log.time_s)) == len(board_log.time_s)
        assert np.all(np.diff(board_log.time_s) > 0)
        replayed = cli("teleop", "--replay", str(log), "--format", "json")
        assert replayed.exit_code == 0, replayed.stderr
        replayed = json.loads(replayed.stdout)
        assert replayed["steps"] == len(board_log.time_s) and replayed["dt_s"] == 0.01
        assert replayed["final_state"]["u"] > 0.05
        sim_log = tmp_path / "sim.csv"  # a lockstep recording, replayed on the board
        assert cli("teleop", "--keys", str(keys), "--duration", "1", "--record",
                   str(sim_log)).exit_code == 0
        replay = cli("teleop", "--replay", str(sim_log), "--target", url)
        assert replay.exit_code == 2 and "own clock" in replay.stderr
        assert len(replay.stderr.strip().splitlines()) == 1
    finally:
        emulator.terminate()
        _, events = emulator.communicate(timeout=10)
    names = [json.loads(line)["event"] for line in events.splitlines() if line.startswith("{")]
    assert "armed" in names and names[-1] in ("disarmed", "fins_flat"), names


def test_a_key_script_that_never_arms_moves_nothing_and_says_so(cli, tmp_path):
    """Disarmed at start: the log's armed column is 0 until m, the fins stay flat before it,
    and a script without m ends 'never armed' at the origin."""
    import json

    keys = tmp_path / "k.txt"
    keys.write_text("0 w\n0 w\n2 m\n2.5 w\n")
    log = tmp_path / "log.csv"
    result = cli("teleop", "--keys", str(keys), "--duration", "4", "--record", str(log))
    assert result.exit_code == 0, result.stderr
    run = read_log(log)
    first_armed = run.armed.index(True)
    assert run.keys[first_armed] == "m" and run.time_s[first_armed] == pytest.approx(2.01)
    assert all(c.right.freq_hz == 0.0 for c in run.commands[:first_armed])
    assert run.states[first_armed - 1, 6] == 0.0  # nothing moved before m
    assert run.commands[first_armed + 1].right.freq_hz > 0.0  # the latched 0.5 Hz from t = 0
    keys.write_text("0 w\n0 w\n1 a\n")
    never = json.loads(cli("teleop", "--keys", str(keys), "--format", "json").stdout)
    assert never["arming"].startswith("never armed") and never["final_state"]["X"] == 0.0


def _emulator(*extra):
    import subprocess

    process = board_process("emulate", "--listen", "socket://127.0.0.1:0", "--duration", "60",
                            *extra, exe=SQUIDCTL or "squidctl", stderr=subprocess.DEVNULL)
    url = ready_line(process)
    assert url.startswith("socket://127.0.0.1:"), url
    return process, url


@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
@pytest.mark.parametrize("mode", [(), ("--no-lockstep",)], ids=["lockstep", "own-clock"])
def test_the_screen_says_link_lost_within_a_second_of_the_board_dying(tmp_path, mode):
    import re
    import signal

    emulator, url = _emulator(*mode)
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    child = pexpect.spawn(SQUIDCTL, ["teleop", "--target", url], dimensions=(40, 140),
                          timeout=30, encoding="utf-8", env=env)
    try:
        child.expect("DISARMED")
        child.send("m")
        child.expect(" ARMED ")
        child.send("w")
        _watch(child, 1.0)
        assert "LINK LOST" not in child.before
        os.kill(emulator.pid, signal.SIGKILL)
        killed = time.monotonic()
        child.expect("LINK LOST", timeout=5)
        seen = time.monotonic() - killed
        child.expect(r"LINK LOST (\d+\.\d) s, loss (\d+)")
        first = (float(child.match.group(1)), int(child.match.group(2)))
        _watch(child, 1.0)
        child.expect(r"LINK LOST (\d+\.\d) s, loss (\d+)")
        later = (float(child.match.group(1)), int(child.match.group(2)))
        screen = child.before
        child.send("q")
        child.expect(pexpect.EOF, timeout=15)
    finally:
        child.close(force=True)
        emulator.kill()
        emulator.wait(timeout=10)
    print(f"LINK LOST on screen {seen:.3f} s after SIGKILL ({mode or 'lockstep'}); "
          f"then {first} -> {later} (seconds, frames lost)")
    assert seen < 1.0, f"LINK LOST shown {seen:.2f} s after the board died"
    assert later[0] > first[0] and later[1] > first[1]  # seconds and lost frames keep rising
    assert later[0] - first[0] < 2.5  # the screen keeps drawing (it froze for 4 s once)
    assert "BEHIND REAL TIME" not in screen  # the machine is not the cause
    assert re.search(r"failsafe unknown", screen)


@pytest.mark.skipif(SQUIDCTL is None, reason="the squidctl console script is not installed")
def test_the_live_screen_takes_a_ground_stations_sticks_beside_the_keyboard(tmp_path):
    """--pilot on the live screen: the same loop polls the keyboard and the station's
    MANUAL_CONTROL; the station's arm command arms (sticks alone never do), its sticks swim,
    its silence puts them back to zero, and q from the keyboard ends the run flat."""
    import socket
    import threading

    from tests.support.ground import Station

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    log = tmp_path / "session.csv"
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    child = pexpect.spawn(SQUIDCTL, ["teleop", "--pilot", f"udpin:127.0.0.1:{port}",
                                     "--record", str(log)],
                          dimensions=(40, 140), timeout=30, encoding="utf-8", env=env)
    station = Station(port)
    streaming = threading.Event()
    streaming.set()

    def stream():
        while streaming.is_set():
            station.sticks(x=1000)
            time.sleep(0.05)

    sender = threading.Thread(target=stream)
    try:
        child.expect("DISARMED")
        sender.start()
        _watch(child, 1.0)  # full ahead from the station, disarmed: nothing moves
        station.arm()
        child.expect(" ARMED ")
        _watch(child, 2.0)
        streaming.clear()
        sender.join(5)
        _watch(child, 1.5)
        child.send("q")
        child.expect(pexpect.EOF, timeout=15)
    finally:
        streaming.clear()
        child.close(force=True)
        station.close()
    run = read_log(log)
    armed_at = run.keys.index("arm")  # the station's command, logged as the key it fed
    assert "m" not in run.keys and not any(run.armed[:armed_at])
    assert all(c.right.freq_hz == 0.0 for c in run.commands[:armed_at])
    swam = [i for i, c in enumerate(run.commands) if c.right.freq_hz == 2.0]
    assert swam and swam[0] >= armed_at and run.states[swam[-1], 6] > 0.1
    # silence: the sticks went back to zero well before q (q came 1.5 s after the last frame)
    assert len(run.commands) - swam[-1] > 50
    assert run.commands[-1].right.freq_hz == 0.0 and not run.armed[-1]
