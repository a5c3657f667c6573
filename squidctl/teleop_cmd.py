"""``squidctl teleop``: the operator's real-time terminal simulator (thesis §4.4.5).

Every mode starts disarmed: ``m`` (the gamepad's Start, the ground station's arm command)
arms.  The session, its vehicle, its loop and its input devices are libraries
(``sim.operator.realtime``, ``protocols.ground.operator``, ``protocols.ground.pilot_input``; the terminal and gamepad
readers in ``_teleop_live`` and ``_joystick``); this module picks the devices, starts the run
and renders the summary."""

from __future__ import annotations

from pathlib import Path

import typer

from ._options import (
    baud_option,
    chart_option,
    current_option,
    format_option,
    params_option,
    target_option,
)
from ._output import OutputFormat, print_json, print_table

app = typer.Typer(invoke_without_command=True)


@app.callback(invoke_without_command=True)
def teleop(
    target: str = target_option("sim", "The vehicle:"),
    baud: int = baud_option(),
    params_file: Path = params_option(),
    chart: str = chart_option(),
    record: Path = typer.Option(None, "--record", help="Write every step's command and state (CSV)."),
    rate: float = typer.Option(100.0, "--rate", help="Physics rate [Hz]."),
    keys: Path = typer.Option(None, "--keys", help="Headless: a key script, lines 'SECONDS KEY'."),
    duration: float = typer.Option(None, "--duration",
                                   help="Headless run length [s] (default: last key + 5 s); "
                                        "with --pilot: a headless run this long."),
    realtime: bool = typer.Option(False, "--realtime/--fast", help="Headless: pace to the wall clock."),
    replay_log: Path = typer.Option(None, "--replay", help="Replay a recorded log's commands."),
    joystick: str = typer.Option(None, "--joystick",
                                 help="Linux gamepad, e.g. /dev/input/js0 (left stick surge/turn, "
                                      "right stick depth, A brake, B stop, Start arm)."),
    pilot: str = typer.Option(None, "--pilot", metavar="udpin:HOST:PORT",
                              help="A ground station's pilot input: MANUAL_CONTROL (MAVLink) on "
                                   "udpin:HOST:PORT (listen) or udpout:HOST:PORT; arms only by m "
                                   "or the station's arm command; sticks to zero 0.5 s after "
                                   "the last frame.  Paces the run to the wall clock."),
    current: str = current_option("--target sim only"),
    tlog: Path = typer.Option(None, "--tlog",
                              help="Record the link to the board, its frames and ours, as a "
                                   "MAVLink telemetry log (pymavlink's .tlog: mavlogdump.py, "
                                   "MAVExplorer); not with --target sim (no link)."),
    failsafe_params: Path = typer.Option(
        None, "--failsafe-params", metavar="FILE.params|FILE.param",
        help="The vehicle failsafes' settings and ARMING_CHECK by ArduSub's names (FS_LEAK_ENABLE, "
             "BATT_LOW_VOLT, BATT_FS_LOW_ACT, FS_CRASH_CHECK, ...) from a QGC .params or Mission "
             "Planner .param file (squidctl params export --format qgc|mp, edited); default: "
             "ArduSub's defaults (docs/mavlink.md, Failsafes)."),
    output: OutputFormat = format_option(),
) -> None:
    """Drive Model-4 from the keyboard (starts disarmed: m arms): live top view, depth,
    attitude, fins, link state, real-time factor."""
    import math

    from sim.core.errors import InputError

    if not (math.isfinite(rate) and 1.0 <= rate <= 1000.0):
        raise InputError(f"--rate must be between 1 and 1000 Hz, got {rate:g}")
    if tlog is not None:
        from protocols.ground.operator import check_tlog_target

        check_tlog_target(target)
    if failsafe_params is not None:
        from protocols.ground.gcs_params import read_param_file

        read_param_file(failsafe_params)  # a malformed file fails before anything is opened
    if replay_log is not None:
        for flag, given in (("--record", record), ("--keys", keys), ("--joystick", joystick),
                            ("--duration", duration), ("--pilot", pilot), ("--tlog", tlog),
                            ("--failsafe-params", failsafe_params)):
            if given is not None:
                raise InputError(f"--replay takes no {flag}: a replay runs the logged commands")
        if current is not None:
            raise InputError("--replay takes no --current: a replay runs the logged commands")
        _replay(replay_log, target, baud, params_file, chart, output)
        return
    if keys is not None or (pilot is not None and duration is not None):
        if joystick is not None:
            raise InputError("--joystick drives a live session; a --keys script (or --pilot "
                             "with --duration) runs headless")
        _headless(keys, pilot, duration, realtime, rate, target, baud, params_file, chart,
                  record, output, current, tlog, failsafe_params)
        return
    if duration is not None:
        raise InputError("--duration is for a headless run: --keys FILE, or --pilot URL")
    import sys

    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise InputError("teleop needs a terminal; use --keys FILE (or --pilot URL --duration "
                         "SECONDS) to run headless")
    _live(rate, target, baud, params_file, chart, record, joystick, pilot, current, output,
          tlog, failsafe_params)


def _current(text: str | None):
    from sim.model.current import parse_current

    return None if text is None else parse_current(text)


def _open(devices, rate, target, baud, params_file, chart, record, current, tlog=None,
          failsafe_params=None):
    """The session for the devices already opened (closed again if it cannot open)."""
    from protocols.ground.operator import open_session

    try:
        return open_session(target, rate, params_file, chart, baud, record,
                            current=_current(current), tlog=tlog,
                            failsafe_params=failsafe_params)
    except BaseException:
        for device in devices:
            device.close()
        raise


def _pilot(url: str | None):
    """The ground station's input device, and a note saying where it listens."""
    if url is None:
        return []
    from protocols.ground.pilot_input import MavlinkPilot

    from ._output import note

    device = MavlinkPilot(url)
    note(f"pilot input: MANUAL_CONTROL for system {device.system_id} on {device.url}")
    return [device]


def _live(rate, target, baud, params_file, chart, record, joystick, pilot, current, output,
          tlog=None, failsafe_params=None):
    import sys

    from protocols.client.shutdown import stop_on_signals
    from protocols.ground.operator import TeleopRun

    from ._teleop_live import TerminalKeyboard, run_live

    devices = []
    if joystick:
        from ._joystick import Joystick

        devices.append(Joystick(joystick))
    try:
        devices += _pilot(pilot)
    except BaseException:
        for device in devices:
            device.close()
        raise
    vehicle, session = _open(devices, rate, target, baud, params_file, chart, record, current,
                             tlog, failsafe_params)
    try:
        devices.insert(0, TerminalKeyboard(sys.stdin.fileno()))
    except BaseException:
        vehicle.safe_stop()
        for device in devices:
            device.close()
        raise
    run = TeleopRun(vehicle, session, devices, rate, paced=True)

    # SIGTERM, SIGHUP: the same orderly stop as q (Ctrl-C is a key on the live screen)
    with stop_on_signals(run.request_stop):
        summary = run_live(run)
    if tlog is not None:
        summary["tlog"] = str(tlog)
    _report(summary, output)


def _headless(keys, pilot, duration, realtime, rate, target, baud, params_file, chart, record,
              output, current=None, tlog=None, failsafe_params=None):
    import signal

    from protocols.client.shutdown import stop_on_signals
    from protocols.ground.operator import TeleopRun
    from sim.model.envelope import DEFAULT
    from sim.operator.realtime import KeyScript, parse_key_script

    events = parse_key_script(keys) if keys is not None else []
    length = duration if duration is not None else (events[-1][0] + 5.0 if events else 5.0)
    DEFAULT.check_duration(length, 1.0 / rate, "--duration" if duration is not None
                           else "the key script's length (last key + 5 s)")
    devices = [KeyScript(events)] if keys is not None else []
    devices += _pilot(pilot)
    vehicle, session = _open(devices, rate, target, baud, params_file, chart, record, current,
                             tlog, failsafe_params)
    if not vehicle.lockstep and not realtime:
        from ._output import note

        note(f"{target} keeps its own clock (not the lockstep emulator): the key script "
             "is paced to the wall clock")
    run = TeleopRun(vehicle, session, devices, rate, paced=realtime)

    # SIGINT, SIGTERM, SIGHUP: the same orderly stop as the live screen's
    with stop_on_signals(run.request_stop, (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)):
        summary = run.run(length, record=record)
    if tlog is not None:
        summary["tlog"] = str(tlog)
    _report(summary, output)


def _final_rows(final: dict) -> list[list]:
    """The final state as the table shows it: each name with its unit, angles in degrees
    (the summary's JSON keeps the model's SI names: X, psi in rad, ...)."""
    import math

    from sim.core.states import ANGULAR, STATE_COLUMNS, STATE_NAMES

    column = dict(zip(STATE_NAMES, STATE_COLUMNS, strict=True))
    return [[f"final {column.get(k, k)}", math.degrees(v) if k in ANGULAR else v]
            for k, v in final.items()]


def _report(summary, output):
    if output is OutputFormat.json:
        print_json(summary)
        return
    rows = [[k, v] for k, v in summary.items() if k not in ("final_state", "events")]
    rows += _final_rows(summary["final_state"])
    rows += [["event", e] for e in summary.get("events", [])]
    print_table("Teleop session", ["quantity", "value"], rows, justify_numbers=False)


def _replay(path, target, baud, params_file, chart, output):
    import numpy as np

    from sim.core.errors import InputError
    from sim.core.states import STATE_NAMES
    from sim.operator.realtime import read_log, replay

    run = read_log(path)
    try:
        dt = run.step_s()
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    from protocols.ground.operator import open_session

    vehicle, _ = open_session(target, 1.0 / dt, params_file, chart, baud, dt=dt, assist=False)
    try:
        if not vehicle.lockstep:  # step-for-step comparison needs the model clock in hand
            raise InputError(f"{target} runs on its own clock (it is not the lockstep "
                             "emulator): a replay needs --target sim or `squidctl board emulate`")
        states = replay(run, vehicle)
    finally:
        problem = vehicle.safe_stop()
    error = float(np.max(np.abs(states - run.states)))
    summary = {"log": str(path), "target": target, "steps": len(run.commands), "dt_s": dt,
               "max_abs_state_difference": error,
               "safe_stop": "confirmed" if problem is None else f"NOT CONFIRMED: {problem}",
               "final_state": dict(zip(STATE_NAMES, (float(v) for v in states[-1]), strict=True))}
    if output is OutputFormat.json:
        print_json(summary)
    else:
        print_table(f"Replay of {path}", ["quantity", "value"],
                    [[k, v] for k, v in summary.items() if k != "final_state"]
                    + _final_rows(summary["final_state"]), justify_numbers=False)
