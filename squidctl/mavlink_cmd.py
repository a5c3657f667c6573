"""``squidctl mavlink serve``: the simulator or a board as a MAVLink vehicle for QGroundControl
and MAVProxy (protocols.ground.gcs_bridge; docs/mavlink.md).

Only typer and squidctl._output are imported here; pymavlink, numpy and the model are
imported inside the command so that ``squidctl --help`` never loads them.
"""

from __future__ import annotations

from pathlib import Path

import typer

from ._options import (
    baud_option,
    current_option,
    format_option,
    key_option,
    params_option,
    target_option,
)
from ._output import OutputFormat, note, print_json, print_table

app = typer.Typer(no_args_is_help=True)


@app.command("serve")
def serve(
    vehicle: str = target_option("sim", "The vehicle to serve:"),
    gcs: str = typer.Option("udpout:127.0.0.1:14550", "--gcs",
                            help="Ground-station link: udpout:HOST:PORT (QGC/MAVProxy listen on "
                                 "14550), udpin:HOST:PORT or tcpin:HOST:PORT. HOST defaults to "
                                 "127.0.0.1."),
    home: str | None = typer.Option(None, "--home",
                             help="Home point LAT,LON[,ALT] for GLOBAL_POSITION_INT (default: "
                                  "Osaka University towing tank, 34.8220,135.5215,0)."),
    signing_key: Path | None = key_option(),
    duration: float | None = typer.Option(None, "--duration", help="Stop after this many seconds."),
    rate: float = typer.Option(50.0, "--rate", help="Loop rate [Hz]; must divide the model's 100 Hz (a whole number of 0.01 s steps per tick)."),
    system_id: int = typer.Option(1, "--system-id", help="MAVLink system id of the vehicle."),
    baud: int = baud_option(),
    current: str | None = current_option("--target sim only"),
    params_file: Path | None = params_option(
        "Parameter TOML file: the model the autopilot is placed on and, on a board, the "
        "estimator's process model (an identified set where you have one; default: the "
        "model4 preset).  A QGC .params or Mission Planner .param file instead: each entry "
        "set as a ground station's PARAM_SET would be (squidctl params export --format "
        "qgc|mp)."),
    tlog: Path | None = typer.Option(None, "--tlog",
                                     help="Record the MAVLink stream both ways as a telemetry "
                                          "log (pymavlink's .tlog: mavlogdump.py, MAVExplorer)."),
    output: OutputFormat = format_option("Summary at exit: table or json."),
) -> None:
    """Serve the vehicle to a ground station until Ctrl-C (or --duration)."""
    import math

    from protocols.ground import gcs_bridge
    from protocols.links.transport import GcsLink, parse_gcs_url
    from sim.core.errors import InputError

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration must be a positive number of seconds, got {duration:g}")
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"--rate must be a positive number of Hz, got {rate:g}")
    if not 1 <= system_id <= 255:
        raise InputError(f"--system-id must be 1-255, got {system_id}")
    home_point = gcs_bridge.DEFAULT_HOME if home is None else gcs_bridge.parse_home(home)
    parse_gcs_url(gcs)  # malformed URLs fail before anything is opened
    key = None
    if signing_key is not None:
        from protocols.wire.codec import load_key

        key = load_key(signing_key)

    from protocols.client.vehicle import connect

    water = None
    if current is not None:
        from sim.model.current import parse_current

        water = parse_current(current)
    from protocols.ground.gcs_params import PARAM_FILE_SUFFIXES, read_param_file
    from sim.model.params import resolve_params

    gcs_file = None
    if params_file is not None and params_file.suffix.lower() in PARAM_FILE_SUFFIXES:
        gcs_file, params_file = params_file, None
        read_param_file(gcs_file)  # a malformed file fails before anything is opened
    params = resolve_params(params_file)
    from protocols.client.vehicle import OPERATOR_COMMAND_TTL_S

    target = connect(vehicle, baud=baud, current=water, params=params,
                     command_ttl_s=OPERATOR_COMMAND_TTL_S)  # a stalled loop: flat fins
    try:
        # an unreachable board fails here, with one line (the in-process model answers at once)
        target.status()
        link = GcsLink(gcs)
        try:
            log = None
            if tlog is not None:
                from protocols.ground.tlog import TlogWriter

                log = TlogWriter(tlog)
            bridge = gcs_bridge.GcsBridge(target, link, home=home_point, signing_key=key,
                                          system_id=system_id, rate_hz=rate, params=params,
                                          on_event=lambda text: note(f"STATUSTEXT: {text}"),
                                          tlog=log)
            if gcs_file is not None:
                from protocols.ground.gcs_params import apply_param_file

                count = apply_param_file(bridge.param_table, gcs_file)
                note(f"{gcs_file}: {count} parameters set")
            where = f"{link.kind}:{link.sock.getsockname()[0]}:{link.local_port}" \
                if link.kind != "udpout" else gcs
            ready = (f"serving {vehicle} as MAVLink system {system_id} (ArduSub-style "
                     f"submarine, MANUAL, disarmed) on {where}; home {home_point[0]:.6f},"
                     f"{home_point[1]:.6f}" + ("; signed" if key is not None else "")
                     + "; Ctrl-C stops")
            from protocols.client.shutdown import stop_on_signals

            # SIGTERM (a service manager, a test harness), SIGHUP (the terminal gone) end
            # the run like Ctrl-C: the loop finishes its tick, the board is left disarmed,
            # the summary is printed, the sockets are closed
            with stop_on_signals(lambda _signame: bridge.stop()):
                try:
                    bridge.serve(duration, on_ready=lambda: note(ready))
                except KeyboardInterrupt:
                    pass
            summary = bridge.summary()
            if log is not None:
                log.close()
        finally:
            link.close()
    finally:
        target.close()
    summary = {"vehicle": vehicle, "gcs": gcs, **summary}
    if output is OutputFormat.json:
        print_json(summary)
        return
    rows = [[k, v] for k, v in summary.items() if k not in ("sent", "events")]
    rows.append(["sent", ", ".join(f"{k} {v}" for k, v in summary["sent"].items())])
    rows.append(["events", "; ".join(summary["events"]) or "none"])
    print_table("squidctl mavlink serve", ["field", "value"], rows, justify_numbers=False)
