"""``squidctl teleop``: the operator's real-time terminal simulator (thesis §4.4.5)."""

from __future__ import annotations

from pathlib import Path

import typer

from ._output import OutputFormat, print_json, print_table

app = typer.Typer(invoke_without_command=True)


@app.callback(invoke_without_command=True)
def teleop(
    target: str = typer.Option("sim", "--target",
                               help="sim (in-process model) or a board URL: socket://HOST:PORT, "
                                    "/dev/ttyUSB0, COM3, rfc2217://HOST:PORT, loop://."),
    baud: int = typer.Option(115200, "--baud", help="Serial baud rate for a device target."),
    params_file: Path = typer.Option(None, "--params", help="Parameter TOML file."),
    chart: str = typer.Option("ch4", "--chart", help="Fin chart: ch4, ch3 or a chart TOML file."),
    record: Path = typer.Option(None, "--record", help="Write every step's command and state (CSV)."),
    rate: float = typer.Option(100.0, "--rate", help="Physics rate [Hz]."),
    keys: Path = typer.Option(None, "--keys", help="Headless: a key script, lines 'SECONDS KEY'."),
    duration: float = typer.Option(None, "--duration", help="Headless run length [s] (default: last key + 5 s)."),
    realtime: bool = typer.Option(False, "--realtime/--fast", help="Headless: pace to the wall clock."),
    replay_log: Path = typer.Option(None, "--replay", help="Replay a recorded log's commands."),
    joystick: str = typer.Option(None, "--joystick",
                                 help="Linux gamepad, e.g. /dev/input/js0 (left stick surge/turn, "
                                      "right stick depth, A brake, B stop, Start arm)."),
    output: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """Drive Model-4 from the keyboard: live top view, depth, attitude, fins, real-time factor."""
    import math

    from sim.errors import InputError

    if not (math.isfinite(rate) and 1.0 <= rate <= 1000.0):
        raise InputError(f"--rate must be between 1 and 1000 Hz, got {rate:g}")
    if replay_log is not None:
        _replay(replay_log, target, baud, params_file, chart, output)
        return
    if keys is not None:
        _headless(keys, duration, realtime, rate, target, baud, params_file, chart, record, output)
        return
    import sys

    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise InputError("teleop needs a terminal; use --keys FILE to run headless")
    from ._teleop_live import run_live

    summary = run_live(rate, target, baud, params_file, chart, record, joystick)
    _report(summary, output)


class SteppedVehicle:
    """The protocols' vehicle interface seen as ``step(command) -> state`` for the session.

    In-process and against the emulator the model advances in lockstep, one step per call,
    so a run is deterministic and the same on every target.  A real board (or the emulator
    started with ``--no-lockstep``) keeps its own clock: each call sends the command (the
    client streams it and the heartbeat) and returns the latest telemetry state, so the
    session must be paced to the wall clock."""

    def __init__(self, vehicle, params):
        self.vehicle = vehicle
        self.params = params
        self.target = getattr(vehicle, "kind", "board")
        self.lockstep = vehicle.supports_lockstep()
        vehicle.reboot()
        vehicle.arm()

    def step(self, command):
        self.vehicle.set_command(command)
        if self.lockstep:
            return self.vehicle.advance(1)
        return self.vehicle.state

    @property
    def time(self) -> float:
        return self.vehicle.time

    def reset(self) -> None:
        self.vehicle.reboot()
        self.vehicle.arm()

    def link_text(self) -> str:
        if self.target == "sim":
            return "in-process simulator"
        stats = self.vehicle.link_stats()
        rtt = f"{stats.rtt_median_s * 1e3:.2f} ms" if stats.rtt_median_s else "—"
        try:
            failsafe = self.vehicle.status(timeout=0.05).failsafe.name
        except Exception:  # noqa: BLE001 - a status that is late is shown as such, not raised
            failsafe = "no status"
        return f"rtt {rtt}, loss {stats.loss_fraction:.1%}, failsafe {failsafe}"

    def safe_stop(self) -> None:
        """Flat fins and disarmed, whatever state the session ended in."""
        try:
            self.vehicle.all_stop()
            self.vehicle.disarm()
        finally:
            self.vehicle.close()


def _vehicle(rate, target, baud, params_file, chart, dt=None):
    from protocols.vehicle import connect
    from sim.params import resolve_params

    params = resolve_params(params_file)
    dt = 1.0 / rate if dt is None else dt
    return SteppedVehicle(connect(target, baud=baud, params=params, chart=chart, dt=dt), params)


def _controls(vehicle):
    from sim.controls import ControlSettings, OperatorControls

    p = vehicle.params
    settings = ControlSettings(servo_range_deg=p.servo_range_deg, caudal_range_deg=p.caudal_range_deg)
    return OperatorControls(settings, bg_m=p.bg_m)


def _headless(keys, duration, realtime, rate, target, baud, params_file, chart, record, output):
    import time

    from sim.realtime import OperatorSession, Pacer, Recorder, parse_key_script, run_scripted

    events = parse_key_script(keys)
    length = duration if duration is not None else (events[-1][0] + 5.0 if events else 5.0)
    vehicle = _vehicle(rate, target, baud, params_file, chart)
    try:
        if not vehicle.lockstep and not realtime:
            from ._output import note

            note(f"{target} keeps its own clock (not the lockstep emulator): the key script "
                 "is paced to the wall clock")
            realtime = True
        if realtime:
            from ._teleop_live import warm_up

            warm_up(vehicle)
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
    finally:
        vehicle.safe_stop()
    _report(summary, output)


def _summary(session, wall_s, pacer, record):
    import math

    state = session.state
    out = {
        "target": session.vehicle.target,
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


def _replay(path, target, baud, params_file, chart, output):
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
    vehicle = _vehicle(1.0 / dt, target, baud, params_file, chart, dt=dt)
    try:
        if not vehicle.lockstep:  # step-for-step comparison needs the model clock in hand
            raise InputError(f"{target} runs on its own clock (it is not the lockstep "
                             "emulator): a replay needs --target sim or `squidctl board emulate`")
        states = replay(run, vehicle)
    finally:
        vehicle.safe_stop()
    error = float(np.max(np.abs(states - run.states)))
    summary = {"log": str(path), "target": target, "steps": len(run.commands), "dt_s": dt,
               "max_abs_state_difference": error,
               "final_state": dict(zip(("X", "Y", "Z", "phi", "theta", "psi", "u", "v", "w", "p",
                                        "q", "r"), (float(v) for v in states[-1]), strict=True))}
    if output is OutputFormat.json:
        print_json(summary)
    else:
        print_table(f"Replay of {path}", ["quantity", "value"],
                    [[k, v] for k, v in summary.items() if k != "final_state"],
                    justify_numbers=False)
