"""``squidctl teleop``: the operator's real-time terminal simulator (thesis §4.4.5).

Every mode starts disarmed: ``m`` (or the gamepad's Start) arms.  The session, its vehicle and
its loop are libraries (``sim.realtime``, ``protocols.operator``); this module parses, wires
them together and renders the summary."""

from __future__ import annotations

from pathlib import Path

import typer

from ._options import baud_option, chart_option, format_option, params_option, target_option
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
                                   help="Headless run length [s] (default: last key + 5 s)."),
    realtime: bool = typer.Option(False, "--realtime/--fast", help="Headless: pace to the wall clock."),
    replay_log: Path = typer.Option(None, "--replay", help="Replay a recorded log's commands."),
    joystick: str = typer.Option(None, "--joystick",
                                 help="Linux gamepad, e.g. /dev/input/js0 (left stick surge/turn, "
                                      "right stick depth, A brake, B stop, Start arm)."),
    current: str = typer.Option(None, "--current", metavar="VX,VY[,VZ]",
                                help="A constant ocean current [m/s], earth frame (--target "
                                     "sim only)."),
    output: OutputFormat = format_option(),
) -> None:
    """Drive Model-4 from the keyboard (starts disarmed: m arms): live top view, depth,
    attitude, fins, link state, real-time factor."""
    import math

    from sim.errors import InputError

    if not (math.isfinite(rate) and 1.0 <= rate <= 1000.0):
        raise InputError(f"--rate must be between 1 and 1000 Hz, got {rate:g}")
    if replay_log is not None:
        for flag, given in (("--record", record), ("--keys", keys), ("--joystick", joystick),
                            ("--duration", duration)):
            if given is not None:
                raise InputError(f"--replay takes no {flag}: a replay runs the logged commands")
        if current is not None:
            raise InputError("--replay takes no --current: a replay runs the logged commands")
        _replay(replay_log, target, baud, params_file, chart, output)
        return
    if keys is not None:
        if joystick is not None:
            raise InputError("--joystick drives a live session; a --keys script runs headless")
        _headless(keys, duration, realtime, rate, target, baud, params_file, chart, record,
                  output, current)
        return
    if duration is not None:
        raise InputError("--duration is for a headless --keys run")
    import sys

    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise InputError("teleop needs a terminal; use --keys FILE to run headless")
    from ._teleop_live import run_live

    _report(run_live(rate, target, baud, params_file, chart, record, joystick, current), output)


def open_session(rate, target, baud, params_file, chart, record=None, dt=None, current=None,
                 assist: bool = True):
    """(vehicle, session) for ``target``: the operator's controls from the vehicle's command
    envelope, disarmed; the autopilot (h/j/k, SPACE's auto-brake) on the vehicle's model and
    the parameter file's [control] gains; a recorder if asked."""
    from protocols.operator import open_stepped
    from sim.controls import ControlSettings, OperatorControls
    from sim.envelope import envelope_for
    from sim.params import load_control_gains, resolve_params
    from sim.realtime import OperatorSession, Recorder

    params = resolve_params(params_file)
    vehicle = open_stepped(target, rate, params, chart, baud, dt=dt,
                           current=None if current is None else _current(current))
    try:
        controls = OperatorControls(ControlSettings.for_envelope(envelope_for(params)),
                                    bg_m=params.bg_m)
        autopilot = None
        if assist:
            from sim.control import Autopilot

            # warmed before the clock starts: its first engage compiles (~1.8 s)
            autopilot = Autopilot(params, chart, load_control_gains(params_file)).warm_up()
        recorder = Recorder(record) if record else None
    except BaseException:
        vehicle.safe_stop()
        raise
    return vehicle, OperatorSession(vehicle, controls, recorder, autopilot)


def _current(text: str):
    from sim.current import parse_current

    return parse_current(text)


def _headless(keys, duration, realtime, rate, target, baud, params_file, chart, record, output,
              current=None):
    import signal
    import time

    from sim.envelope import DEFAULT
    from sim.realtime import Pacer, parse_key_script, run_scripted, session_summary

    events = parse_key_script(keys)
    length = duration if duration is not None else (events[-1][0] + 5.0 if events else 5.0)
    DEFAULT.check_duration(length, 1.0 / rate, "--duration" if duration is not None
                           else "the key script's length (last key + 5 s)")
    vehicle, session = open_session(rate, target, baud, params_file, chart, record,
                                    current=current)
    stopped_by: list[str] = []

    def on_signal(signum, frame):  # the same orderly stop as the live screen's
        stopped_by.append(signal.Signals(signum).name)
        session.controls.quit = True

    previous = {s: signal.signal(s, on_signal)
                for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    pacer = None
    finished = False
    started = time.perf_counter()
    try:
        if not vehicle.lockstep and not realtime:
            from ._output import note

            note(f"{target} keeps its own clock (not the lockstep emulator): the key script "
                 "is paced to the wall clock")
            realtime = True
        if realtime:
            from ._teleop_live import warm_up

            warm_up(vehicle)
        pacer = Pacer(rate) if realtime else None
        run_scripted(session, events, length, pacer)
        if stopped_by:  # cut short: one last step disarmed, flat fins, recorded as such
            session.controls.armed = False
            session.step()
        finished = True
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if session.recorder is not None:  # a session that failed leaves LOG.partial only
            session.recorder.close() if finished else session.recorder.abort()
        problem = vehicle.safe_stop()
    summary = session_summary(session, time.perf_counter() - started, pacer, record,
                              stopped_by[0] if stopped_by else None, problem)
    _report(summary, output)


def _report(summary, output):
    if output is OutputFormat.json:
        print_json(summary)
        return
    rows = [[k, v] for k, v in summary.items() if k not in ("final_state", "events")]
    rows += [[f"final {k}", v] for k, v in summary["final_state"].items()]
    rows += [["event", e] for e in summary.get("events", [])]
    print_table("Teleop session", ["quantity", "value"], rows, justify_numbers=False)


def _replay(path, target, baud, params_file, chart, output):
    import numpy as np

    from sim.errors import InputError
    from sim.realtime import read_log, replay
    from sim.states import STATE_NAMES

    run = read_log(path)
    try:
        dt = run.step_s()
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    vehicle, _ = open_session(1.0 / dt, target, baud, params_file, chart, dt=dt, assist=False)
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
                    [[k, v] for k, v in summary.items() if k != "final_state"],
                    justify_numbers=False)
