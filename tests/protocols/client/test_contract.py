"""One contract, every transport: in-process sim, loop:// (in-process emulator over a
pyserial loop:// pair), TCP on 127.0.0.1 to an emulator in another process, a pty pair to
an emulator in another process, and rfc2217:// through pyserial's RFC 2217 port server to
an emulator on a pty.  The same command schedule gives the same state.

Plus the failsafe: SIGKILL a client mid-run and the emulator reports failsafe, fins flat.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from protocols.client.vehicle import connect, wire_rounded
from protocols.wire import messages as m
from sim.core.commands import FinCommand, FinWave
from sim.core.states import IPSI, IX, N_STATE
from tests.support.boards import ROOT, board_process
from tests.support.boards import ready_line as _first_line

pytestmark = pytest.mark.slow  # starts board emulate processes (tests/conftest.py)


def _start_emulator(*args):
    return board_process("emulate", *args, "--events", "--duration", "60")


class EventLog:
    """Reads an emulator's --events JSON lines from its stderr (so the pipe never fills)."""

    def __init__(self, stream):
        self.events: list[dict] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, args=(stream,), daemon=True)
        self._thread.start()

    def _run(self, stream):
        for line in stream:
            if line.startswith("{"):
                with self._lock:
                    self.events.append(json.loads(line))

    def after(self, t: float) -> list[dict]:
        with self._lock:
            return [e for e in self.events if e["t"] > t]


@pytest.fixture(scope="module")
def emulators():
    """Both out-of-process emulators, started together so their start-up overlaps."""
    tcp = _start_emulator("--listen", "socket://127.0.0.1:0")
    pty = _start_emulator("--pty")
    try:
        urls = {"tcp": _first_line(tcp), "pty": _first_line(pty)}
        logs = {"tcp": EventLog(tcp.stderr), "pty": EventLog(pty.stderr)}
        yield urls, logs
    finally:
        for proc in (tcp, pty):
            proc.send_signal(signal.SIGTERM)
        for proc in (tcp, pty):
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


class _Writer:
    """PortManager writes its Telnet replies with .write(): a socket has sendall."""

    def __init__(self, sock):
        self.write = sock.sendall


class _UartEnd:
    """The port PortManager drives: the emulator's end of a loop:// pair, with the settings
    and modem lines of a UART that has none to report (a pty has no modem-line ioctls)."""

    baudrate, bytesize, parity, stopbits = 115200, 8, "N", 1
    rtscts = xonxoff = break_condition = False
    rts = dtr = cts = dsr = cd = True
    ri = False

    def __init__(self, end):
        self.end = end

    def write(self, data):
        self.end.write(data)

    def reset_input_buffer(self):
        pass

    def reset_output_buffer(self):
        pass


class Rfc2217Bridge:
    """An RFC 2217 port server (pyserial's PortManager) in front of an in-process emulator:
    rfc2217://127.0.0.1:PORT reaches the board through Telnet option negotiation."""

    def __init__(self):
        import serial.rfc2217

        from protocols.board.emulator import BoardEmulator
        from protocols.links.transport import LoopPair

        self.pair = LoopPair()  # a: the bridge's UART side, b: the emulator's
        self.emulator = BoardEmulator(self.pair.b).start()
        self.uart = _UartEnd(self.pair.a)
        self.server = socket.socket()
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(1)
        self.server.settimeout(0.2)
        self.url = f"rfc2217://127.0.0.1:{self.server.getsockname()[1]}"
        self.error = None
        self._stop = threading.Event()
        self._rfc = serial.rfc2217
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        while not self._stop.is_set():
            try:
                conn, _ = self.server.accept()
            except OSError:
                continue
            conn.settimeout(None)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            manager = self._rfc.PortManager(self.uart, _Writer(conn))
            try:
                while not self._stop.is_set():
                    ready, _, _ = select.select([conn], [], [], 0.002)
                    if ready:
                        data = conn.recv(4096)
                        if not data:
                            break
                        self.uart.write(b"".join(manager.filter(data)))
                    data = self.pair.a.read(0.0)
                    if data:
                        conn.sendall(b"".join(manager.escape(data)))
            except OSError as exc:
                self.error = exc
            finally:
                conn.close()

    def close(self):
        self._stop.set()
        self._thread.join(2)
        self.server.close()
        self.emulator.stop()
        self.pair.close()


@pytest.fixture(scope="module")
def rfc2217_bridge():
    bridge = Rfc2217Bridge()
    try:
        yield bridge
    finally:
        bridge.close()


SCHEDULE = [  # (command, steps of 0.01 s): accelerate, turn with caudal + BG, reverse-brake
    (FinCommand.both(1.0, 45.0), 150),
    (FinCommand(right=FinWave(1.0, 45.0), left=FinWave(0.5, 30.0, 10.0), caudal_deg=15.0,
                bg_m=0.002), 100),
    (FinCommand.both(-1.0, 45.0), 80),
]


def reference_state() -> np.ndarray:
    from sim.model.sixdof import Simulator

    sim = Simulator()
    bg = None
    for cmd, steps in SCHEDULE:
        c = wire_rounded(cmd)
        bg = c.bg_m if c.bg_m is not None else bg  # a BG set-point holds until the next one
        c = replace(c, bg_m=bg)
        for _ in range(steps):
            sim.step(c)
    return sim.state


@pytest.fixture(params=["sim", "loop", "tcp", "pty", "rfc2217"])
def vehicle(request):
    if request.param == "rfc2217":
        target = request.getfixturevalue("rfc2217_bridge").url
    elif request.param in ("tcp", "pty"):
        urls, _ = request.getfixturevalue("emulators")
        target = urls[request.param]
    else:
        target = {"sim": "sim", "loop": "loop://"}[request.param]
    v = connect(target)
    try:
        v.reboot()
        yield v
    finally:
        try:
            v.disarm()
        finally:
            v.close()


class TestVehicleContract:
    def test_same_schedule_same_state(self, vehicle):
        assert vehicle.arm()
        for cmd, steps in SCHEDULE:
            vehicle.set_command(cmd)
            state = vehicle.advance(steps)
        # telemetry is float32: agree to its precision
        np.testing.assert_allclose(state, reference_state(), rtol=2e-6, atol=2e-6)
        assert vehicle.time == pytest.approx(sum(s for _, s in SCHEDULE) * 0.01)
        assert state[IX] > 0.2 and abs(state[IPSI]) > 0.01  # it went somewhere and turned

    def test_disarmed_commands_do_nothing(self, vehicle):
        vehicle.set_command(FinCommand.both(1.0, 45.0))
        state = vehicle.advance(50)
        np.testing.assert_allclose(state, np.zeros(N_STATE), atol=1e-9)
        assert not vehicle.status().armed

    def test_status_reports_the_applied_wave(self, vehicle):
        vehicle.arm()
        vehicle.set_command(FinCommand.differential(1.25, -0.5, 40.0))
        vehicle.advance(20)
        st = vehicle.status()
        if vehicle.model is None:  # a board: its status is the one after the step reply
            st = vehicle.wait_status(lambda s: s.applied.right_freq_hz == 1.25, 2.0)
        assert st.armed and st.failsafe is m.Failsafe.NONE
        assert (st.applied.right_freq_hz, st.applied.left_freq_hz) == (1.25, -0.5)
        assert st.applied.right_amplitude_deg == 40.0

    def test_reboot_returns_to_rest(self, vehicle):
        vehicle.arm()
        vehicle.set_command(FinCommand.both(1.0, 45.0))
        assert vehicle.advance(30)[6] > 0
        vehicle.reboot()
        np.testing.assert_allclose(vehicle.state, np.zeros(N_STATE), atol=1e-12)
        assert vehicle.time == 0.0


def test_link_quality_is_tracked(emulators):
    urls, _ = emulators
    with connect(urls["tcp"]) as v:
        rtts = v.ping(5)
        stats = v.link_stats()
    assert len(rtts) == 5 and all(0 < r < 0.5 for r in rtts)
    assert stats.frames_received > 0 and stats.frames_lost == 0 and stats.connected


CLIENT = textwrap.dedent("""
    import sys, time
    from protocols.client.vehicle import connect
    from sim.core.commands import FinCommand
    v = connect(sys.argv[1])
    v.reboot()
    v.release_clock()          # real time, as at the tank
    v.arm()
    v.set_command(FinCommand.both(1.0, 45.0))
    v.wait_status(lambda s: s.max_ray_angle_deg > 20.0, 5.0)
    print("RUNNING", flush=True)
    time.sleep(60)
""")


def test_sigkill_client_emulator_fails_safe_and_fins_go_flat(emulators):
    urls, logs = emulators
    client = subprocess.Popen([sys.executable, "-c", CLIENT, urls["tcp"]], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _first_line(client, 30.0) == "RUNNING"
        time.sleep(0.3)  # mid-run: streaming commands and heartbeats
        t_kill = time.monotonic()
        os.kill(client.pid, signal.SIGKILL)
        client.wait(5)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not any(
                e["event"] == "fins_flat" for e in logs["tcp"].after(t_kill)):
            time.sleep(0.02)
    finally:
        if client.poll() is None:
            client.kill()
            client.wait(5)
    events = logs["tcp"].after(t_kill)
    failsafe = next(e for e in events if e["event"] == "failsafe")
    flat = next(e for e in events if e["event"] == "fins_flat")
    t_failsafe, t_flat = failsafe["t"] - t_kill, flat["t"] - t_kill
    print(f"failsafe {failsafe['failsafe']} after {t_failsafe:.3f} s, fins flat after {t_flat:.3f} s")
    # the heartbeat (20 Hz) or command watchdog trips its threshold (the emulator's, derived
    # from the 0.5 s bound: FAILSAFE_TIMEOUT_S) after the last frame, which left the client
    # up to a send period (50 ms) before the kill -- plus the kill's own delivery: measured
    # 0.233-0.305 s after it, so the floor allows two periods; the bound that matters is the
    # ceiling and the flat fins below
    from protocols.board.core import FAILSAFE_TIMEOUT_S

    assert failsafe["failsafe"] in ("heartbeat_timeout", "command_timeout")
    assert FAILSAFE_TIMEOUT_S - 0.1 <= t_failsafe <= FAILSAFE_TIMEOUT_S + 0.05
    # rays slew to 0 at the servo rate (600°/s: 45° in 75 ms) once the failsafe is declared,
    # and the fins are flat within 0.5 s of the kill (the figure)
    assert t_flat - t_failsafe <= 0.12
    assert t_flat <= 0.5
    # and the board says so over the protocol to the next controller
    with connect(urls["tcp"]) as v:
        st = v.status()
    assert st.failsafe.name.lower() == failsafe["failsafe"] and st.fins_flat and st.applied.flat


@pytest.mark.parametrize("motion", ["translational", "rotational"])
def test_brake_schedule_on_the_emulator_matches_sim(emulators, motion):
    """Chapter 3's braking test as a command schedule (``sim.runs.braking.brake_on_vehicle``, what
    ``squidctl brake --target`` runs): over TCP to the emulator in another process it stops
    within 2 % of the in-process vehicle (lockstep: in fact to float32)."""
    from sim.model.charts import load_chart
    from sim.model.params import load_preset
    from sim.runs.braking import brake_on_vehicle, brake_test

    urls, _ = emulators
    report = brake_test(motion, load_preset(), load_chart("ch4"), brake_freqs_hz=[1.0])
    with connect("sim") as v:
        (ref,) = brake_on_vehicle(v, report)
    with connect(urls["tcp"]) as v:
        (got,) = brake_on_vehicle(v, report)
    assert ref.travel > 0.1 and ref.stop_time_s > 0.5  # a real brake, not a no-op
    assert got.travel == pytest.approx(ref.travel, rel=0.02)
    assert got.stop_time_s == pytest.approx(ref.stop_time_s, rel=0.02)
    # and the figures agree far better than the 2 % the issue asks for
    assert abs(got.travel - ref.travel) <= 1e-5 * ref.travel + 1e-6


def test_signed_link_end_to_end_and_unsigned_client_is_ignored():
    from protocols.board.emulator import BoardEmulator
    from protocols.client.vehicle import BoardVehicle
    from protocols.links.transport import LoopPair
    from protocols.wire import codec
    from sim.core.errors import InputError

    key = bytes(range(32))
    with connect("loop://", signing=codec.Signing(key)) as v:
        assert v.arm()
        v.set_command(FinCommand.both(1.0, 45.0))
        assert v.advance(50)[6] > 0
        assert v.emulator.parser.stats.unsigned_rejected == 0
    pair = LoopPair()
    emu = BoardEmulator(pair.b, signing=codec.Signing(key)).start()
    try:
        rogue = BoardVehicle(pair.a, timeout_s=0.5)  # no key
        try:
            deadline = time.monotonic() + 5
            while rogue.silent_s() is None and time.monotonic() < deadline:
                time.sleep(0.02)  # the board's signed telemetry reaches the rogue first
            with pytest.raises(InputError, match="COMMAND_ACK"):
                rogue.arm()
            assert not emu.armed and emu.parser.stats.unsigned_rejected > 0
        finally:
            rogue.close()
    finally:
        emu.stop()
        pair.close()


def test_emulator_without_physics_reports_the_origin():
    from protocols.board.emulator import BoardEmulator
    from protocols.client.vehicle import BoardVehicle
    from protocols.links.transport import LoopPair

    pair = LoopPair()
    emu = BoardEmulator(pair.b, physics=False).start()
    try:
        with BoardVehicle(pair.a) as v:
            v.arm()
            v.set_command(FinCommand.both(1.0, 45.0))
            state = v.advance(20)
            assert np.all(state == 0.0)
            assert v.wait_status(lambda s: s.max_ray_angle_deg > 5.0, 2.0).applied.right_freq_hz == 1.0
    finally:
        emu.stop()
        pair.close()


def test_lockstep_refuses_an_emulator_with_another_dt_or_model():
    """brake/sim --target URL: numbers from an emulator running other parameters would be
    silently wrong; SQUID_BOARD_INFO's dt and model fingerprint catch it."""
    from protocols.board.emulator import BoardEmulator, model_fingerprint
    from protocols.client.vehicle import BoardVehicle
    from protocols.links.transport import LoopPair
    from sim.core.errors import InputError
    from sim.model.params import load_preset

    heavy = load_preset().replace(mass_kg=70.0)
    assert model_fingerprint(heavy) != model_fingerprint(None)
    pair = LoopPair()
    emu = BoardEmulator(pair.b, params=heavy).start()
    try:
        with BoardVehicle(pair.a) as v:  # expects the model4 preset
            info = v.board_info()
            assert info.emulator and info.physics and info.dt_s == 0.01
            assert info.model_crc == model_fingerprint(heavy)
            with pytest.raises(InputError, match="other parameters"):
                v.advance(1)
        with BoardVehicle(pair.a, dt=0.02, params=heavy) as v:
            with pytest.raises(InputError, match="steps 0.01 s"):
                v.advance(1)
        with BoardVehicle(pair.a, params=heavy) as v:
            assert v.advance(3) is not None  # the same model: accepted
    finally:
        emu.stop()
        pair.close()


def test_a_lockstep_run_whose_board_fell_into_its_failsafe_is_void_not_a_result():
    """A controller silent past the emulator's watchdog (on a fresh install numba's compiler
    once held the client's GIL that long) gives the clock back to the board: every state it
    reports from then on belongs to no schedule, so the next advance raises -- a brake on
    such a run once reported 1137 m travelled instead of 40 cm."""
    from protocols.board.emulator import BoardEmulator
    from protocols.client.vehicle import BoardVehicle, LinkLostError
    from protocols.links.transport import LoopPair

    pair = LoopPair()
    emu = BoardEmulator(pair.b).start()
    try:
        with BoardVehicle(pair.a, command_ttl_s=0.05) as v:
            v.reboot()
            assert v.arm()
            v.set_command(FinCommand.both(1.0, 45.0))
            v.advance(10)
            v._heartbeat_period = 1e9  # the client goes silent: no heartbeat, and its
            time.sleep(emu.heartbeat_timeout_s + 0.3)  # command is not renewed (TTL)
            with pytest.raises(LinkLostError, match="left lockstep.*the run is void"):
                v.advance(10)
            assert emu.failsafe is not m.Failsafe.NONE  # the watchdog, not the test, ended it
    finally:
        emu.stop()
        pair.close()
