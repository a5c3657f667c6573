"""``squidctl board serve``: the board core on a real servo driver in another process.

The failsafe through a real driver: a controller waving the fins is killed by its PID; the
Maestro's far side (a pty decoding the Pololu bytes the driver sends) sees every ray's
target back at neutral -- the flat fin -- within 0.5 s.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from tests.support.boards import ROOT, board_process
from tests.support.boards import ready_line as _line
from tests.support.fakes import MaestroPty

CLIENT = textwrap.dedent("""
    import sys, time
    from protocols.client.vehicle import connect
    from sim.core.commands import FinCommand
    v = connect(sys.argv[1])
    assert v.arm()
    v.set_command(FinCommand.both(1.0, 45.0))
    v.wait_status(lambda s: s.max_ray_angle_deg > 20.0, 5.0)
    print("RUNNING", flush=True)
    time.sleep(60)
""")


def _serve(*args):
    return board_process("serve", "--listen", "socket://127.0.0.1:0", *args, "--duration", "60",
                         "--format", "json")


def _stop(proc) -> dict:
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return json.loads(out[out.index("{"):])  # after the URL line, if still unread


def test_kill_the_controller_targets_reach_neutral_within_half_a_second_at_the_driver():
    far = MaestroPty().start()
    board = _serve("--servos", f"maestro:{far.path}")
    client = None
    try:
        url = _line(board)
        assert url.startswith("socket://127.0.0.1:")
        # ready means the servos are already at neutral: 1500 µs on every channel
        assert all(far.pulse_us(dev, ch) == 1500.0 for dev, ch in far.targets)
        client = subprocess.Popen([sys.executable, "-c", CLIENT, url], cwd=ROOT,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert _line(client, 30.0) == "RUNNING"
        time.sleep(0.3)  # waving: streaming commands and heartbeats

        def ray_deviation_us(entry):  # the largest |target − neutral| of the 34 ray channels
            _, dev, first, values = entry
            rays = []
            for k, q in enumerate(values):
                out = (0 if dev == 12 else 24) + first + k
                if out < 34:
                    rays.append(abs(q / 4.0 - 1500.0))
            return max(rays) if rays else 0.0

        with far.lock:
            assert max(ray_deviation_us(e) for e in far.log[-10:]) > 200.0  # > 20° now
        t_kill = time.monotonic()
        os.kill(client.pid, signal.SIGKILL)
        client.wait(5)
        time.sleep(1.0)
        with far.lock:
            after = [e for e in far.log if e[0] > t_kill]
        # per update (one command per board), when did every ray reach neutral (< 0.5° off)?
        t_flat = None
        state = {12: None, 13: None}
        for e in after:
            state[e[1]] = ray_deviation_us(e)
            if all(v is not None and v < 5.0 for v in state.values()):
                t_flat = e[0]
                break
        assert t_flat is not None, "the rays never reached neutral"
        print(f"failsafe through the Maestro driver: every ray at neutral "
              f"{t_flat - t_kill:.3f} s after the kill")
        assert t_flat - t_kill <= 0.5
        # and they stay there
        assert all(ray_deviation_us(e) < 5.0 for e in after if e[0] > t_flat + 0.05)
    finally:
        if client is not None and client.poll() is None:
            client.kill()
            client.wait(5)
        summary = _stop(board)
        far.close()
    assert summary["rate_hz"] == pytest.approx(50.0, rel=0.1)
    assert summary["bytes_per_update"] == 86


def test_serve_sim_answers_board_commands_and_never_reports_a_made_up_state(tmp_path):
    log = tmp_path / "servos.jsonl"
    board = _serve("--servos", f"sim:{log}", "--rate", "50")
    try:
        url = _line(board)
        env = dict(os.environ)
        st = subprocess.run([sys.executable, "-m", "squidctl", "board", "status", "--target", url,
                             "--format", "json"], cwd=ROOT, env=env, capture_output=True,
                            text=True, timeout=60)
        assert st.returncode == 0, st.stderr
        status = json.loads(st.stdout)
        assert status["armed"] is False and status["failsafe"] == "disarmed"  # starts disarmed
        from protocols.client.vehicle import connect
        from protocols.wire import codec
        from sim.core.commands import FinCommand

        with connect(url) as v:
            info = v.board_info()
            assert not info.emulator and not info.physics and info.dt_s == pytest.approx(0.02)
            assert v.arm()
            v.set_command(FinCommand.both(1.0, 30.0))
            assert v.wait_status(lambda s: s.max_ray_angle_deg > 10.0, 3.0)
        # the board sent no ATTITUDE / LOCAL_POSITION_NED: it has no sensor to measure them
        import socket

        sock = socket.create_connection(("127.0.0.1", int(url.rsplit(":", 1)[1])), timeout=2)
        time.sleep(0.6)  # the last controller is gone
        from protocols.wire import messages as m

        sock.sendall(codec.encode(m.Heartbeat()))  # a valid frame earns the slot: served
        data = b""
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            ready, _, _ = select.select([sock], [], [], 0.1)
            if ready:
                data += sock.recv(65536)
        sock.close()
        got = [r.msg for r in codec.Parser().feed(data)]
        names = {type(x).__name__ for x in got}
        assert "BoardStatus" in names and "RayAngles" in names
        assert "Attitude" not in names and "LocalPositionNed" not in names
    finally:
        summary = _stop(board)
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    outputs = np.array([x["outputs"] for x in lines])
    assert outputs.shape[1] == 38 and np.abs(outputs[:, :34] - 1500).max() > 100  # it waved
    assert np.all(outputs[-1] == 1500.0)  # and ended at neutral
    assert summary["rate_hz"] == pytest.approx(50.0, rel=0.1)


def test_bad_servo_spec_is_one_line_exit_2():
    r = subprocess.run([sys.executable, "-m", "squidctl", "board", "serve", "--listen",
                        "socket://127.0.0.1:0", "--servos", "maestro:/dev/ttyNOPE7"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "/dev/ttyNOPE7" in r.stderr


def test_servo_loop_keeps_its_rate_while_a_controller_floods_and_never_reads():
    """The network side never delays a servo write: a controller sending 2000 frames/s and
    reading nothing (its receive window fills, the board's telemetry writes fail) leaves
    the 50 Hz servo loop at 50 Hz."""
    import socket

    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.links.board_server import SessionServerLink
    from protocols.wire import codec
    from protocols.wire import messages as m

    link = SessionServerLink("127.0.0.1", 0)
    runtime = BoardRuntime(link, SimDriver(Calibration.default()), rate_hz=50.0).start()
    sock = socket.create_connection(("127.0.0.1", link.port), timeout=2)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    enc = codec.Encoder()
    try:
        time.sleep(0.1)
        sock.sendall(enc.encode(m.Heartbeat()) + enc.encode(m.ArmDisarm(True)))
        updates0 = runtime.stats.updates
        t0 = time.monotonic()
        sent = 0
        while time.monotonic() - t0 < 2.0:
            burst = b"".join(enc.encode(x) for x in (m.Heartbeat(), m.FinWaveSet(
                1.0, 30.0, 0.0, 1.0, 1.0, 30.0, 0.0, 1.0)) for _ in range(10))
            sock.sendall(burst)
            sent += 20
            time.sleep(0.01)
        span = time.monotonic() - t0
        rate = (runtime.stats.updates - updates0) / span
        summary = runtime.stats.summary()
    finally:
        sock.close()
        runtime.stop()
        link.close()
    print(f"{sent / span:.0f} frames/s in, servo loop {rate:.1f} Hz, period p99 "
          f"{summary['period_p99_ms']:.1f} ms")
    assert sent / span > 1000
    assert rate == pytest.approx(50.0, rel=0.06)
    assert runtime.core.commands_received > 1000  # it did read and apply the flood


def test_serve_on_a_serial_port():
    """``--listen /dev/ttyAMA0``: the board on a UART (here a pty); a controller arms it."""
    import os as _os
    import tty

    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.links.transport import SerialLink
    from protocols.wire import codec
    from protocols.wire import messages as m

    master, slave = _os.openpty()
    tty.setraw(master)
    link = SerialLink(_os.ttyname(slave), 115200, reconnect=False)
    runtime = BoardRuntime(link, SimDriver(Calibration.default())).start()
    try:
        enc = codec.Encoder()
        _os.write(master, enc.encode(m.Heartbeat()) + enc.encode(m.ArmDisarm(True)))
        parser = codec.Parser()
        got = []
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and not any(isinstance(x, m.CommandAck) for x in got):
            ready, _, _ = select.select([master], [], [], 0.1)
            if ready:
                got += [r.msg for r in parser.feed(_os.read(master, 4096))]
        assert m.CommandAck(400, 0) in got and runtime.core.armed
    finally:
        runtime.stop()
        link.close()
        _os.close(master)
        _os.close(slave)


def test_stopping_board_serve_slews_the_fins_flat_first():
    """SIGTERM while waving: the board disarms and the servo loop brings the rays to
    neutral at the servo rate (no jump from 45° straight to neutral), then exits."""
    import threading

    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.links.transport import LoopPair
    from protocols.wire import codec
    from protocols.wire import messages as m

    pair = LoopPair()
    driver = SimDriver(Calibration.default())
    runtime = BoardRuntime(pair.b, driver, rate_hz=50.0).start()
    enc = codec.Encoder()
    done = threading.Event()

    def drain():  # the controller reads the board's telemetry (loop:// holds only 4 KB)
        while not done.is_set():
            pair.a.read(0.05)

    drainer = threading.Thread(target=drain, daemon=True)
    drainer.start()
    try:
        for _ in range(20):
            pair.a.write(enc.encode(m.Heartbeat()) + enc.encode(m.ArmDisarm(True)) if _ == 0 else
                         enc.encode(m.Heartbeat()) + enc.encode(m.FinWaveSet(
                             1.0, 45.0, 0.0, 1.0, 1.0, 45.0, 0.0, 1.0)))
            time.sleep(0.05)
        assert np.abs(driver.last[:34] - 1500).max() > 300
    finally:
        runtime.stop()
        done.set()
        drainer.join(2)
        pair.close()
    hist = np.array([o for _, o in driver.history])
    steps = np.abs(np.diff(hist[:, :34], axis=0)).max(axis=1)
    # every update moved a ray by at most the servo rate: 600°/s · 20 ms = 12° = 120 µs
    assert steps.max() <= 120.0 + 1e-6
    assert np.all(hist[-1] == 1500.0)


@pytest.mark.parametrize("servos, rate, words", [
    ("maestro:/dev/null", "130", "at most 134 Hz"),
    ("dynamixel:/dev/null@57600", "50", "at most"),
])
def test_a_rate_the_bus_cannot_carry_is_refused(servos, rate, words):
    """Updates faster than the bus would queue in the serial buffer and delay the failsafe."""
    r = subprocess.run([sys.executable, "-m", "squidctl", "board", "serve", "--listen",
                        "socket://127.0.0.1:0", "--servos", servos, "--rate", rate], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and words in r.stderr and "delay the failsafe" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_servo_controller_that_fails_mid_run_disarms_the_board():
    """Unplugging the Maestro (its port starts failing) while armed: the board disarms --
    flat fins on any doubt -- says why in its errors, and keeps serving its controller."""
    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.maestro import MaestroDriver
    from protocols.links.transport import LoopPair
    from protocols.wire import codec
    from protocols.wire import messages as m

    far = MaestroPty().start()
    pair = LoopPair()
    driver = MaestroDriver(Calibration.default(), [far.path])
    runtime = BoardRuntime(pair.b, driver, rate_hz=50.0).start()
    enc = codec.Encoder()
    events = []
    runtime.core.on_event = lambda name, **info: events.append(name)
    try:
        pair.a.write(enc.encode(m.Heartbeat()) + enc.encode(m.ArmDisarm(True)))
        time.sleep(0.1)
        assert runtime.core.armed
        ports = driver._ports
        for port in ports:  # the USB cable is pulled: every write now fails
            port.write = lambda data: (_ for _ in ()).throw(OSError(5, "Input/output error"))
        for _ in range(5):
            pair.a.write(enc.encode(m.Heartbeat()))
            pair.a.read(0.05)
        assert not runtime.core.armed and runtime.core.failsafe is m.Failsafe.DISARMED
        assert any("Input/output error" in e for e in runtime.errors) and "error" in events
        assert runtime._servo_alive()  # the loop lives on, writing neutral when it can
    finally:
        runtime.stop()
        pair.close()
        far.close()


def test_systemd_ready_only_when_the_board_answers(tmp_path):
    """Under systemd (Type=notify): READY=1 arrives on NOTIFY_SOCKET once the servos are at
    neutral and the board answers -- a controller arms it right after."""
    import socket

    path = str(tmp_path / "notify.sock")
    sd = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sd.bind(path)
    sd.settimeout(60)
    far = MaestroPty().start()
    env = dict(os.environ, NOTIFY_SOCKET=path)
    board = subprocess.Popen([sys.executable, "-m", "squidctl", "board", "serve", "--listen",
                              "socket://127.0.0.1:0", "--servos", f"maestro:{far.path}",
                              "--duration", "60", "--format", "json"], cwd=ROOT, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        message = sd.recv(4096).decode()
        assert "READY=1" in message and "answering on socket://127.0.0.1:" in message
        assert all(q == 6000 for q in far.targets.values()) and len(far.targets) == 38
        url = message.split("answering on ", 1)[1].strip()
        arm = subprocess.run([sys.executable, "-m", "squidctl", "board", "arm", "--target", url,
                              "--format", "json"], cwd=ROOT, capture_output=True, text=True,
                             timeout=60)
        assert arm.returncode == 0 and '"armed": true' in arm.stdout, arm.stderr
    finally:
        _stop(board)
        sd.close()
        far.close()
