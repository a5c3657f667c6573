"""``squidctl sim identify`` and ``squidctl sim excite``: the model's coefficients from flight
logs, and a scenario that excites them.  The work is in ``sim.ident.identify``, ``sim.ident.flightlog``
and ``sim.ident.excite``; this module parses, calls and renders."""

from __future__ import annotations

from pathlib import Path

import typer

from ._options import chart_option, format_option, params_option
from ._output import OutputFormat, fmt, note, print_json, print_table, progress_bar

_SHORT = {"drag_x_kg_m": "Cx", "drag_y_kg_m": "Cy", "drag_z_kg_m": "Cz",
          "roll_damping_kg_m2": "Cφ", "pitch_damping_kg_m2": "Cθ", "yaw_damping_kg_m2": "Cψ",
          "lift_yuv_kg_m": "C_yuv", "lift_zuw_kg_m": "C_zuw", "tail_lift_kg_m_deg": "tail",
          "kx_scale": "Kx×", "ky_scale": "Ky×", "added_mass_x_kg": "Mx", "added_mass_y_kg": "My",
          "added_mass_z_kg": "Mz", "added_inertia_xx_kg_m2": "Jxx",
          "added_inertia_yy_kg_m2": "Jyy", "added_inertia_zz_kg_m2": "Jzz"}


def _write(path: Path, text: str) -> None:
    from sim.core.resultfile import write_atomic

    write_atomic(path, text)


def identify(
    logs: list[Path] = typer.Argument(..., help="Flight logs: teleop records, `sim run --out` "
                                                "files, plain CSV or a `mavlink serve` .tlog "
                                                "(docs/identify.md)."),
    params_file: Path = params_option("Base parameter TOML (default: the model4 preset)."),
    chart: str = chart_option(),
    estimate: str = typer.Option("all-hydro", "--estimate",
                                 help="all-hydro (Cx..Cψ, C_yuv, C_zuw, Kx and Ky chart scale) "
                                      "or a comma-separated list of coefficients."),
    heading_offset: bool = typer.Option(
        True, "--heading-offset/--no-heading-offset",
        help="Estimate one constant heading offset per log with the coefficients (logged ψ = "
             "true ψ + offset: a compass's bias against the positions' direction of travel; "
             "docs/identify.md)."),
    holdout: list[Path] = typer.Option(None, "--holdout", help="A log kept out of the fit, "
                                                               "replayed to validate it "
                                                               "(repeatable)."),
    out: Path = typer.Option(None, "--out", help="Write the fitted parameter set (TOML); with "
                                                 "Kx/Ky scale also OUT.chart.toml."),
    plot: Path = typer.Option(None, "--plot", help="Draw logged vs replayed tracks to a PNG."),
    segment: float = typer.Option(30.0, "--segment", help="Output-error segment length [s]."),
    smooth: float = typer.Option(1.5, "--smooth", help="Savitzky–Golay window [s]."),
    output: OutputFormat = format_option(),
) -> None:
    """Estimate the 6-DOF model's coefficients from logs (equation error, then output error)."""
    import math

    from sim.core.errors import InputError
    from sim.ident.identify import CHART_KEYS, parse_keys
    from sim.ident.identify import identify as run_identify
    from sim.model.charts import load_chart
    from sim.model.params import dumps_toml, resolve_params

    if not (math.isfinite(segment) and segment >= 2.0):
        raise InputError(f"--segment must be >= 2 s, got {segment!r}")
    if not (math.isfinite(smooth) and smooth > 0):
        raise InputError(f"--smooth must be > 0 s, got {smooth!r}")
    keys = parse_keys(estimate)
    if plot is not None:
        from sim.core.resultfile import check_png_path

        check_png_path(plot)  # before the work, not after it
    _refuse_holdout_in_fit(logs, holdout or [])
    params = resolve_params(params_file)
    fin_chart = load_chart(chart)
    fit_logs = [_read_log(path, params) for path in logs]
    held = [_read_log(path, params) for path in holdout or []]
    with progress_bar("identify") as update:     # sim.ident.identify reports a fraction done
        result = run_identify(fit_logs, params, fin_chart, keys, held, segment_s=segment,
                              smooth_s=smooth, heading_offset=heading_offset,
                              progress=lambda stage, done: update(int(round(100 * done)), 100,
                                                                  f"identify: {stage}"))
    data = result.to_dict()
    if out is not None:
        _write(out, dumps_toml(result.params))
        data["params_file"] = str(out)
        if any(k in CHART_KEYS for k in keys):
            chart_path = out.with_suffix(".chart.toml")
            _write(chart_path, result.chart.to_toml())
            data["chart_file"] = str(chart_path)
    if plot is not None:
        from sim.plots.identify import plot_fit

        plot_fit(result, plot)
        data["plot"] = str(plot)
    if output is OutputFormat.json:
        print_json(data)
        return
    _render(result, data)


def _read_log(path: Path, params):
    """A flight log by its suffix: ``.tlog`` a MAVLink telemetry log (``protocols.ground.tlog``),
    anything else a CSV (``sim.ident.flightlog``)."""
    if path.suffix.lower() == ".tlog":
        from protocols.ground.tlog import read_tlog

        return read_tlog(path, params)
    from sim.ident.flightlog import read_flight_log

    return read_flight_log(path, params.bg_m)


def _refuse_holdout_in_fit(logs: list[Path], holdout: list[Path]) -> None:
    """A hold-out validates the fit only if the fit never saw it: the same file (or a copy of
    it) given as both is refused."""
    from sim.core.errors import InputError

    def same(a: Path, b: Path) -> bool:
        try:
            return a.samefile(b) or (a.stat().st_size == b.stat().st_size
                                     and a.read_bytes() == b.read_bytes())
        except OSError:
            return False  # the reader says what is wrong with a missing file

    for held in holdout:
        for log in logs:
            if same(held, log):
                raise InputError(f"--holdout {held} is also a fit log ({log}): a hold-out must "
                                 "be a log the fit does not see")


def _render(result, data: dict) -> None:
    """The identification's tables on the terminal: estimates with intervals, correlations,
    replay errors, the noise the residuals show and where the files went."""
    import math

    import numpy as np

    low, high = result.ci95
    rows = []
    for i, key in enumerate(result.keys):
        value = result.estimate[i]
        rel = 1.96 * result.std[i] / abs(value) * 100 if value else math.inf
        rows.append([key, result.units[i], result.base[i], result.equation_error[i], value,
                     f"[{fmt(low[i])}, {fmt(high[i])}]", f"±{rel:.2g}%"])
    print_table(f"Identified coefficients ({result.samples} samples in {result.segments} "
                f"segments, {len(result.logs)} log(s))",
                ["coefficient", "unit", "base", "equation error", "estimate", "95% interval",
                 "±"], rows,
                caption=f"{result.iterations} Jacobians, {result.evaluations} replays, "
                        f"{result.wall_time_s:.1f} s; {result.message}")
    if result.heading_offsets is not None:
        o_low, o_high = (np.degrees(v) for v in result.heading_offset_ci95)
        offset_rows = []
        for i, name in enumerate(result.logs):
            row = result.heading_offset_correlation[i]
            strongest = int(np.argmax(np.abs(row))) if np.all(np.isfinite(row)) else None
            offset_rows.append([Path(name).name, "deg",
                                math.degrees(result.heading_offset_start[i]),
                                math.degrees(result.heading_offsets[i]),
                                f"[{fmt(o_low[i])}, {fmt(o_high[i])}]",
                                "— (not estimated)" if strongest is None else
                                f"{_SHORT.get(result.keys[strongest], result.keys[strongest])} "
                                f"{row[strongest]:+.2f}"])
        print_table("Heading offset per log (logged ψ − model ψ)",
                    ["log", "unit", "first estimate", "estimate", "95% interval",
                     "most correlated"], offset_rows)
    labels = [_SHORT.get(k, k) for k in result.keys]
    print_table("Correlation of the estimates", ["", *labels],
                [[labels[i], *[f"{result.correlation[i, j]:+.2f}" for j in range(len(labels))]]
                 for i in range(len(labels))])
    replay_rows = [[Path(e.log).name, kind, e.base_position_rms_m, e.fitted_position_rms_m,
                    e.ratio, e.base_attitude_rms_deg, e.fitted_attitude_rms_deg]
                   for kind, items in (("fit", result.fit_errors),
                                       ("hold-out", result.holdout_errors)) for e in items]
    print_table("Replay error (RMS over the log, 60 s pieces from their best initial states)",
                ["log", "", "base pos [m]", "fitted pos [m]", "fitted/base", "base att [deg]",
                 "fitted att [deg]"], replay_rows)
    noise = result.noise
    note(f"noise σ from the residuals: position {', '.join(f'{v * 1000:.2f}' for v in noise[:3])}"
         f" mm, attitude {', '.join(f'{math.degrees(v):.2f}' for v in noise[3:])}°")
    for warning in result.warnings:
        note(f"warning: {warning}")
    for key in ("params_file", "chart_file", "plot"):
        if key in data:
            note(f"{key.replace('_', ' ')} written to {data[key]}")


def excite(
    duration: float = typer.Option(300.0, "--duration", help="Length of the plan [s]."),
    seed: int = typer.Option(1, "--seed", help="Random seed."),
    box: str = typer.Option("8,4,4", "--box", help="Tank size LENGTH,WIDTH,DEPTH [m], centred "
                                                   "on the start."),
    margin: float = typer.Option(0.5, "--margin", help="Keep the base model's track this far "
                                                       "from every wall [m]."),
    out: Path = typer.Option(..., "--out", help="Scenario TOML to write (run it with `sim run`)."),
    params_file: Path = params_option("Base parameter TOML (default: the model4 preset)."),
    chart: str = chart_option(),
    output: OutputFormat = format_option(),
) -> None:
    """A stepped excitation scenario (surge, brake, coast, turn, heave, roll, pitch) for
    `sim identify`, inside the command limits and the tank."""
    import math

    import numpy as np

    from sim.core.errors import InputError
    from sim.ident.excite import kind_summary, parse_box, plan_excitation, plan_log
    from sim.ident.identify import ALL_HYDRO, base_value, predicted_precision
    from sim.model.charts import load_chart
    from sim.model.params import resolve_params

    if not (math.isfinite(margin) and margin >= 0):
        raise InputError(f"--margin must be >= 0 m, got {margin!r}")
    box_m = parse_box(box)
    params = resolve_params(params_file)
    fin_chart = load_chart(chart)
    plan = plan_excitation(params, fin_chart, duration, seed, box_m, margin)
    _write(out, plan.to_toml(params_file=str(params_file.resolve()) if params_file else None))
    half = predicted_precision(plan_log(plan, params), params, fin_chart,
                                          list(ALL_HYDRO))
    precision = {}
    for key, width in zip(ALL_HYDRO, half, strict=True):
        value = base_value(key, params, fin_chart)
        precision[key] = {"ci95_half_width": float(width),
                          "relative": float(width / abs(value)) if value else None}
    extent = np.abs(plan.track[:, :3]).max(axis=0)
    data = {"scenario_file": str(out), "duration_s": plan.duration_s, "seed": seed,
            "box_m": list(box_m), "segments": len(plan.segments), "kinds": kind_summary(plan),
            "min_wall_margin_m": plan.min_margin_m, "max_abs_xyz_m": extent.tolist(),
            "predicted_ci95_at_5mm_0.5deg": precision}
    if output is OutputFormat.json:
        print_json(data)
        return
    print_table(f"Excitation plan: {plan.duration_s:g} s, {len(plan.segments)} segments, seed "
                f"{seed}", ["kind", "segments", "seconds"],
                [[k, v["segments"], v["seconds"]] for k, v in data["kinds"].items()],
                caption=f"base model's track: |X|,|Y|,|Z| ≤ {fmt(extent[0], 3)}, "
                        f"{fmt(extent[1], 3)}, {fmt(extent[2], 3)} m; closest wall "
                        f"{plan.min_margin_m:.2f} m (box {box})")
    print_table("Predicted 95% intervals (base model, noise 5 mm / 0.5°, output error)",
                ["coefficient", "base", "± (95%)", "relative"],
                [[k, base_value(k, params, fin_chart), v["ci95_half_width"],
                  "—" if v["relative"] is None else f"±{v['relative'] * 100:.2g}%"]
                 for k, v in precision.items()])
    note(f"scenario written to {out}: squidctl sim run {out} --out log.csv")
