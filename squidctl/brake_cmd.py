"""``squidctl brake``: the braking tests of Chapter 3 (Tables 3.1, 3.2; Figs. 3.8-3.13)."""

from __future__ import annotations

from pathlib import Path

import typer

from ._options import baud_option, chart_option, format_option, params_option, target_option
from ._output import OutputFormat, fmt, note, print_json, print_table

app = typer.Typer(no_args_is_help=True)

STRATEGY_HELP = ("Braking strategy, comma list or 'all': reverse (reversed wave at the brake "
                 "frequency, the thesis's), coast (N = 0), min-time (hardest deceleration with "
                 "|N| ≤ brake frequency).")


def _run(motion: str, start_freq: float, amplitude: float, brake_freq: list[str], strategy: str,
         chart: str, params_file: Path | None, dt: float, coast_fraction: float,
         plot: Path | None, output: OutputFormat, target: str | None = None,
         baud: int = 115200) -> None:
    from sim.core.errors import InputError
    from sim.model.charts import load_chart
    from sim.model.params import resolve_params
    from sim.runs.braking import brake_test, parse_frequency_list, parse_strategies

    if len(brake_freq) > 1:  # typer would silently keep the last one
        raise InputError("--brake-freq is given more than once: give the list once, comma "
                         "separated (--brake-freq 0.5,1,2)")
    if plot is not None:
        from sim.core.resultfile import check_png_path

        check_png_path(plot)  # before the run, not after it
    freqs = parse_frequency_list(brake_freq[0])
    strategies = parse_strategies(strategy)
    params = resolve_params(params_file)
    fin_chart = load_chart(chart)
    report = brake_test(motion, params, fin_chart, start_freq, amplitude, freqs, strategies,
                        dt_s=dt, coast_stop_fraction=coast_fraction)
    data = report.to_dict()
    if target is not None:
        _on_vehicle(report, data, target, baud, params, chart, dt)
    if plot is not None:
        from sim.plots.braking import plot_braking

        plot_braking(report, plot)
    if output is OutputFormat.json:
        if plot is not None:
            data["plot"] = str(plot)
        print_json(data)
        return
    translational = motion == "translational"
    rows = []
    for r in data["rows"]:
        if translational:
            rows.append([r["strategy"], r["brake_freq_hz"], r["stop_time_s"],
                         r["thesis_stop_time_s"], _pct(r["stop_time_dev_pct"]),
                         r["distance_cm"], r["thesis_distance_cm"], _pct(r["distance_dev_pct"]),
                         r["distance_over_body_length"]])
        else:
            rows.append([r["strategy"], r["brake_freq_hz"], r["stop_time_s"],
                         r["thesis_stop_time_s"], _pct(r["stop_time_dev_pct"]),
                         r["heading_change_deg"], r["thesis_heading_change_deg"],
                         _pct(r["heading_change_dev_pct"]), r["heading_change_over_360"]])
    travel = (["distance [cm]", "thesis [cm]", "dev", f"/ L ({params.overall_length_m:g} m)"]
              if translational else ["Δψ [deg]", "thesis [deg]", "dev", "/ 360°"])
    steady = (f"steady speed {fmt(data['steady_speed_m_s'])} m/s" if translational
              else f"steady yaw rate {fmt(data['steady_yaw_rate_deg_s'])} deg/s")
    table = "Table 3.1" if translational else "Table 3.2"
    if target is not None:
        _print_vehicle_table(data, motion, start_freq, amplitude, steady, target)
        if plot is not None:
            note(f"plot written to {plot}")
        return
    caption = (f"chart {report.chart.name}: {report.chart.source}; params {params.preset}"
               + (f" + {params_file}" if params_file else "")
               + f"; thesis values from {table} (reverse strategy, start 1 Hz, 45°)")
    if "coast" in strategies:
        caption += f"; coast 'stops' at {coast_fraction:.0%} of the steady speed"
    if report.min_time_note():
        caption += f"; {report.min_time_note()}"
    print_table(f"Braking, {motion}: start {start_freq:g} Hz, θmax {amplitude:g}°, {steady}",
                ["strategy", "brake [Hz]", "stop time [s]", "thesis [s]", "dev"] + travel,
                rows, caption=caption)
    if plot is not None:
        note(f"plot written to {plot}")


def _on_vehicle(report, data, target, baud, params, chart, dt) -> None:
    """Run the model's command schedule on a vehicle; its figures replace the model's rows,
    the model's stay beside them (``model_*``)."""
    from protocols.client.vehicle import connect
    from sim.runs.braking import brake_on_own_clock, brake_on_vehicle, vehicle_rows_to_dicts

    with connect(target, baud=baud, params=params, chart=chart, dt=dt) as vehicle:
        if vehicle.clock().steppable:
            rows = brake_on_vehicle(vehicle, report)
        else:  # a board on its own clock: paced by the wall clock, what it measures
            note(f"{target} keeps its own clock: the schedule runs in real time "
                 f"(about {report.run_up.time[-1] * len(report.rows):.0f} s of run-up)")
            rows = brake_on_own_clock(vehicle, report)
    data["target"] = target
    data["rows"] = vehicle_rows_to_dicts(report, rows)
    for row, vrow in zip(report.rows, rows, strict=True):
        row.history = vrow.history  # the plot shows what the vehicle did


def _print_vehicle_table(data, motion, start_freq, amplitude, steady, target) -> None:
    translational = motion == "translational"
    key = "distance_cm" if translational else "heading_change_deg"
    unit = "cm" if translational else "deg"
    rows = [[r["strategy"], r["brake_freq_hz"], r["stop_time_s"], r["model_stop_time_s"],
             _pct(r["stop_time_vs_model_pct"]), r[key], r[f"model_{key}"],
             _pct(r[f"{key.rsplit('_', 1)[0]}_vs_model_pct"]),
             r[f"thesis_{key}"], _pct(r[f"{key.rsplit('_', 1)[0]}_dev_pct"]),
             r.get("measured_by", "telemetry")]
            for r in data["rows"]]
    rows = [["not measured" if v is None and i in (2, 5) else v for i, v in enumerate(r)]
            for r in rows]
    print_table(f"Braking on {target}, {motion}: start {start_freq:g} Hz, θmax {amplitude:g}° "
                f"(model: {steady})",
                ["strategy", "brake [Hz]", "stop time [s]", "model [s]", "vs model",
                 f"{'distance' if translational else 'Δψ'} [{unit}]", f"model [{unit}]",
                 "vs model", f"thesis [{unit}]", "vs thesis", "measured by"], rows,
                caption=f"chart {data['chart']}; the vehicle ran the model's command schedule; "
                        "figures only from what the vehicle measures")


def _pct(value):
    return None if value is None else f"{value:+.2f}%"


def _command(motion: str):
    def command(
        start_freq: float = typer.Option(1.0, "--start-freq", help="Frequency before braking [Hz]."),
        amplitude: float = typer.Option(45.0, "--amplitude", help="Ray amplitude θmax [deg]."),
        brake_freq: list[str] = typer.Option(["0.5,1,1.25,1.5,2"], "--brake-freq",
                                             help="Brake frequencies [Hz], comma separated."),
        strategy: str = typer.Option("reverse", "--strategy", help=STRATEGY_HELP),
        chart: str = chart_option(),
        params_file: Path = params_option(),
        dt: float = typer.Option(0.01, "--dt", help="RK4 time step [s]."),
        coast_fraction: float = typer.Option(0.01, "--coast-fraction",
                                             help="Coast: stopped at this fraction of the steady speed."),
        plot: Path = typer.Option(None, "--plot", help="Write the figures (PNG)."),
        target: str = target_option(None, "Run the command schedule on a vehicle (default: the "
                                          "1-DOF model only):"),
        baud: int = baud_option(),
        output: OutputFormat = format_option(),
    ) -> None:
        _run(motion, start_freq, amplitude, brake_freq, strategy, chart, params_file, dt,
             coast_fraction, plot, output, target, baud)

    return command


app.command("translational", short_help="Surge braking, Table 3.1 (Eqs 3.3-3.5).",
            help="Surge braking (Eqs. 3.3-3.5; Table 3.1, Figs. 3.8-3.9).")(
    _command("translational"))
app.command("rotational", short_help="Yaw braking turning in place, Table 3.2 (Eqs 3.6-3.8).",
            help="Yaw braking when turning in place (Eqs. 3.6-3.8; Table 3.2, "
                 "Figs. 3.12-3.13).")(_command("rotational"))


@app.command("strategies")
def strategies(output: OutputFormat = format_option()) -> None:
    """List the braking strategies."""
    from sim.model.onedof import STRATEGIES

    if output is OutputFormat.json:
        print_json([{"name": s.name, "description": s.description,
                     "uses_brake_freq": s.uses_brake_freq} for s in STRATEGIES.values()])
        return
    print_table("Braking strategies", ["name", "description"],
                [[s.name, s.description] for s in STRATEGIES.values()], justify_numbers=False)
