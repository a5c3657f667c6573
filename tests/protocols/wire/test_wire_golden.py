"""Byte identity of every frame the tree sends: one or more instances of every message
dataclass bound to the dialect, plus the frames built on the boards' own paths (busy reply,
board serve's and the emulator's SQUID_BOARD_INFO with sensor flags, the client's
COMMAND_LONG, board serve's and the simulated board's sensor frames), against bytes recorded
from the codec before the wire format was declared once (wire_golden.json, from f10182b:
the per-message encoders and decoders written by hand).  A change of any byte of any
frame fails here, naming the case."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from protocols.board.core import busy_frame
from protocols.wire import codec
from protocols.wire import messages as m

GOLDEN = json.loads((Path(__file__).with_name("wire_golden.json")).read_text())


def enc() -> codec.Encoder:
    # a target other than 1/1 and ids other than the defaults: a swapped field shows
    return codec.Encoder(200, 190, 7, 3)


MESSAGES = {
    "fin_wave": m.FinWaveSet(1.25, 45.0, -10.5, 1.5, -0.75, 30.0, 12.0, 0.8),
    "fin_wave_default": m.FinWaveSet(),
    "ray_setpoints": m.RaySetpoints(tuple(range(-1750, 1850, 100)), (1 << 36) - 1 - 5),
    "caudal": m.CaudalAngles(12.5, -3.25),
    "trim_all": m.Trim(5.0, -2.5, 10.0, 20.0, 15.0),
    "trim_bg": m.Trim(bg_mm=12.0),
    "trim_none": m.Trim(),
    "all_stop": m.AllStop(2),
    "board_status": m.BoardStatus(123456, True, m.Failsafe.NONE,
                                  m.FinWaveSet(1.0, 40.0, 0.0, 1.0, 0.5, 20.0, 5.0, 1.0),
                                  -7.5, 7.412, m.Fault.LEAK | m.Fault.RATE_LIMITED, 120, 5000, 7,
                                  42.5),
    "board_status_default": m.BoardStatus(),
    "board_status_saturate": m.BoardStatus(supply_voltage_v=99.0, last_command_age_ms=2**33,
                                           commands_received=2**40, commands_rejected=2**33),
    "ray_angles": m.RayAngles(999, tuple(range(-3600, 3600, 200))),
    "sim_step": m.SimStep(5, 9),
    "sim_step_release": m.SimStep(m.SimStep.RELEASE, 65535),
    "board_info": m.BoardInfo(0.02, 0xDEADBEEF, 85.0, 500.0, 40.0, 17, True, True, True, True,
                              True),
    "board_info_default": m.BoardInfo(),
    "heartbeat_board": m.Heartbeat(12, 8, 128, 0, 4),
    "heartbeat_default": m.Heartbeat(),
    "arm": m.ArmDisarm(True),
    "disarm": m.ArmDisarm(False),
    "command_ack": m.CommandAck(400, 0),
    "timesync_request": m.Timesync(0, 123456789012),
    "timesync_answer": m.Timesync(987654321098765, 123456789012),
    "sys_status": m.SysStatus(7.4, 12, 3),
    "sys_status_unknown": m.SysStatus(None, 70000, 70000),
    "attitude": m.Attitude(1000, 0.1, -0.2, 3.0, 0.01, -0.02, 0.5),
    "local_position_ned": m.LocalPositionNed(1000, 1.5, -2.5, 0.75, 0.1, 0.2, -0.3),
}

LINK = SimpleNamespace(write=lambda data: None, read=lambda timeout: b"")


def _stream(frames) -> dict:
    hexes = [f.hex() for f in frames]
    return {"frames": len(hexes), "sha256": hashlib.sha256("".join(hexes).encode()).hexdigest()}


def _sensor_config():
    from protocols.board.sensors.simulated import SensorConfig

    return SensorConfig.load(dvl={"enabled": True}, position={"enabled": True}, fault=[
        {"sensor": "dvl", "kind": "stuck", "start_s": 0.5, "duration_s": 0.5},
        {"sensor": "depth", "kind": "stuck", "start_s": 0.5, "duration_s": 0.5},
        {"sensor": "imu", "kind": "stuck", "start_s": 0.5, "duration_s": 0.5},
        {"sensor": "leak", "kind": "detected", "start_s": 1.0, "duration_s": 0.5}])


def board_frames() -> dict:
    """The frames built on the boards' own paths, as each board builds them."""
    from protocols.board.emulator import BoardEmulator
    from protocols.board.runtime import ServedBoard
    from protocols.board.sensors import SensorSet
    from protocols.board.sensors.simulated import SimulatedSensors

    out = {"board_busy": busy_frame(enc(), 1234), "board_busy_saturate": busy_frame(enc(), 2**40),
           # what protocols.client.vehicle sends for a command other than arm/disarm
           "command_long_request": enc().encode(codec.raw(codec.MSG_COMMAND_LONG, {
               "target_system": 7, "target_component": 3, "command": 512, "param1": 42108.0}))}
    for flags in (0, 4 | 8, 4 | 8 | 16 | 32):
        for cal in (False, True):
            b = ServedBoard(LINK, dt=0.02, sensors=SimpleNamespace(flags=flags), calibrated=cal)
            b.encoder = enc()
            out[f"served_board_info_{flags}_{int(cal)}"] = b.board_info_frame()
    b = ServedBoard(LINK, dt=0.02, sensors=None, calibrated=True)
    b.encoder = enc()
    out["served_board_info_nosensors"] = b.board_info_frame()
    for name, kw in (("sensors", {"sensors": SimulatedSensors()}),
                     ("all_sensors", {"sensors": SimulatedSensors(_sensor_config())}),
                     ("lockstep", {}), ("nophysics", {"physics": False})):
        emu = BoardEmulator(LINK, **kw)
        if name == "all_sensors":
            emu.calibrated = True
        emu.encoder = enc()
        out[f"emulator_board_info_{name}"] = emu.board_info_frame()
    # the simulated board's sensors over 2 s of a moving state, faults included
    s = SimulatedSensors(_sensor_config())
    state = np.array([1.0, 2.0, 1.5, 0.05, -0.03, 0.4, 0.3, 0.01, 0.02, 0.01, -0.02, 0.05])
    e = enc()
    out["simulated_sensors"] = _stream(e.encode(f) for k in range(200)
                                       for f in s.sample(k * 0.01, state))
    # board serve's sensors, fresh readings put in as its poll thread does
    later = time.monotonic() + 100
    ss = SensorSet(depth=SimpleNamespace(surface_mbar=1013.0), imu=object(), battery=object(),
                   leak=object())
    ss._pressure = (later, SimpleNamespace(pressure_mbar=1100.5, temperature_c=14.25), 0.9)
    ss._attitude = (later, (0.1, 0.2, 0.3, 0.0, 0.01, 0.02))
    ss._battery = (later, SimpleNamespace(voltage_v=7.35, consumed_mah=120.4, current_a=1.25,
                                          remaining_pct=80))
    ss._leak = (later, True)
    ss._enclosure = (later, 31.5)
    e = enc()
    out["sensor_set"] = _stream(e.encode(f) for f in ss.telemetry(4321))
    return out


# every dataclass bound when the table was recorded (a later message has no old bytes to
# match: its round trip and conformance check hold it instead)
RECORDED = {"FinWaveSet", "RaySetpoints", "CaudalAngles", "Trim", "AllStop", "BoardStatus",
            "RayAngles", "SimStep", "BoardInfo", "Heartbeat", "ArmDisarm", "CommandAck",
            "Timesync", "SysStatus", "Attitude", "LocalPositionNed", "BoardBusy"}


def test_the_golden_table_covers_every_message_bound_when_it_was_recorded():
    covered = {type(msg).__name__ for msg in MESSAGES.values()} | {"BoardBusy"}  # board_busy
    assert covered == RECORDED <= {cls.__name__ for cls in m.BOUND}
    assert set(MESSAGES) | set(board_frames()) == set(GOLDEN)


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_every_message_encodes_to_the_recorded_bytes(name):
    assert enc().encode(MESSAGES[name]).hex() == GOLDEN[name]


def test_every_board_frame_is_the_recorded_bytes():
    got = board_frames()
    for name, frame in got.items():
        want = GOLDEN[name]
        assert (frame if isinstance(frame, dict) else frame.hex()) == want, name


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_every_recorded_frame_decodes_to_its_dataclass_and_back(name):
    # floats arrive as float32 and volts as mV: the decoded message is the one the frame
    # carries, so it encodes to the same bytes again
    got = codec.decode(bytes.fromhex(GOLDEN[name]))
    assert [type(x) for x in got] == [type(MESSAGES[name])]
    assert enc().encode(got[0]).hex() == GOLDEN[name]
