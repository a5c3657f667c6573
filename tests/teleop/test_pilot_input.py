"""A ground station's pilot input (MANUAL_CONTROL over UDP on 127.0.0.1) as a teleop input
device: the same PhysicsLoop as the keyboard, arming only by m or the station's arm command,
stale frames never applied and the sticks back to zero 0.5 s after the last frame."""

from __future__ import annotations

import select
import socket
import threading
import time

import pytest

from protocols.ground.pilot_input import STALE_AFTER_S, MavlinkPilot, parse_pilot_url
from sim.core.errors import InputError
from sim.core.states import IX
from tests.support.ground import Station
from tests.support.input_sink import Sink


def _arrived(device, timeout=2.0):
    ready, _, _ = select.select([device.sock], [], [], timeout)
    assert ready, "the frame did not arrive on 127.0.0.1"


@pytest.fixture
def pilot():
    offset = [0.0]
    device = MavlinkPilot("udpin:127.0.0.1:0", clock=lambda: time.time() + offset[0])
    station = Station(int(device.url.rsplit(":", 1)[1]))
    yield device, station, offset
    station.close()
    device.close()


def test_sticks_feed_the_axes_and_a_stale_frame_is_never_applied(pilot):
    device, station, offset = pilot
    sink = Sink()
    station.sticks(x=500, r=-1000, z=0)  # half ahead, full left, full dive
    _arrived(device)
    device.poll(0.0, sink)
    assert sink.axes == [("surge", 0.5), ("turn", 1.0), ("depth", 1.0)]
    assert sink.keys == [] and "from the ground station" in sink.events[-1]
    station.sticks(x=500, r=-1000, z=0)  # the same sticks again: nothing new to feed
    _arrived(device)
    device.poll(0.0, sink)
    assert len(sink.axes) == 3

    offset[0] = STALE_AFTER_S + 0.1  # no frame for 0.6 s: the sticks go back to zero
    device.poll(0.0, sink)
    assert sink.axes[3:] == [("surge", 0.0), ("turn", 0.0), ("depth", 0.0)]
    assert "sticks to zero" in sink.events[-1] and device.timeouts == 1
    device.poll(0.0, sink)
    assert len(sink.axes) == 6  # once, not at every step

    station.sticks(x=1000)  # this frame is 0.6 s old when the loop reads it: dropped
    _arrived(device)
    device.poll(0.0, sink)
    assert len(sink.axes) == 6 and device.stale_frames == 1

    offset[0] = 0.0
    station.sticks(x=1000, target=2)  # for another vehicle: ignored
    station.sticks(x=0x7FFF, z=0x7FFF, r=0x7FFF)  # every axis "invalid": neutral
    station.sticks(x=1000)
    time.sleep(0.05)
    device.poll(0.0, sink)
    assert sink.axes[6:] == [("surge", 1.0)]
    assert device.summary()["pilot"]["manual_controls"] == 4  # the first two, these two


def test_brake_latches_the_sticks_until_centred_and_arming_is_the_stations_command(pilot):
    device, station, _ = pilot
    sink = Sink()
    station.sticks(x=800)
    station.sticks(x=800, buttons=1)  # brake pressed with the stick held
    station.sticks(x=800, buttons=0)  # still held: latched, not fed
    station.sticks(x=30)  # inside the neutral band: centred, so 0 (lets the brake finish)
    station.sticks(x=600)  # drives again
    time.sleep(0.05)
    device.poll(0.0, sink)
    assert sink.keys == ["space"]
    assert [v for name, v in sink.axes if name == "surge"] == [0.8, 0.0, 0.6]
    assert "arm" not in sink.keys  # stick input never arms

    station.arm()
    _arrived(device)
    device.poll(0.0, sink)
    assert sink.keys[-1] == "arm"
    sink.armed = True  # the loop's step armed the vehicle
    device.poll(0.0, sink)  # the answer goes out at the next poll
    station.arm()
    _arrived(device)
    device.poll(0.0, sink)
    sink.armed = False  # this time the vehicle refused
    device.poll(0.0, sink)
    station.arm(False)
    _arrived(device)
    device.poll(0.0, sink)
    assert sink.keys[-3:] == ["arm", "arm", "disarm"]
    station.listen(0.3)
    acks = [m.result for m in station.heard if m.get_type() == "COMMAND_ACK"]
    assert acks == [0, 4, 0]  # ACCEPTED, FAILED, ACCEPTED
    beats = [m for m in station.heard if m.get_type() == "HEARTBEAT"]
    assert beats and beats[0].type == 12 and beats[0].custom_mode == 19  # a submarine, MANUAL


@pytest.mark.parametrize("url, words", [("udp:1:2", "malformed --pilot"),
                                        ("udpin:127.0.0.1:99999", "port must be"),
                                        ("udpout:127.0.0.1:0", "port must be")])
def test_bad_pilot_urls(url, words):
    with pytest.raises(InputError, match=words):
        parse_pilot_url(url)


@pytest.mark.slow  # a session paced to the wall clock
def test_a_ground_station_drives_a_paced_session_and_its_silence_stops_the_fins():
    """The whole path over 127.0.0.1: the station streams full ahead at 20 Hz; disarmed,
    nothing moves; its arm command arms (ACK accepted), the fins swim; 0.5 s after its last
    frame the fins are flat again, never before."""
    from sim.model.sixdof import Simulator
    from sim.operator.controls import OperatorControls
    from sim.operator.realtime import OperatorSession, Pacer, PhysicsLoop

    device = MavlinkPilot("udpin:127.0.0.1:0")
    station = Station(int(device.url.rsplit(":", 1)[1]))
    session = OperatorSession(Simulator(dt=0.01), OperatorControls())
    loop = PhysicsLoop(session, Pacer(100.0), [device])
    steps = []
    last_frame = []

    def stream():
        start, armed = time.monotonic(), False
        while (t := time.monotonic() - start) < 1.5:
            if t >= 0.5 and not armed:
                station.arm()
                armed = True
            station.sticks(x=1000)
            last_frame[:] = [time.monotonic()]
            time.sleep(0.05)
        station.listen(0.2)

    sender = threading.Thread(target=stream)
    try:
        sender.start()
        loop.run(2.6, on_step=lambda s: steps.append(
            (time.monotonic(), s.controls.armed, s.command.right.freq_hz)))
        sender.join(5)
    finally:
        device.close()
        station.close()
    before = [f for _, armed, f in steps if not armed]
    assert before and all(f == 0.0 for f in before)  # disarmed: sticks alone move nothing
    swimming = [t for t, armed, f in steps if armed and f == 2.0]
    assert swimming, "the armed vehicle never swam at full ahead"
    assert session.state[IX] > 0.05
    silence = swimming[-1] - last_frame[0]  # last full-ahead step after the last frame
    print(f"fins flat {silence:.3f} s after the station's last frame")
    assert STALE_AFTER_S - 0.06 < silence < STALE_AFTER_S + 0.25
    assert steps[-1][2] == 0.0
    acks = [m.result for m in station.heard if m.get_type() == "COMMAND_ACK"]
    assert acks == [0]


@pytest.mark.slow  # a session paced to the wall clock, from the CLI
def test_teleop_pilot_headless_from_the_cli(cli):
    """`teleop --pilot udpin:... --duration` runs headless, paced, and ends flat and disarmed."""
    import json

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    station = Station(port)
    done = threading.Event()

    def stream():
        armed_at = None
        while not done.is_set():
            station.sticks(x=1000)
            station.listen(0.05)
            beats = [m for m in station.heard if m.get_type() == "HEARTBEAT"]
            if beats and armed_at is None:  # the vehicle is there: arm it
                station.arm()
                armed_at = time.monotonic()

    sender = threading.Thread(target=stream)
    sender.start()
    try:
        result = cli("teleop", "--pilot", f"udpin:127.0.0.1:{port}", "--duration", "3",
                     "--format", "json")
    finally:
        done.set()
        sender.join(5)
        station.close()
    assert result.exit_code == 0, result.stderr
    assert f"udpin:127.0.0.1:{port}" in result.stderr
    summary = json.loads(result.stdout)
    assert summary["arming"] == "armed during the session"
    assert summary["pilot"]["manual_controls"] > 10
    assert summary["final_state"]["X"] > 0.02 and "realtime_factor" in summary
    assert summary["safe_stop"].startswith("confirmed")
    assert summary["stopped_by"] == "end of --duration"


@pytest.mark.parametrize("args, words", [
    (["--pilot", "udp:x", "--duration", "1"], "malformed --pilot"),
    (["--pilot", "udpin:127.0.0.1:0", "--duration", "1", "--joystick", "/dev/input/js0"],
     "--joystick drives a live session"),
    (["--duration", "1"], "--duration is for a headless run"),
    (["--replay", "log.csv", "--pilot", "udpin:127.0.0.1:0"], "--replay takes no --pilot"),
])
def test_bad_pilot_options_are_one_line_and_exit_2(cli, args, words):
    result = cli("teleop", *args)
    assert result.exit_code == 2 and words in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
