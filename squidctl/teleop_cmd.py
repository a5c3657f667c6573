"""``squidctl teleop``: the operator's real-time terminal simulator (thesis §4.4.5)."""

from __future__ import annotations

from pathlib import Path

import typer

from ._output import OutputFormat, print_json, print_table

app = typer.Typer(invoke_without_command=True)


@app.callback(invoke_without_command=True)
def teleop(
    target: str = typer.Option("sim", "--target", help="Vehicle: sim (in-process model)."),
    params_file: Path = typer.Option(None, "--params", help="Parameter TOML file."),
    chart: str = typer.Option("ch4", "--chart", help="Fin chart: ch4, ch3 or a chart TOML file."),
    record: Path = typer.Option(None, "--record", help="Write every step's command and state (CSV)."),
    rate: float = typer.Option(100.0, "--rate", help="Physics rate [Hz]."),
    keys: Path = typer.Option(None, "--keys", help="Headless: a key script, lines 'SECONDS KEY'."),
    duration: float = typer.Option(None, "--duration", help="Headless run length [s] (default: last key + 5 s)."),
    realtime: bool = typer.Option(False, "--realtime/--fast", help="Headless: pace to the wall clock."),
    replay_log: Path = typer.Option(None, "--replay", help="Replay a recorded log's commands."),
    output: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """Drive Model-4 from the keyboard: live top view, depth, attitude, fins, real-time factor."""
    import math

    from sim.errors import InputError

    if target != "sim":
        raise InputError(f"teleop target {target!r}: only 'sim' is available until the board "
                         "client lands (protocol issue)")
    if not (math.isfinite(rate) and 1.0 <= rate <= 1000.0):
        raise InputError(f"--rate must be between 1 and 1000 Hz, got {rate:g}")
    if replay_log is not None:
        _replay(replay_log, params_file, chart, output)
        return
    if keys is not None:
        _headless(keys, duration, realtime, rate, params_file, chart, record, output)
        return
    import sys

    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise InputError("teleop needs a terminal; use --keys FILE to run headless")
    from ._teleop_live import run_live

    summary = run_live(rate, params_file, chart, record)
    _report(summary, output)


def _vehicle(rate, params_file, chart, dt=None):
    from sim.params import resolve_params
    from sim.sixdof import Simulator

    return Simulator(resolve_params(params_file), chart, dt=1.0 / rate if dt is None else dt)


def _controls(vehicle):
    from sim.controls import ControlSettings, OperatorControls

    p = vehicle.params
    settings = ControlSettings(servo_range_deg=p.servo_range_deg, caudal_range_deg=p.caudal_range_deg)
    return OperatorControls(settings, bg_m=p.bg_m)


def _headless(keys, duration, realtime, rate, params_file, chart, record, output):
    import time

    from sim.realtime import OperatorSession, Pacer, Recorder, parse_key_script, run_scripted

    events = parse_key_script(keys)
    length = duration if duration is not None else (events[-1][0] + 5.0 if events else 5.0)
    vehicle = _vehicle(rate, params_file, chart)
    if realtime:
        from ._teleop_live import _warm_up

        _warm_up(vehicle)
    recorder = Recorder(record) if record else None
    session = OperatorSession(vehicle, _controls(vehicle), recorder)
    pacer = Pacer(rate) if realtime else None
    started = time.perf_counter()
    try:
        run_scripted(session, events, length, pacer)
    finally:
        if recorder is not None:
            recorder.close()
    wall = time.perf_counter() - started
    summary = _summary(session, wall, pacer, record)
    _report(summary, output)


def _summary(session, wall_s, pacer, record):
    import math

    state = session.state
    out = {
        "target": "sim",
        "sim_time_s": session.vehicle.time,
        "wall_time_s": wall_s,
        "final_state": dict(zip(("X", "Y", "Z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r"),
                                (float(v) for v in state), strict=True)),
        "final_heading_deg": math.degrees(float(state[5])),
        "armed": session.controls.armed,
        "log": str(record) if record else None,
    }
    if pacer is not None:
        out.update(realtime_factor=pacer.realtime_factor(),
                   lateness_p50_ms=1e3 * pacer.lateness_percentile(50),
                   lateness_p99_ms=1e3 * pacer.lateness_percentile(99),
                   dropped_steps=pacer.dropped)
    return out


def _report(summary, output):
    if output is OutputFormat.json:
        print_json(summary)
        return
    rows = [[k, v] for k, v in summary.items() if k != "final_state"]
    rows += [[f"final {k}", v] for k, v in summary["final_state"].items()]
    print_table("Teleop session", ["quantity", "value"], rows, justify_numbers=False)


def _replay(path, params_file, chart, output):
    import numpy as np

    from sim.errors import InputError
    from sim.realtime import read_log, replay

    run = read_log(path)
    # Row k is the state after step k + 1, at time (k + 1)·dt, so the first row holds dt
    # exactly as the recording simulator had it (differences of later times would not).
    dt = float(run.time_s[0])
    expected = dt * np.arange(1, len(run.time_s) + 1)
    if not dt > 0 or np.max(np.abs(run.time_s - expected)) > 1e-9 * max(expected[-1], 1.0):
        raise InputError(f"{path}: the log's time step is not constant from t = 0")
    vehicle = _vehicle(1.0 / dt, params_file, chart, dt=dt)
    states = replay(run, vehicle)
    error = float(np.max(np.abs(states - run.states)))
    summary = {"log": str(path), "steps": len(run.commands), "dt_s": dt,
               "max_abs_state_difference": error,
               "final_state": dict(zip(("X", "Y", "Z", "phi", "theta", "psi", "u", "v", "w", "p",
                                        "q", "r"), (float(v) for v in states[-1]), strict=True))}
    if output is OutputFormat.json:
        print_json(summary)
    else:
        print_table(f"Replay of {path}", ["quantity", "value"],
                    [[k, v] for k, v in summary.items() if k != "final_state"],
                    justify_numbers=False)
