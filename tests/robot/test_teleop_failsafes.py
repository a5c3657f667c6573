"""The vehicle failsafes and pre-arm checks in teleop (issue 26): ``sim.operator.failsafe``, the one
implementation ``mavlink serve`` runs, on the reports of the sensor-level simulated board
(``protocols.client.vehicle.in_process_sensor_board`` with a ``[[fault]]``), through
``protocols.ground.operator.SteppedVehicle`` and ``sim.operator.realtime.OperatorSession`` fed by a key script,
paced to the wall clock as a live session is.

The time from fault to action is the board's own clock (the emulator's model time) read at
the step that acted, minus the fault's start and the failsafe's timeout
(``python tests/robot/test_teleop_failsafes.py`` prints three runs of each)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import pytest

from sim.model.params import load_preset
from sim.operator.failsafe import ACTION_DISARM, FS_LEAK_SURFACE, HealthSettings

FAULT_AT_S = 2.0


@dataclass
class Run:
    events: list[str]
    acted_s: float | None       # board time of the step that announced the failsafe
    board_armed_after: list[bool]  # the board's own status after the action
    session: object
    fins_after: list[tuple[float, float]]
    screen: str                 # the live screen at the end, as text
    board_disarmed_s: float | None = None  # board time its own status first said disarmed


def _run(faults, settings: HealthSettings, keys, duration_s: float, marker: str,
         arming_check: int | None = None) -> Run:
    from protocols.board.sensors.simulated import SensorConfig
    from protocols.client.vehicle import in_process_sensor_board
    from protocols.ground.operator import SteppedVehicle
    from sim.operator.controls import OperatorControls
    from sim.operator.realtime import OperatorSession, Pacer, run_scripted

    params = load_preset()
    board = in_process_sensor_board(SensorConfig.load(fault=faults), params=params)
    emulator = board.emulator
    vehicle = SteppedVehicle(board, params)
    session = OperatorSession(vehicle, OperatorControls(), failsafe_settings=settings,
                              arming_check=arming_check)
    acted: list[float] = []
    after: list[bool] = []
    fins: list[tuple[float, float]] = []
    disarmed_at: list[float] = []

    def on_step(s) -> None:
        if not acted and any(marker in e for e in s.events):
            acted.append(emulator.model_time_s)
        elif acted:
            status = board._status  # the board's last status, as the client heard it
            if status is not None:
                if not status.armed and not disarmed_at:
                    disarmed_at.append(emulator.model_time_s)
                after.append(bool(status.armed))
                fins.append((status.applied.right_freq_hz, status.applied.left_freq_hz))

    try:
        # the fault is at a board time: start the session's clock with the board's
        while emulator.model_time_s < 0.2:
            time.sleep(0.01)
        pacer = Pacer(100.0)
        run_scripted(session, keys, duration_s, pacer, on_step)
        screen = _screen_text(session, pacer, vehicle)
    finally:
        vehicle.safe_stop()
    return Run(list(session.events), acted[0] if acted else None, after, session, fins, screen,
               disarmed_at[0] if disarmed_at else None)


def _screen_text(session, pacer, vehicle) -> str:
    """The live screen as teleop draws it now (squidctl._teleop_live), as plain text."""
    from rich.console import Console

    from sim.operator.controls import KEYS_HELP
    from sim.operator.realtime import PhysicsLoop
    from squidctl._teleop_live import _screen
    from squidctl._teleop_view import render

    console = Console(width=140, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    console.print(_screen(render, PhysicsLoop(session, pacer), pacer, vehicle, KEYS_HELP))
    console.file.close()
    return console.export_text()


def leak_surface_case() -> Run:
    """FS_LEAK_ENABLE = 2 (surface), swimming at the surface: surface -> no depth to climb
    from (shallower than 0.3 m) -> flat fins, disarmed; the leak's timeout is 0 s."""
    return _run([{"sensor": "leak", "kind": "detected", "start_s": FAULT_AT_S,
                  "duration_s": 20.0}],
                HealthSettings(leak_action=FS_LEAK_SURFACE), [(0.3, "m"), (0.4, "w")],
                FAULT_AT_S + 1.2, "Leak Detected")


def battery_low_case() -> Run:
    """BATT_LOW_TIMER 1 s, BATT_FS_LOW_ACT 2 (disarm): 1 s below 7.0 V -> disarmed."""
    return _run([{"sensor": "battery", "kind": "bias", "bias": -1.5, "start_s": FAULT_AT_S,
                  "duration_s": 20.0}],
                HealthSettings(batt_low_timer_s=1.0, batt_low_action=ACTION_DISARM),
                [(0.3, "m"), (0.4, "w")], FAULT_AT_S + 2.0, "Battery 1 is low")


def test_a_leak_surfaces_within_a_tenth_of_a_second_and_then_nothing_moves():
    r = leak_surface_case()
    assert r.acted_s is not None, r.events
    delay = r.acted_s - FAULT_AT_S
    print(f"leak -> surface/disarm {delay:+.3f} s")
    assert -0.02 <= delay <= 0.1, (delay, r.events)
    assert "FAILSAFE Leak Detected: surfacing" in r.events, r.events
    assert "surface: at the surface, disarmed" in r.events, r.events
    assert not r.session.controls.armed
    # the board's own status: disarmed and flat fins from 0.3 s after the action on
    assert r.board_armed_after and not any(r.board_armed_after[30:]), r.board_armed_after[:40]
    assert all(f == (0.0, 0.0) for f in r.fins_after[30:])
    summary_kinds = [f.kind for _, f in r.session.failsafe_events]
    assert summary_kinds[0] == "leak"
    # the screen: the banner (the leak is still wet) over DISARMED, the event line
    assert "FAILSAFE: leak" in r.screen and "DISARMED" in r.screen, r.screen
    assert "surface: at the surface, disarmed" in r.screen


def test_a_low_battery_disarms_after_its_timer():
    r = battery_low_case()
    assert r.acted_s is not None, r.events
    delay = r.acted_s - FAULT_AT_S - 1.0
    print(f"battery low -> disarm {delay:+.3f} s after BATT_LOW_TIMER")
    assert -0.02 <= delay <= 0.1, (delay, r.events)
    assert any(e.startswith("FAILSAFE Battery 1 is low") and e.endswith("disarmed, flat fins")
               for e in r.events), r.events
    assert r.board_armed_after and not any(r.board_armed_after[30:])
    from sim.operator.realtime import session_summary

    summary = session_summary(r.session, 1.0)
    assert summary["failsafes"][0]["kind"] == "battery_low"
    assert summary["failsafes"][0]["action"] == "disarm"
    assert any(e.startswith("FAILSAFE Battery 1 is low") for e in summary["events"])


def test_arming_is_refused_with_a_leak_then_a_low_battery_and_the_board_never_arms():
    r = _run([{"sensor": "leak", "kind": "detected", "start_s": 0.0, "duration_s": 1.0},
              {"sensor": "battery", "kind": "bias", "bias": -1.5, "start_s": 0.0,
               "duration_s": 60.0}],
             HealthSettings(), [(0.6, "m"), (0.7, "w"), (2.2, "m"), (2.3, "w")], 2.6,
             "PreArm: Leak Detected")
    prearm = [e for e in r.events if e.startswith("PreArm:")]
    assert prearm[0] == "PreArm: Leak Detected", r.events
    assert prearm[1].startswith("PreArm: Battery 1 ") and prearm[1].endswith(
        "below arming 7.00V"), r.events
    assert len(prearm) == 2
    assert not r.session.controls.armed and not r.session.ever_armed
    assert r.board_armed_after and not any(r.board_armed_after)
    assert all(f == (0.0, 0.0) for f in r.fins_after)


if __name__ == "__main__":  # three runs of each, for the figures in docs/mavlink.md
    for name, case, timeout in (("leak (FS_LEAK_ENABLE=2)", leak_surface_case, 0.0),
                                ("battery low (BATT_FS_LOW_ACT=2)", battery_low_case, 1.0)):
        runs = [case() for _ in range(3)]
        print(name, "fault -> action - timeout:",
              ", ".join(f"{r.acted_s - FAULT_AT_S - timeout:+.3f} s" for r in runs),
              "| -> the board's status says disarmed:",
              ", ".join(f"{r.board_disarmed_s - FAULT_AT_S - timeout:+.3f} s" for r in runs))


def test_failsafe_params_from_an_exported_qgc_file_set_teleops_checks(tmp_path):
    """teleop --failsafe-params: an exported QGC file with BATT_LOW_VOLT raised above a full
    pack refuses the arm with the file's threshold; a Mission Planner file with ARMING_CHECK 0
    lets it arm (ArduPilot's "checks disabled"); the other lines of the export are the values
    in force and change nothing."""
    from protocols.ground.gcs_params import (
        DefaultSettings,
        ParamTable,
        dumps_qgc,
        teleop_failsafe_settings,
    )

    params = load_preset()
    exported = dumps_qgc(ParamTable(params, DefaultSettings(params), writable_vehicle=False))
    qgc = tmp_path / "tank.params"
    qgc.write_text(exported.replace("\tBATT_LOW_VOLT\t7\t", "\tBATT_LOW_VOLT\t8.6\t"))
    settings, check = teleop_failsafe_settings(qgc, params)
    assert settings.batt_low_volt == pytest.approx(8.6, abs=1e-6)
    assert check == 1 and settings.leak_action == HealthSettings().leak_action
    refused = _run([], settings, [(0.3, "m")], 1.0, "PreArm:", arming_check=check)
    prearm = [e for e in refused.events if e.startswith("PreArm:")]
    assert prearm and prearm[0].endswith("below arming 8.60V"), refused.events
    assert not refused.session.controls.armed
    assert not any(refused.board_armed_after)

    mp = tmp_path / "tank.param"
    mp.write_text("BATT_LOW_VOLT,8.6\nARMING_CHECK,0\n")
    settings, check = teleop_failsafe_settings(mp, params)
    assert check == 0
    armed = _run([], settings, [(0.3, "m")], 1.0, "never said", arming_check=check)
    assert not [e for e in armed.events if e.startswith("PreArm:")], armed.events
    assert armed.session.controls.armed


@pytest.mark.parametrize("text, said", [
    ("PILOT_MAX_HZ,1.5\n", "tank.param:1: PILOT_MAX_HZ is not a teleop setting"),
    ("BATT_LOW_VOLT,40\n", "tank.param:1: BATT_LOW_VOLT must be in 0..30"),
    ("NO_SUCH_PARAM,1\n", "tank.param:1: unknown parameter NO_SUCH_PARAM"),
    ("BATT_LOW_VOLT 7 9\n", "tank.param:1: expected 'NAME,value'"),
])
def test_failsafe_params_file_errors_are_one_line_exit_2(tmp_path, text, said):
    import subprocess
    import sys

    path = tmp_path / "tank.param"
    path.write_text(text)
    keys = tmp_path / "keys.txt"
    keys.write_text("0.1 m\n")
    run = subprocess.run([sys.executable, "-m", "squidctl", "teleop", "--keys", str(keys),
                          "--failsafe-params", str(path)], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2, run
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and said in lines[0], run.stderr
