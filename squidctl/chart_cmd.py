"""``squidctl chart``: fin open charts (Kx–J): show a chart, fit one to data."""

from __future__ import annotations

from pathlib import Path

import typer

from ._options import format_option
from ._output import OutputFormat, note, print_json, print_table

app = typer.Typer(no_args_is_help=True)


@app.command("show")
def show(
    chart: str = typer.Argument("ch4", help="Preset (ch3, ch4) or chart TOML file."),
    theta: float = typer.Option(30.0, "--theta", help="Ray amplitude θmax [deg]."),
    j_min: float = typer.Option(-1.5, "--j-min", help="Smallest J (negative: braking)."),
    j_max: float = typer.Option(1.5, "--j-max", help="Largest J."),
    step: float = typer.Option(0.25, "--step", help="J step of the table."),
    plot: Path = typer.Option(None, "--plot", help="Draw Kx–J and Ky–J to a PNG."),
    output: OutputFormat = format_option(),
) -> None:
    """Tabulate (and plot) a chart over both quadrants of J."""
    import numpy as np

    from sim.core.errors import InputError
    from sim.ident.chartfit import chart_table
    from sim.model.charts import load_chart
    from sim.plots.chart import plot_chart

    if not (j_max > j_min and step > 0 and (j_max - j_min) / step <= 10000):
        raise InputError("need --j-max > --j-min, --step > 0 and at most 10000 rows")
    if not 0 < theta < 90:
        raise InputError(f"--theta must be in (0, 90) deg, got {theta:g}")
    fin_chart = load_chart(chart)
    j = np.round(np.arange(j_min, j_max + 0.5 * step, step), 12)
    rows = chart_table(fin_chart, j, theta)
    if plot is not None:
        plot_chart([fin_chart], plot, theta, (j_min, j_max))
    if output is OutputFormat.json:
        print_json({"chart": fin_chart.name, "source": fin_chart.source, "theta_deg": theta,
                    "kx": list(fin_chart.kx), "kx_scale": fin_chart.kx_scale,
                    "ky": list(fin_chart.ky), "ky_scale": fin_chart.ky_scale, "rows": rows,
                    **({"plot": str(plot)} if plot else {})})
        return
    print_table(f"Chart {fin_chart.describe()} at θmax {theta:g}°", ["J", "Kx", "Ky (right fin)"],
                [[r["J"], r["Kx"], r["Ky_right"]] for r in rows],
                caption="J = u/(N fL); J < 0 is the braking quadrant (reversed wave); "
                        "f_x = ρ Kx N|N| fL⁴, f_y = ρ Ky N² fL⁴")
    if plot is not None:
        note(f"plot written to {plot}")


@app.command("fit")
def fit(
    data_file: Path = typer.Argument(..., help="CSV: J, Kx, optional Ky, theta_deg, aspect_ratio, source."),
    degree: int = typer.Option(2, "--degree", help="Polynomial degree in J (2 as Eqs. 3.10/4.22)."),
    theta_ref: float = typer.Option(30.0, "--theta-ref", help="Reference amplitude Θ_ref [deg]."),
    theta_exponent: float = typer.Option(2.0, "--theta-exponent", help="Kx ∝ Θ^m (Eq. 2.22: 2)."),
    aspect_ratio_ref: float = typer.Option(None, "--aspect-ratio-ref",
                                           help="Reference aspect ratio (default: the first row's)."),
    aspect_ratio_exponent: float = typer.Option(3.0, "--aspect-ratio-exponent",
                                                help="Kx ∝ AR^k (Eq. 2.22: 3)."),
    name: str = typer.Option(None, "--name", help="Chart name (default: the data file's stem)."),
    out: Path = typer.Option(None, "--out", help="Write the chart TOML (for --chart FILE)."),
    plot: Path = typer.Option(None, "--plot", help="Draw Kx–J with the data points to a PNG."),
    output: OutputFormat = format_option(),
) -> None:
    """Fit the chart polynomial (Eqs. 3.10/4.22) with Θ² and AR³ scaling (Eq. 2.22)."""
    from sim.ident.chartfit import fit_chart, read_chart_data
    from sim.plots.chart import plot_chart

    data = read_chart_data(data_file)
    result = fit_chart(data, degree, theta_ref, theta_exponent, aspect_ratio_ref,
                       aspect_ratio_exponent, name)
    for assumption in result.assumptions:
        note(f"assumed: {assumption}")
    if out is not None:
        from sim.core.resultfile import write_atomic

        write_atomic(out, result.toml())
    if plot is not None:
        plot_chart([result.chart], plot, theta_ref, (min(-0.5, float(data.j.min()) - 0.25),
                                                     max(1.0, float(data.j.max()) + 0.25)),
                   data=data, fitted=result)
    payload = result.to_dict()
    if output is OutputFormat.json:
        payload.update({k: str(v) for k, v in (("out", out), ("plot", plot)) if v is not None})
        print_json(payload)
        return
    powers = [f"J^{p}" for p in range(degree, -1, -1)]
    rows = [["Kx", *result.kx.coefficients, result.kx.r2, result.kx.rms]]
    if result.ky is not None:
        rows.append(["Ky (right)", *result.ky.coefficients, result.ky.r2, result.ky.rms])
    print_table(f"Chart fit of {data_file} ({len(data.j)} rows)", ["", *powers, "R²", "rms"],
                rows, caption=result.chart.source)
    residual_rows = []
    for i in range(len(data.j)):
        row = [i + 2, float(data.j[i]), float(data.kx[i]), float(result.kx.residuals[i])]
        if result.ky is not None:
            row += [float(data.ky[i]), float(result.ky.residuals[i])]
        residual_rows.append(row)
    columns = ["row", "J", "Kx", "Kx residual"] + (["Ky", "Ky residual"] if result.ky else [])
    print_table("Residuals (data − fit)", columns, residual_rows)
    for label, path in (("chart", out), ("plot", plot)):
        if path is not None:
            note(f"{label} written to {path}")
