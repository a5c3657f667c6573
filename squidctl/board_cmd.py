"""``squidctl board``: Model-4's servo board -- the emulator and the commands for a person at
the tank (ping, status, arm, disarm, stop, wave).  The protocol is docs/protocol.md.

Only typer, squidctl._output and the servo driver registry (strings, for ``--servos``'s
help) are imported here; pymavlink, numpy and the model are imported inside the commands so
that ``squidctl --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

import typer

from protocols.board.servos.registry import spec_help

from ._options import (
    baud_option,
    chart_option,
    format_option,
    key_option,
    params_option,
    target_option,
)
from ._output import OutputFormat, fmt, note, print_json, print_table

app = typer.Typer(no_args_is_help=True)

TARGET_HELP = ("Board URL: /dev/ttyUSB0, COM3, socket://HOST:PORT (XPort), rfc2217://HOST:PORT, "
               "or loop:// (an in-process board emulator, to try without a board).")


def _signing(key: Path | None, accept_unsigned: bool = False):
    if key is None:
        return None
    from protocols.wire.codec import Signing, load_key

    return Signing(load_key(key), accept_unsigned=accept_unsigned)


def _connect(target: str, baud: int, key: Path | None):
    from protocols.client.vehicle import connect

    _refuse_sim(target)
    return connect(target, baud=baud, signing=_signing(key))


def _refuse_sim(target: str) -> None:
    """`sim` is the in-process model: no board, no wire, so a board command on it would only
    pretend (a ping of nothing); loop:// is the in-process board emulator."""
    from sim.core.errors import InputError

    if target == "sim":
        raise InputError("--target sim is the in-process model, not a board: board commands "
                         "talk to a board's wire; use loop:// for an in-process board emulator")


def _status_dict(status) -> dict:
    a = status.applied
    return {
        "armed": status.armed, "failsafe": status.failsafe.name.lower(),
        "fins_flat": status.fins_flat,
        "applied_wave": {"right": {"freq_hz": a.right_freq_hz, "amplitude_deg": a.right_amplitude_deg,
                                   "center_deg": a.right_center_deg, "wave_number": a.right_wave_number},
                         "left": {"freq_hz": a.left_freq_hz, "amplitude_deg": a.left_amplitude_deg,
                                  "center_deg": a.left_center_deg, "wave_number": a.left_wave_number}},
        "caudal_deg": status.caudal_deg, "supply_voltage_v": status.supply_voltage_v,
        "faults": [f.name.lower() for f in type(status.faults) if f in status.faults],
        "last_command_age_ms": status.last_command_age_ms,
        "commands_received": status.commands_received,
        "commands_rejected": status.commands_rejected,
        "max_ray_angle_deg": status.max_ray_angle_deg, "board_time_ms": status.time_boot_ms,
    }


def _inputs_dict(health, driver_healthy, calibrated) -> dict:
    """The failsafe inputs as the board sent them (None: it did not say)."""
    return {"battery": None if health.voltage_v is None else {
                "voltage_v": health.voltage_v, "current_a": health.current_a,
                "consumed_mah": health.consumed_mah, "remaining_pct": health.remaining_pct},
            "leak": health.leak,
            "enclosure": {"pressure_hpa": None if health.enclosure_pressure_pa is None
                          else health.enclosure_pressure_pa / 100.0,
                          "temperature_c": health.enclosure_temperature_c},
            "servo_driver_healthy": driver_healthy, "calibration_loaded": calibrated}


def _said(value, yes: str, no: str) -> str:
    return "not reported" if value is None else yes if value else no


def _input_rows(data: dict) -> list:
    b, e = data["battery"], data["enclosure"]
    return [
        ["battery [V / A / % left]", "not reported" if b is None else
         f"{fmt(b['voltage_v'], 4)} / {fmt(b['current_a'], 3)} / {fmt(b['remaining_pct'])}"],
        ["leak", _said(data["leak"], "WATER DETECTED", "dry")],
        ["enclosure [hPa / °C]", f"{fmt(e['pressure_hpa'], 6)} / {fmt(e['temperature_c'], 4)}"
         if e["pressure_hpa"] is not None or e["temperature_c"] is not None else "not reported"],
        ["servo driver", _said(data["servo_driver_healthy"], "healthy", "UNHEALTHY")],
        ["servo calibration", _said(data["calibration_loaded"], "loaded", "NOT LOADED")]]


def _print_status(target: str, status, output: OutputFormat, extra: dict | None = None,
                  inputs: dict | None = None) -> None:
    data = {"target": target, **_status_dict(status), **(inputs or {}), **(extra or {})}
    if output is OutputFormat.json:
        print_json(data)
        return
    a = data["applied_wave"]
    rows = [["armed", data["armed"]], ["failsafe", data["failsafe"]], ["fins flat", data["fins_flat"]],
            ["right fin N [Hz] / θmax / θc [deg]",
             f"{fmt(a['right']['freq_hz'])} / {fmt(a['right']['amplitude_deg'])} / {fmt(a['right']['center_deg'])}"],
            ["left fin N [Hz] / θmax / θc [deg]",
             f"{fmt(a['left']['freq_hz'])} / {fmt(a['left']['amplitude_deg'])} / {fmt(a['left']['center_deg'])}"],
            ["caudal [deg]", data["caudal_deg"]], ["supply [V]", data["supply_voltage_v"]],
            ["faults", ", ".join(data["faults"]) or "none"],
            ["last command age [ms]", data["last_command_age_ms"]],
            ["commands received / rejected", f"{data['commands_received']} / {data['commands_rejected']}"],
            ["largest ray angle [deg]", data["max_ray_angle_deg"]]]
    if inputs is not None:
        rows += _input_rows(data)
    for k, v in (extra or {}).items():
        rows.append([k, v])
    print_table(f"Board {target}", ["field", "value"], rows, justify_numbers=False)


_TARGET = target_option(..., targets=TARGET_HELP.rstrip("."), short=True)
_BAUD = baud_option()
_KEY = key_option()
_FORMAT = format_option()


@app.command()
def emulate(
    listen: str = typer.Option(None, "--listen", help="Serve TCP: socket://HOST:PORT (PORT 0: any free port)."),
    pty: bool = typer.Option(False, "--pty", help="Serve on a pseudo-terminal; prints its /dev/pts path."),
    physics: bool = typer.Option(True, "--physics/--no-physics", help="Run the 6-DOF model."),
    duration: float = typer.Option(0.0, "--duration", help="Stop after this many seconds (0: until Ctrl-C)."),
    key: Path = _KEY,
    params_file: Path = params_option(),
    chart: str = chart_option(),
    dt: float = typer.Option(0.01, "--dt", help="Model step [s]."),
    events: bool = typer.Option(False, "--events", help="Log arm/failsafe/fins-flat events as JSON lines on stderr."),
    lockstep: bool = typer.Option(True, "--lockstep/--no-lockstep", help="--no-lockstep: behave as the real board (own real-time clock only, no SQUID_SIM_STEP), to test a client's hardware path."),
    sensors: str = typer.Option(None, "--sensors", metavar="sim[:FILE.toml]", help="A board that measures like the real one: its own clock, and only what its sensors measure goes out (MS5837 pressure, BNO055 attitude; a DVL and a position fix where FILE enables them; faults at given times). Defaults: protocols/board/sensors/simulated.toml."),
    truth: Path = typer.Option(None, "--truth", metavar="FILE.csv", help="With --sensors: log the model's true state here (for scoring; the controller never sees it)."),
    current: str = typer.Option(None, "--current", metavar="VX,VY[,VZ]", help="A constant water current [m/s] in the model's earth frame (x: the initial heading, y: to port)."),
) -> None:
    """Run a board emulator: the protocol, wave generator, servo limits, failsafes, the 6-DOF model."""
    import math
    import sys

    from sim.core.errors import InputError

    if not (math.isfinite(duration) and duration >= 0):
        raise InputError(f"--duration must be a finite number of seconds >= 0, got {duration:g}")
    if (listen is None) == (not pty):
        raise InputError("give exactly one of --listen socket://HOST:PORT or --pty")
    import json

    from protocols.board.emulator import BoardEmulator
    from protocols.links.board_server import listen as listen_on
    from protocols.links.transport import PtyLink
    from sim.model.params import resolve_params

    def _log(name, **info):  # time.monotonic() is system-wide: another process can compare
        sys.stderr.write(json.dumps({"event": name, **info}) + "\n")
        sys.stderr.flush()

    from sim.model.envelope import envelope_for

    params = resolve_params(params_file)
    envelope_for(params).check_dt(dt, "--dt")
    simulated = None
    if sensors is not None:
        from protocols.board.sensors.simulated import SimulatedSensors, parse_sensors_option

        config = parse_sensors_option(sensors)
        if config is None:
            raise InputError(f"--sensors {sensors!r}: the emulator's sensors are sim or "
                             "sim:FILE.toml (real sensors: `squidctl board serve --sensors`)")
        if not physics:
            raise InputError("--sensors measure the model: drop --no-physics")
        simulated = SimulatedSensors(config)
    elif truth is not None:
        raise InputError("--truth needs --sensors sim (without it the emulator sends the true "
                         "state itself)")
    water = None
    if current is not None:
        from sim.model.current import parse_current

        water = parse_current(current)
    link = PtyLink() if pty else listen_on(listen)
    truth_log = None
    if truth is not None:
        from protocols.board.sensors.simulated import TruthLog

        truth_log = TruthLog(truth)
    emulator = BoardEmulator(link, params=params, chart=chart, dt=dt,
                             physics=physics, signing=_signing(key, accept_unsigned=False),
                             on_event=_log if events else None, lockstep=lockstep,
                             sensors=simulated, truth=truth_log, current=water)

    from protocols.client.shutdown import ending_signals, stop_on_signals

    # SIGHUP, SIGTERM, SIGINT...: leave the loop, close the link
    with stop_on_signals(lambda _signame: emulator.stop(), ending_signals()):
        # ready means ready: compile the model's kernels (seconds with an empty numba cache)
        # and every telemetry path before saying where to connect
        emulator.warm_up()
        # the one line a script waits for: where to connect
        sys.stdout.write((link.slave_path if pty else link.url) + "\n")
        sys.stdout.flush()
        try:
            emulator.serve(duration_s=duration or None)
        finally:
            link.close()
            if truth_log is not None:
                truth_log.close()


@app.command()
def ping(target: str = _TARGET, count: int = typer.Option(10, "--count", "-c", help="Probes."),
         baud: int = _BAUD, key: Path = _KEY, output: OutputFormat = _FORMAT) -> None:
    """Round-trip time to the board (TIMESYNC probes) and link loss."""
    import statistics

    from sim.core.errors import InputError

    if count < 1:
        raise InputError("--count must be >= 1")
    with _connect(target, baud, key) as v:
        rtts = v.ping(count)
        stats = v.link_stats()
    data = {"target": target, "count": count, "rtt_median_ms": statistics.median(rtts) * 1e3,
            "rtt_min_ms": min(rtts) * 1e3, "rtt_max_ms": max(rtts) * 1e3,
            "frames_received": stats.frames_received, "frames_lost": stats.frames_lost,
            "loss_fraction": stats.loss_fraction}
    if output is OutputFormat.json:
        print_json(data)
        return
    print_table(f"Ping {target}", ["probes", "median [ms]", "min [ms]", "max [ms]", "frames", "lost"],
                [[count, data["rtt_median_ms"], data["rtt_min_ms"], data["rtt_max_ms"],
                  stats.frames_received, stats.frames_lost]])


@app.command()
def status(target: str = _TARGET, baud: int = _BAUD, key: Path = _KEY,
           output: OutputFormat = _FORMAT) -> None:
    """The board's status: armed, failsafe, applied wave, supply, faults, command age, and
    its failsafe inputs: battery, leak, enclosure, servo driver health and calibration (as
    the board sends them; about 1 s to hear each once)."""
    with _connect(target, baud, key) as v:
        inputs = _inputs_dict(*v.failsafe_inputs())
        _print_status(target, v.status(), output, inputs=inputs)


@app.command()
def arm(target: str = _TARGET, baud: int = _BAUD, key: Path = _KEY,
        output: OutputFormat = _FORMAT) -> None:
    """Arm the board (it fails safe, disarmed, under 0.5 s after this controller exits, by design)."""
    with _connect(target, baud, key) as v:
        v.arm()
        # armed -- or already timed out: no command is streamed here, and a timeout failsafe
        # disarms (a slow status could come after it)
        st = v.wait_status(lambda s: s.armed or s.failsafe.name.endswith("_TIMEOUT"), 2.0)
        _print_status(target, st, output)
    if output is OutputFormat.table:
        note("armed; without a controller sending heartbeats the board fails safe (disarmed) "
             "within 0.3 s "
             "(use `squidctl board wave`, which arms and streams)")


@app.command()
def disarm(target: str = _TARGET, baud: int = _BAUD, key: Path = _KEY,
           output: OutputFormat = _FORMAT) -> None:
    """Disarm the board: fins flat."""
    with _connect(target, baud, key) as v:
        v.disarm()
        _print_status(target, v.wait_status(lambda s: not s.armed, 2.0), output)


@app.command("stop")
def all_stop(target: str = _TARGET, baud: int = _BAUD, key: Path = _KEY,
             output: OutputFormat = _FORMAT) -> None:
    """All stop: fins flat now; the board stays stopped until re-armed."""
    with _connect(target, baud, key) as v:
        v.all_stop()
        _print_status(target, v.wait_status(lambda s: s.failsafe.name == "ALL_STOP", 2.0), output)


@app.command()
def wave(
    target: str = _TARGET,
    freq: float = typer.Option(1.0, "--freq", help="Wave frequency N of both fins [Hz] (sign = direction)."),
    right_freq: float = typer.Option(None, "--right-freq", help="Right fin N [Hz] (default --freq)."),
    left_freq: float = typer.Option(None, "--left-freq", help="Left fin N [Hz] (default --freq)."),
    amplitude: float = typer.Option(45.0, "--amplitude", help="Ray amplitude θmax [deg]."),
    center: float = typer.Option(0.0, "--center", help="Centre of oscillation θc [deg]."),
    caudal: float = typer.Option(0.0, "--caudal", help="Caudal fin angle [deg]."),
    duration: float = typer.Option(3.0, "--duration", help="How long to drive the fins [s]."),
    baud: int = _BAUD, key: Path = _KEY, output: OutputFormat = _FORMAT,
) -> None:
    """Arm, drive both fins with a travelling wave for --duration seconds, then disarm."""
    import time

    from protocols.client.vehicle import Clock
    from sim.core.commands import FinCommand
    from sim.core.errors import InputError
    from sim.model.envelope import envelope_for
    from sim.model.params import load_preset

    if not 0 < duration <= 3600:
        raise InputError("--duration must be in (0, 3600] s")
    params = load_preset()
    cmd = envelope_for(params).check_command(FinCommand.differential(
        freq if right_freq is None else right_freq, freq if left_freq is None else left_freq,
        amplitude, center, caudal_deg=caudal))
    with _connect(target, baud, key) as v:
        v.arm()
        v.set_command(cmd)
        if v.clock() is Clock.STEPPED:  # the in-process model: step it for the duration
            v.advance(int(round(duration / v.dt)))
            st = v.status()
        else:
            v.release_clock()
            time.sleep(duration)
            st = v.status()
        state = v.state
        v.disarm()
    import math

    from sim.core.states import IR, IU

    extra = {"duration_s": duration, "u_m_s": float(state[IU]),
             "r_deg_s": math.degrees(float(state[IR]))}  # degrees at the edges
    _print_status(target, st, output, extra)


_SERVOS_HELP = spec_help()  # every registered driver (protocols/board/servos/registry.py)


@app.command()
def serve(
    listen: str = typer.Option(..., "--listen", help="socket://HOST:PORT (TCP, one controller at a time) or a serial device (/dev/ttyAMA0)."),
    servos: str = typer.Option(..., "--servos", help=_SERVOS_HELP),
    baud: int = baud_option("Baud rate when --listen is a serial device."),
    calibration: Path = typer.Option(None, "--calibration", help="Servo calibration (TOML; default: channels 0-37, 1500 µs, 10 µs/deg)."),
    sensors: str = typer.Option(None, "--sensors", help="Sensors, e.g. depth=ms5837:1,imu=bno055:1,battery=ina219:1,leak=gpio:17 (I²C bus numbers, a GPIO; leak=gpio:PIN:low for an active-low detector); sim[:FILE.toml]: the simulated sensors on a 6-DOF model swimming with what the board drives (a dry run)."),
    key: Path = _KEY,
    rate: float = typer.Option(50.0, "--rate", help="Servo update rate [Hz]."),
    params_file: Path = params_option("Parameter TOML file: servo range and rate, the command "
                                      "envelope (default: the model4 preset)."),
    duration: float = typer.Option(0.0, "--duration", help="Stop after this many seconds (0: until SIGTERM/Ctrl-C)."),
    events: bool = typer.Option(False, "--events", help="Log arm/failsafe/fins-flat events as JSON lines on stderr."),
    state_dir: Path = typer.Option(None, "--state-dir", help="With --key: where the replay guard survives a restart (default $STATE_DIRECTORY, systemd's StateDirectory=, else ~/.local/state/squidctl)."),
    claim_timeout: float = typer.Option(2.0, "--claim-timeout", help="TCP: a connection that sent no valid (with --key: signed) frame within this is closed [s]."),
    idle_timeout: float = typer.Option(1.5, "--idle-timeout", help="TCP: the served controller loses the slot after this long without a valid frame [s]."),
    output: OutputFormat = _FORMAT,
) -> None:
    """Run the board on real servos: the board core + a servo driver (+ sensors) on the wall
    clock.  Prints the URL it answers on once the servos are at neutral and it answers;
    under systemd (Type=notify) it then sends READY=1.  On exit: the servos to neutral, and
    the servo loop's measured rate, jitter and latency."""
    import json
    import math
    import sys

    from protocols.board.runtime import BoardRuntime
    from sim.core.errors import InputError
    from sim.model.params import resolve_params

    if not (math.isfinite(duration) and duration >= 0):
        raise InputError(f"--duration must be a finite number of seconds >= 0, got {duration:g}")
    driver = _servo_driver(servos, calibration)
    sensor_set = None
    telemetry_hz = 10.0
    if sensors:
        from protocols.board.sensors import open_sensors
        from protocols.board.sensors.simulated import PhysicsSensorSet, parse_sensors_option

        simulated = parse_sensors_option(sensors)
        if simulated is not None:
            sensor_set = PhysicsSensorSet(simulated, params=resolve_params(params_file))
            telemetry_hz = 50.0  # the IMU's 100 Hz frames go out every 20 ms, not in 10 Hz bursts
        else:
            sensor_set = open_sensors(sensors)
    if listen.lower().startswith("socket://"):
        from protocols.links.board_server import listen as listen_on

        link = listen_on(listen, claim_timeout_s=claim_timeout, idle_timeout_s=idle_timeout)
    else:
        from protocols.links.transport import SerialLink, classify

        if classify(listen) != "serial":
            raise InputError(f"--listen takes socket://HOST:PORT or a serial device, got {listen!r}")
        link = SerialLink(listen, baud, reconnect=False)

    def _log(name, **info):
        sys.stderr.write(json.dumps({"event": name, **info}) + "\n")
        sys.stderr.flush()

    signing = None
    if key is not None:  # the replay guard on disk: a restart does not reopen old recordings
        from protocols.wire.codec import ReplayFloor, Signing, default_state_dir, load_key

        secret = load_key(key)
        signing = Signing(secret, state=ReplayFloor.for_key(state_dir or default_state_dir(), secret))
    runtime = BoardRuntime(link, driver, rate_hz=rate, params=resolve_params(params_file),
                           signing=signing, sensors=sensor_set, on_event=_log if events else None,
                           telemetry_hz=telemetry_hz)
    if hasattr(sensor_set, "attach"):
        sensor_set.attach(runtime.core)
    from protocols.client.shutdown import ending_signals, stop_on_signals

    # SIGHUP, SIGTERM, SIGINT...: neutral, then exit -- held through the summary as well, so
    # a second signal cuts neither the last neutral write nor the report short
    with stop_on_signals(lambda _signame: runtime.request_stop(), ending_signals()):
        _serve_until_stopped(runtime, link, duration)
        _report_served(runtime, link, driver, servos, rate, signing, output)


def _serve_until_stopped(runtime, link, duration: float) -> None:
    """Start the board (servos at neutral), say where it answers, serve; neutral on the way out."""
    import os
    import sys

    try:
        runtime.start()  # driver open, servos at neutral, both loops running: it answers
        sys.stdout.write(link.url + "\n")
        sys.stdout.flush()
        if os.environ.get("NOTIFY_SOCKET"):
            _sd_notify("READY=1\nSTATUS=answering on " + link.url)
        runtime.serve(duration_s=duration or None)
    finally:
        runtime.stop()
        link.close()


def _report_served(runtime, link, driver, servos, rate, signing, output) -> None:
    summary = {"listen": link.url, "servos": servos, "rate_hz_set": rate,
               "bytes_per_update": driver.bytes_per_update,
               "failsafe_timeout_ms": round(runtime.core.failsafe_timeout_s * 1e3, 1),
               **({"replay_state": str(signing.state.path)} if signing is not None else {}),
               **runtime.stats.summary(),
               "errors": runtime.errors[:10]}
    if output is OutputFormat.json:
        print_json(summary)
    else:
        print_table(f"board serve {servos}", ["figure", "value"],
                    [[k, v] for k, v in summary.items() if k != "errors"], justify_numbers=False)
        for err in runtime.errors[:10]:
            note(f"error: {err}")


def _sd_notify(state: str) -> None:
    """Tell systemd (Type=notify) through the ``sdnotify`` package (extra ``systemd``)."""
    try:
        import sdnotify
    except ImportError:
        note("NOTIFY_SOCKET is set but sdnotify is not installed (pip install 'squidctl[systemd]')")
        return
    sdnotify.SystemdNotifier().notify(state)


@app.command()
def conformance(target: str = _TARGET, baud: int = _BAUD, key: Path = _KEY,
                output: OutputFormat = _FORMAT) -> None:
    """Run the protocol contract against whatever board answers at --target: identity,
    every message and its reply, limits rejected whole, resync, counting, the failsafe (fins
    flat ≤ 0.5 s, from the board's own status), signing (with --key), busy/takeover.  It moves
    the fins.  A pass/fail table with the measured figures; exit 1 on any failure."""
    from protocols.client.conformance import run
    from protocols.wire.codec import load_key

    _refuse_sim(target)
    checks = run(target, None if key is None else load_key(key), baud)
    failed = [c for c in checks if c.passed is False]
    if output is OutputFormat.json:
        print_json({"target": target, "passed": not failed,
                    "checks": [c.to_dict() for c in checks]})
    else:
        print_table(f"Conformance of {target}", ["check", "result", "measured", "detail"],
                    [[c.name, c.result, c.figure, c.detail] for c in checks],
                    caption=f"{len(checks) - len(failed)} of {len(checks)} pass or skip"
                            + (f"; FAILED: {', '.join(c.name for c in failed)}" if failed else ""),
                    justify_numbers=False)
    if failed:
        raise typer.Exit(1)


def _servo_driver(servos: str, calibration: Path | None):
    """The (unopened) driver ``--servos`` names, on ``--calibration`` in its units."""
    from protocols.board.servos import make_driver, parse_spec
    from protocols.board.servos.calibration import load_calibration

    spec = parse_spec(servos)
    return make_driver(spec, load_calibration(spec.units, calibration))


def _open_servos(servos: str, calibration: Path | None):
    return _servo_driver(servos, calibration).open()


@app.command("servo-test")
def servo_test(
    servos: str = typer.Option(..., "--servos", help=_SERVOS_HELP),
    calibration: Path = typer.Option(None, "--calibration", help="Servo calibration (TOML)."),
    ray: str = typer.Option("all", "--ray", help="all, 1..17 (both fins), right.rN, left.rN, caudal.upper, right, left, caudal, ballast."),
    amplitude: float = typer.Option(15.0, "--amplitude", help="Sweep amplitude [deg] (mL for a piston), at most 30."),
    period: float = typer.Option(2.0, "--period", help="Sweep period [s] (peak speed at most 90°/s)."),
    cycles: int = typer.Option(1, "--cycles", help="Sweeps per servo."),
    output: OutputFormat = _FORMAT,
) -> None:
    """Sweep each servo slowly, one at a time, at a safe amplitude, every other servo at
    neutral: the first thing a builder runs.  Ends with every servo at neutral."""
    from protocols.board.servos.calibration import OUTPUT_NAMES
    from protocols.board.servos.tools import select_outputs
    from protocols.board.servos.tools import servo_test as run_test
    from protocols.client.shutdown import interrupt, stop_on_signals

    outputs = select_outputs(ray)
    talk = output is OutputFormat.table
    # SIGTERM, SIGHUP act as Ctrl-C: the sweep ends and servo_test puts every servo at neutral
    with stop_on_signals(interrupt):
        driver = _open_servos(servos, calibration)

        def _say(i):
            if talk:
                note(f"moving {OUTPUT_NAMES[i]} (channel {int(driver.calibration.channels[i])})")

        try:
            results = run_test(driver, outputs, amplitude, period, cycles, on_output=_say)
        finally:
            driver.close()
    rows = [{"output": r.name, "channel": r.channel, "neutral": r.neutral, "lowest": r.lowest,
             "highest": r.highest, "updates": r.updates} for r in results]
    if output is OutputFormat.json:
        print_json({"servos": servos, "units": driver.calibration.units,
                    "amplitude": amplitude, "period_s": period, "outputs": rows})
        return
    unit = "µs" if driver.calibration.units == "us" else "ticks"
    print_table(f"servo-test {servos}", ["output", "channel", f"neutral [{unit}]",
                                         f"lowest [{unit}]", f"highest [{unit}]", "updates"],
                [list(r.values()) for r in rows])


@app.command()
def calibrate(
    servos: str = typer.Option(..., "--servos", help=_SERVOS_HELP),
    out: Path = typer.Option(..., "--out", help="Calibration file to write (TOML)."),
    calibration: Path = typer.Option(None, "--calibration", help="Start from this calibration (default: the documented default)."),
    ray: str = typer.Option("all", "--ray", help="Which outputs to go through (as servo-test --ray)."),
) -> None:
    """Interactive: one servo at a time to neutral, direction and stops; writes --out.
    Keys (then Enter): + / - small step, ++ / -- large step, n set neutral here, t show +10°
    (check the direction), r reverse direction, min / max set the stop here, next, prev, save, quit."""
    import sys

    from rich.prompt import Prompt

    from protocols.board.servos.calibration import OUTPUT_NAMES
    from protocols.board.servos.tools import KEY_PROMPT, CalibrationDialog, select_outputs
    from protocols.client.shutdown import interrupt, stop_on_signals

    from ._output import console

    order = select_outputs(ray)
    con = console(stderr=True)

    def show(session):
        o = session.output
        con.print(f"[bold]{OUTPUT_NAMES[session.index]}[/] channel {o.channel}: at "
                  f"{session.position:g}, neutral {o.neutral:g}, direction {o.direction:+d}, "
                  f"min {o.min:g}, max {o.max:g}")

    def say(text, refused):
        con.print(f"[red]{text}[/]" if refused else text)

    # SIGTERM, SIGHUP act as Ctrl-C: the prompt ends, the dialogue puts the servos at neutral
    with stop_on_signals(interrupt):
        driver = _open_servos(servos, calibration)
        try:
            saved = CalibrationDialog(driver, order, out).run(
                lambda: Prompt.ask(KEY_PROMPT, console=con, default="next"), show, say)
        finally:
            driver.close()
    if not saved:
        sys.stderr.write(f"quit without saving: {out} not written\n")
