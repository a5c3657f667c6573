"""``squidctl sim``: the 6-DOF maneuvering simulator of Chapter 4 (run, maneuver, plot,
calibrate, sweep).  The physics lives in ``sim.model.sixdof`` / ``sim.runs.scenario``; this module only
parses, calls and renders."""

from __future__ import annotations

from pathlib import Path

import typer

from . import sim_identify_cmd
from ._options import (
    baud_option,
    chart_option,
    current_option,
    format_option,
    params_option,
    target_option,
)
from ._output import OutputFormat, fmt, note, print_json, print_table

app = typer.Typer(no_args_is_help=True)

ParamsOpt = params_option()
ChartOpt = chart_option(None)
OutOpt = typer.Option(None, "--out", help="Write the time series to this CSV file.")
PlotOpt = typer.Option(None, "--plot", help="Draw the thesis's views (Figs. 4.5, 4.13-4.15) to a PNG.")
FormatOpt = format_option()


def _report(result, out: Path | None, plot: Path | None, output: OutputFormat) -> None:
    from sim.runs.scenario import run_columns

    summary = result.summary()
    if out is not None:  # streamed by the run itself (complete once it is here)
        summary["csv"] = str(out)
    if plot is not None:
        if summary.get("assist"):  # closed-loop segments: the responses against set-points
            from sim.plots.assist import plot_assisted

            plot_assisted(result, plot)
        else:
            from sim.plots.sixdof import plot_run

            plot_run(run_columns(result), plot,
                     title=f"{result.scenario.name}: {result.scenario.description}".rstrip(": "))
        summary["plot"] = str(plot)
    if output is OutputFormat.json:
        print_json(summary)
        return
    final = summary["final_state"]
    rows = [
        ["duration [s]", summary["duration_s"]],
        ["steady speed [m/s]", summary["steady_speed_m_s"]],
        ["turning diameter [m]", summary["turning_diameter_m"]],
        ["depth rate dZ/dt [m/s] (z up)", summary["depth_rate_m_s"]],
    ]
    rows += [[f"final {name}", value] for name, value in final.items()]
    rows += [[f"segment '{s['label']}' [s]", f"{s['start_s']:.4f} → {s['end_s']:.4f}"
              + (f" (until {s['until']}: {'met' if s['stopped_by_condition'] else 'not met'})"
                 if s["until"] else "")] for s in summary["segments"]]
    rows += _assist_rows(summary.get("assist", []))
    rows.append(["wall time [s]", summary["wall_time_s"]])
    print_table(f"6-DOF run: {summary['scenario']} (chart {summary['chart']}, params "
                f"{summary['params']}, dt {summary['dt_s']:g} s)", ["quantity", "value"], rows,
                caption="steady figures over the last 10 s (or quarter) of the run; the turning "
                        "diameter is a circle fit over the last full turn", justify_numbers=False)
    for key in ("csv", "plot"):
        if key in summary:
            note(f"{key} written to {summary[key]}")


def _assist_rows(responses: list[dict]) -> list[list]:
    """One row per closed-loop segment's response that moved (rise, settling to 2 %,
    overshoot, steady error) or held (its worst error), and its position, brake and track
    figures."""
    rows = []
    for item in responses:
        label = f"'{item['label']}' ({item['mode']})"
        for name, r in item.items():
            if not isinstance(r, dict) or name == "setpoints":
                continue
            if "steady_error" not in r:  # position, brake, waypoints: their scalar figures
                rows += [[f"{label} {name} {key}", value] for key, value in r.items()
                         if isinstance(value, int | float) and not isinstance(value, bool)]
            elif r.get("step"):
                rows.append([f"{label} {name}: {fmt(r['start'])} → {fmt(r['target'])}",
                             f"rise {fmt(r['rise_time_s'])} s, settling {fmt(r['settling_time_s'])}"
                             f" s, overshoot {fmt(r['overshoot_pct'])} %, steady error "
                             f"{fmt(r['steady_error'])}"])
            else:
                rows.append([f"{label} {name} held at {fmt(r['target'])}",
                             f"worst error {fmt(r['held_max_error'])} over {fmt(r['held_for_s'])} s"])
    return rows


def _with_current(scenario, current: str | None):
    """The scenario in a constant ocean current ``X,Y,Z`` m/s (earth frame), if given."""
    if current is None:
        return scenario
    from dataclasses import replace

    from sim.model.current import parse_current

    return replace(scenario, current=parse_current(current))


CurrentOpt = current_option()


def _resolve(params_file: Path | None, chart: str | None, scenario):
    from sim.model.charts import load_chart
    from sim.model.params import resolve_params

    params = resolve_params(params_file if params_file else scenario.params_file)
    fin_chart = load_chart(chart if chart else scenario.chart)
    return params, fin_chart


@app.command("run")
def run(
    scenario_file: Path = typer.Argument(..., help="Scenario TOML (timed command segments)."),
    params_file: Path = ParamsOpt,
    chart: str = ChartOpt,
    out: Path = OutOpt,
    plot: Path = PlotOpt,
    target: str = target_option(None, "Send the schedule to a vehicle (default: the model "
                                      "directly):"),
    baud: int = baud_option(),
    current: str = CurrentOpt,
    output: OutputFormat = FormatOpt,
) -> None:
    """Run a scenario file: segments of fin commands, fixed or until a condition holds."""
    from sim.core.resultfile import check_png_path
    from sim.runs.runner import run_scenario
    from sim.runs.scenario import load_scenario

    if plot is not None:
        check_png_path(plot)  # before the run, not after it
    scenario = _with_current(load_scenario(scenario_file), current)
    params, fin_chart = _resolve(params_file, chart, scenario)
    if target is None:
        result = run_scenario(scenario, params=params, chart=fin_chart, out=out)
    else:
        from protocols.client.vehicle import connect
        from sim.runs.runner import run_scenario_on_vehicle

        with connect(target, baud=baud, params=params, chart=chart or scenario.chart,
                     dt=scenario.dt) as vehicle:
            result = run_scenario_on_vehicle(scenario, vehicle, params=params, chart=fin_chart,
                                             out=out)
    _report(result, out, plot, output)


@app.command("maneuvers")
def maneuvers(output: OutputFormat = FormatOpt) -> None:
    """List the built-in maneuvers and their defaults."""
    from sim.runs.runner import MANEUVERS

    if output is OutputFormat.json:
        print_json({"maneuvers": [{"name": m.name, "right_hz": m.right_hz, "left_hz": m.left_hz,
                                   "amplitude_deg": m.amplitude_deg, "center_deg": m.center_deg,
                                   "caudal_deg": m.caudal_deg, "duration_s": m.duration_s,
                                   "description": m.description} for m in MANEUVERS.values()]})
        return
    print_table("Built-in maneuvers", ["name", "right [Hz]", "left [Hz]", "θc [deg]",
                                       "caudal [deg]", "duration [s]", "what"],
                [[m.name, m.right_hz, m.left_hz, m.center_deg, m.caudal_deg, m.duration_s,
                  m.description] for m in MANEUVERS.values()], justify_numbers=False)


@app.command("maneuver")
def maneuver(
    name: str = typer.Argument(..., metavar="MANEUVER",
                               help="straight, turn-in-place, circle, vertical, spiral, "
                                    "spiral-caudal, brake, brake-turn; closed loop: "
                                    "heading-step, depth-step, station-keep, auto-brake, "
                                    "waypoints (see `sim maneuvers`)."),
    right_freq: float = typer.Option(None, "--right-freq", help="Right fin frequency N_r [Hz]."),
    left_freq: float = typer.Option(None, "--left-freq", help="Left fin frequency N_l [Hz]."),
    amplitude: float = typer.Option(None, "--amplitude", help="Ray amplitude θmax, both fins [deg]."),
    center: float = typer.Option(None, "--center", help="Centre of oscillation θc, both fins [deg]; "
                                                       "+ (up) descends."),
    caudal: float = typer.Option(None, "--caudal", help="Caudal fin angle [deg]; + climbs."),
    bg: float = typer.Option(None, "--bg", help="BG set-point [m] (default: the parameter set's)."),
    duration: float = typer.Option(None, "--duration", help="Length of the main segment [s]."),
    dt: float = typer.Option(0.01, "--dt", help="RK4 time step [s]."),
    brake_freq: float = typer.Option(None, "--brake-freq",
                                     help="brake/brake-turn: reversed-wave frequency [Hz] "
                                          "(default: the run-up frequency)."),
    params_file: Path = ParamsOpt,
    chart: str = ChartOpt,
    out: Path = OutOpt,
    plot: Path = PlotOpt,
    current: str = CurrentOpt,
    output: OutputFormat = FormatOpt,
) -> None:
    """Run a built-in maneuver (the thesis's, or a closed-loop one), any setting changed."""
    from sim.core.resultfile import check_png_path
    from sim.runs.runner import builtin_scenario, run_scenario

    if plot is not None:
        check_png_path(plot)
    scenario = _with_current(builtin_scenario(name, right_freq, left_freq, amplitude, center,
                                              caudal, bg, duration, dt, brake_freq,
                                              chart or "ch4",
                                              str(params_file) if params_file else None),
                             current)
    params, fin_chart = _resolve(params_file, chart, scenario)
    _report(run_scenario(scenario, params=params, chart=fin_chart, out=out), out, plot, output)


@app.command("plot")
def plot(
    run_csv: Path = typer.Argument(..., help="A run written with --out."),
    out: Path = typer.Option(None, "--out", help="PNG to write (default: RUN.png beside the CSV)."),
    output: OutputFormat = FormatOpt,
) -> None:
    """Redraw a saved run: XY/YZ/ZX and 3-D tracks, X/Y/Z/heading against time."""
    from sim.plots.sixdof import plot_run
    from sim.runs.scenario import read_csv

    columns = read_csv(run_csv)
    target = out if out is not None else run_csv.with_suffix(".png")
    plot_run(columns, target, title=run_csv.name)
    if output is OutputFormat.json:
        print_json({"run": str(run_csv), "rows": int(len(columns["time_s"])), "plot": str(target)})
        return
    typer.echo(str(target))


@app.command("calibrate")
def calibrate(
    coefficient: list[str] = typer.Option(["lift_yuv_kg_m"], "--coefficient",
                                          help="Parameter to fit; repeat for several."),
    target: list[str] = typer.Option(["circle_diameter_m"], "--goal", metavar="NAME[=VALUE]",
                                     help="What to fit to: NAME or NAME=VALUE; repeat for "
                                          "several (circle_diameter_m defaults to 1.34 m, "
                                          "§4.4.1; --list-goals)."),
    params_file: Path = ParamsOpt,
    chart: str = chart_option(),
    dt: float = typer.Option(0.01, "--dt", help="RK4 time step [s]."),
    out: Path = typer.Option(None, "--out", help="Write the calibrated parameter set (TOML)."),
    list_targets: bool = typer.Option(False, "--list-goals", help="List the goals and exit."),
    output: OutputFormat = FormatOpt,
) -> None:
    """Fit coefficients (C_yuv, C_zuw, ...) to thesis figures by least squares."""
    from sim.core.errors import InputError
    from sim.core.resultfile import write_atomic
    from sim.model.charts import load_chart
    from sim.model.params import dumps_toml, resolve_params
    from sim.runs.calibrate import TARGETS, parse_target
    from sim.runs.calibrate import calibrate as fit

    if list_targets:
        print_table("Calibration targets", ["name", "unit", "thesis value", "what"],
                    [[t.name, t.unit, t.default, t.description] for t in TARGETS.values()],
                    justify_numbers=False)
        return
    targets: dict[str, float] = {}
    for text in target:
        name, value = parse_target(text)
        if name in targets:
            raise InputError(f"target {name} is given twice")
        targets[name] = value
    params = resolve_params(params_file)
    result = fit(params, load_chart(chart), list(coefficient), targets, dt)
    if out is not None:
        write_atomic(out, dumps_toml(result.params))
    data = result.to_dict()
    if out is not None:
        data["params_file"] = str(out)
    if output is OutputFormat.json:
        print_json(data)
        return
    print_table("Calibrated coefficients", ["coefficient", "value", "unit", "initial", "on bound"],
                [[n, c["value"], c["unit"], c["initial"], "yes" if c["on_bound"] else "no"]
                 for n, c in data["coefficients"].items()])
    print_table("Targets", ["target", "thesis/target", "achieved", "dev", "unit", "what"],
                [[n, t["target"], t["achieved"],
                  None if t["deviation_pct"] is None else f"{t['deviation_pct']:+.3f}%",
                  t["unit"], t["description"]] for n, t in data["targets"].items()],
                caption=f"{data['evaluations']} evaluations; {data['message']}",
                justify_numbers=False)
    if out is not None:
        note(f"calibrated parameter set written to {out} (sources say 'calibrated: ...')")
    else:
        note("use --out FILE.toml to save the calibrated set; source: "
             + fmt(next(iter(data["coefficients"].values()))["source"]))


@app.command("sweep")
def sweep(
    grid: list[str] = typer.Option(None, "--grid", help="NAME=start:stop:count or NAME=v1,v2 "
                                                        "(repeat: the product is run)."),
    ranges: list[str] = typer.Option(None, "--range", help="NAME=low:high, drawn uniformly "
                                                           "(with --random N)."),
    random: int = typer.Option(0, "--random", help="Number of seeded random draws."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    maneuver_name: str = typer.Option("circle", "--maneuver", help="Built-in maneuver whose main "
                                                                   "segment is swept."),
    duration: float = typer.Option(60.0, "--duration", help="Length of every run [s]."),
    dt: float = typer.Option(0.01, "--dt", help="RK4 time step [s]."),
    params_file: Path = ParamsOpt,
    chart: str = chart_option(),
    out: Path = typer.Option(None, "--out", help="Write the result table as CSV."),
    json_file: Path = typer.Option(None, "--json", help="Write the result table as JSON."),
    show: int = typer.Option(20, "--show", help="Rows to print in the table view."),
    dask: str = typer.Option(None, "--dask", help="Run on a Dask distributed cluster: the "
                                                  "scheduler's address, tcp://HOST:PORT "
                                                  "(needs the 'dask' extra)."),
    output: OutputFormat = FormatOpt,
) -> None:
    """Thousands of runs, numba-parallel over all cores; summaries only (CSV + JSON).

    Variables: right_freq, left_freq, freq, amplitude, center, caudal, bg, or any real
    parameter (e.g. lift_yuv_kg_m).  With --dask the same chunks run on a cluster."""
    from sim.model.charts import load_chart
    from sim.model.params import resolve_params
    from sim.runs.sweep import (
        RESULT_COLUMNS,
        SweepFiles,
        design,
        parse_grid,
        parse_range,
        run_sweep,
    )

    names, values = design([parse_grid(g) for g in grid or []] or None,
                           [parse_range(r) for r in ranges or []] or None, random, seed)
    params = resolve_params(params_file)
    fin_chart = load_chart(chart)
    if dask is not None:
        from sim.runs.distributed import require_dask

        require_dask()
    from ._output import progress_bar

    extra = dict(chart=fin_chart.name, params=str(params_file) if params_file else params.preset,
                 backend=f"dask {dask}" if dask else "local")
    files = (SweepFiles(out, json_file, extra)
             if out is not None or json_file is not None else None)
    as_json = output is OutputFormat.json
    with progress_bar("sweep") as update:
        result = run_sweep(names, values, params, fin_chart, maneuver_name, duration, dt,
                           chunks=min(50, max(1, len(values) // 8)), progress=update,
                           dask_address=dask, files=files, rows_in_memory=as_json)
    data = result.to_dict(with_rows=as_json)
    data.update(extra)
    if as_json:
        print_json(data)
        return
    shown = ["X_m", "Y_m", "Z_m", "psi_deg", "steady_speed_m_s", "turning_diameter_m",
             "depth_rate_m_s"]
    assert set(shown) <= set(RESULT_COLUMNS)
    rows = [[r["run"], *[r[v] for v in names], *[r[c] for c in shown]]
            for r in result.rows(limit=max(0, show))]
    print_table(f"Sweep of {maneuver_name}: {data['runs']} runs × {duration:g} s (dt {dt:g} s)",
                ["run", *names, *shown], rows,
                caption=f"{data['wall_time_s']:.3g} s wall, "
                        f"{data['vehicle_steps_per_s']:.3g} vehicle-steps/s"
                        + (f"; first {show} rows shown" if data["runs"] > show else ""))
    for label, path in (("csv", out), ("json", json_file)):
        if path is not None:
            note(f"{label} written to {path}")


app.command("identify")(sim_identify_cmd.identify)  # system identification
app.command("excite")(sim_identify_cmd.excite)
