"""The vehicle failsafes end to end: a fault injected in the simulated board at a board time,
``mavlink serve`` (GcsBridge) over it, a pymavlink ground station on 127.0.0.1.  One case =
one board, one arm, one fault; :func:`run_case` returns what was measured (used by
tests/mavlink/test_mavlink_failsafes.py and by ``python benchmarks/failsafe_timing.py``, which
runs every case three times for the table in docs/mavlink.md).

The time from fault to action is the board's own clock (the emulator's model time, real time
on its own thread) read when the bridge announces the action, minus the fault's start and the
failsafe's timeout."""

from __future__ import annotations

import time
from dataclasses import dataclass

from protocols.board.sensors.simulated import SensorConfig
from protocols.client.vehicle import in_process_sensor_board
from tests.support.ground import start_bridge, stop_bridge

FAULT_AT_S = 3.0


@dataclass(frozen=True)
class Case:
    name: str
    fault: dict
    params: dict          # PARAM_SET before arming
    timeout_s: float      # the failsafe's own delay after the fault
    text: str             # the STATUSTEXT announcing it
    disarms: bool
    mode: int = 19        # the ArduSub mode it is flown in (19 MANUAL; the crash check: 0 STABILIZE)
    # a failsafe whose timer starts when a derived condition holds (sim.operator.failsafe's timer
    # name), not at the fault itself: its delay is measured from that condition's onset
    condition: str | None = None


CASES = {
    "leak": Case("leak", {"sensor": "leak", "kind": "detected", "duration_s": 20.0},
                 {"FS_LEAK_ENABLE": 2}, 0.0, "Leak Detected", True),
    "battery_low": Case("battery_low", {"sensor": "battery", "kind": "bias", "bias": -1.5,
                                        "duration_s": 20.0},
                        {"BATT_LOW_TIMER": 1.0, "BATT_FS_LOW_ACT": 2}, 1.0,
                        "Battery 1 is low", True),
    "battery_critical": Case("battery_critical", {"sensor": "battery", "kind": "bias",
                                                  "bias": -2.0, "duration_s": 20.0},
                             {"BATT_LOW_TIMER": 1.0, "BATT_CRT_VOLT": 6.5, "BATT_FS_CRT_ACT": 2},
                             1.0, "Battery 1 is critical", True),
    "pressure": Case("pressure", {"sensor": "enclosure", "kind": "bias", "bias": 100.0,
                                  "duration_s": 20.0},
                     {"FS_PRESS_ENABLE": 1}, 2.0, "Internal pressure critical!", False),
    "temperature": Case("temperature", {"sensor": "enclosure", "kind": "bias", "bias_c": 40.0,
                                        "duration_s": 20.0},
                        {"FS_TEMP_ENABLE": 1}, 2.0, "Internal temperature critical!", False),
    "depth": Case("depth", {"sensor": "depth", "kind": "dropout", "duration_s": 20.0}, {},
                  0.4, "Depth sensor error!", False),
    # the IMU says the hull rolls 60° in 0.5 s (knocked over), more than STABILIZE can level
    # out in 2 s: CRASH_CHECK_TRIGGER's 2 s run from the moment the estimated tilt passes 30°
    # (nominally 0.25 s after the onset; later while STABILIZE rolls the true hull against
    # it): `onset_s` in the result is that moment, and the delay is measured from it
    "crash": Case("crash", {"sensor": "imu", "kind": "bias", "bias_roll": 60.0, "ramp_s": 0.5,
                            "duration_s": 20.0},
                  {"FS_CRASH_CHECK": 2}, 2.0, "Crash detected", True, mode=0,
                  condition="crash"),
    "pilot": Case("pilot", {}, {"FS_PILOT_TIMEOUT": 1.0, "FS_PILOT_INPUT": 2}, 1.0,
                  "Failsafe: lost manual control", True),
    "gcs": Case("gcs", {}, {"FS_GCS_TIMEOUT": 1.0}, 1.0, "Failsafe: GCS heartbeat lost", True),
}


@dataclass
class Result:
    case: str
    delay_s: float          # onset -> action, board clock, minus the timeout
    statustext: str         # as the pymavlink station received it
    disarmed: bool
    fins_flat_after: bool   # every board status after the disarm: N = 0 and rays flat
    # the board time the failsafe's condition began (the fault itself, or for a derived
    # condition such as the crash check's tilt, when the bridge's timer started), minus the
    # fault's time
    onset_after_fault_s: float = 0.0


def _set_param(client, name: str, value: float) -> None:
    client.conn.mav.param_set_send(1, 1, name.encode(), float(value), 9)
    client.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == name)


def run_case(name: str) -> Result:
    case = CASES[name]
    faults = [dict(case.fault, start_s=FAULT_AT_S)] if case.fault else []
    vehicle = in_process_sensor_board(SensorConfig.load(fault=faults))
    board = vehicle.emulator
    marks: list[tuple[str, float]] = []
    onsets: list[float] = []  # board time of the derived condition's onset, at the event
    served = start_bridge(vehicle=vehicle)
    bridge = served.bridge

    def _mark(text: str) -> None:
        now_board = board.model_time_s
        marks.append((text, now_board))
        if case.condition and case.text in text:
            since = bridge.health_failsafes.held_since_s(case.condition)
            if since is not None:  # on the bridge's clock: carried back to the board's
                onsets.append(now_board - (bridge.clock() - since))

    bridge.on_event = _mark
    c = served.client
    try:
        for pid, value in case.params.items():
            _set_param(c, pid, value)
        while board.model_time_s < 1.0:
            c.drive(0.1)
        if case.mode != 19:  # once the board has measured what the mode needs
            c.conn.mav.command_long_send(1, 1, 176, 0, 1, case.mode, 0, 0, 0, 0, 0)  # DO_SET_MODE
            # the first stabilised mode designs its controller (numba compiles it on a fresh
            # clone: seconds): the ack waits for that
            ack = c.wait("COMMAND_ACK", 30.0, lambda m: m.command == 176)
            assert ack.result == 0, [t for t, _ in marks]
        assert c.arm().result == 0, [t for t, _ in marks]
        c.drive(0.5, x=500)  # swimming: the disarm must stop a moving robot
        last_input = None  # pilot / gcs: the board time of the last frame the fault stops
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and not any(case.text in t for t, _ in marks):
            before = board.model_time_s < FAULT_AT_S
            if name in ("pilot", "gcs"):
                if before or name == "gcs":
                    c.manual(x=500)
                if before or name == "pilot":
                    c.heartbeat()
                if before:
                    last_input = board.model_time_s
                time.sleep(0.05)
                c.pump()
            else:
                c.drive(0.05, x=500)
        fault_t = last_input if last_input is not None else FAULT_AT_S
        onset_t = fault_t
        if case.condition:
            assert onsets, f"{name}: the {case.condition} timer had not started at the event"
            onset_t = onsets[0]
        hit = [(t, at) for t, at in marks if case.text in t]
        assert hit, f"{name}: no {case.text!r}; events {[t for t, _ in marks]}"
        acted_at = hit[0][1]
        c.pump()
        seen = [m.text for _, m in c.seen if m.get_type() == "STATUSTEXT" and case.text in m.text]
        text = seen[0] if seen else c.wait("STATUSTEXT", 3.0, lambda m: case.text in m.text).text
        disarmed = not served.bridge.armed
        flat = True
        if case.disarms:
            t_end = time.monotonic() + 1.0
            statuses = []
            while time.monotonic() < t_end:
                c.drive(0.1, x=500)  # the pilot still pushes: nothing may move
                statuses.append(vehicle.status(timeout=1.0))
            flat = all(not s.armed and s.applied.right_freq_hz == 0.0
                       and s.applied.left_freq_hz == 0.0 for s in statuses[2:])
        return Result(name, acted_at - onset_t - case.timeout_s, text, disarmed, flat,
                      onset_t - fault_t)
    finally:
        stop_bridge(served)
