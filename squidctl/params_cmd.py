"""``squidctl params``: show and export vehicle parameter sets."""

from __future__ import annotations

import sys
from enum import StrEnum
from pathlib import Path

import typer

from ._options import format_option, params_option
from ._output import OutputFormat, print_json, print_table

app = typer.Typer(no_args_is_help=True)


class ParamsFormat(StrEnum):
    table = "table"
    json = "json"
    toml = "toml"


PresetOpt = typer.Option("model4", "--preset", help="Built-in parameter set.")
ParamsFileOpt = params_option("Parameter TOML file (overrides --preset).")


@app.command("show")
def show(
    preset: str = PresetOpt,
    params_file: Path = ParamsFileOpt,
    output: ParamsFormat = format_option("table, json or toml.", ParamsFormat.table,
                                         "table|json|toml"),
) -> None:
    """Every coefficient with its value, unit and source (and the [control] table)."""
    from sim.model.params import dumps_control_toml, dumps_toml, load_control_gains, resolve_params

    params = resolve_params(params_file, preset)
    gains = load_control_gains(params_file)
    if output is ParamsFormat.json:
        print_json({**params.to_dict(), "control": gains.to_dict()})
    elif output is ParamsFormat.toml:
        sys.stdout.write(dumps_toml(params) + dumps_control_toml(gains))
    else:
        rows = [[c.spec.section, c.name, c.value, c.unit, c.source] for c in params.coefficients()]
        rows += [["control", c.name, c.value, c.unit, c.source] for c in gains.coefficients()]
        print_table(f"Vehicle parameters: {params.preset}"
                    + (f" + {params_file}" if params_file else ""),
                    ["section", "name", "value", "unit", "source"], rows, justify_numbers=False)


class ExportFormat(StrEnum):
    toml = "toml"
    qgc = "qgc"
    mp = "mp"


@app.command("export")
def export(
    preset: str = PresetOpt,
    params_file: Path = ParamsFileOpt,
    output: ExportFormat = format_option(
        "toml (the vehicle set, [control] included), qgc (QGroundControl .params) or mp "
        "(Mission Planner .param): the parameters mavlink serve gives a ground station, "
        "its settings at their defaults.", ExportFormat.toml, "toml|qgc|mp"),
    system_id: int = typer.Option(1, "--system-id", help="Vehicle id in a qgc file."),
) -> None:
    """Write the set to stdout (``squidctl params export > my.toml``; ``--format qgc >
    model4.params`` for ``mavlink serve --params model4.params``)."""
    from sim.model.params import dumps_control_toml, dumps_toml, load_control_gains, resolve_params

    params = resolve_params(params_file, preset)
    if output is ExportFormat.toml:
        sys.stdout.write(dumps_toml(params) + dumps_control_toml(load_control_gains(params_file)))
        return
    from protocols.ground.gcs_params import DefaultSettings, ParamTable, dumps_mp, dumps_qgc
    from sim.core.errors import InputError

    from . import __version__

    if not 1 <= system_id <= 255:
        raise InputError(f"--system-id must be 1-255, got {system_id}")
    table = ParamTable(params, DefaultSettings(params))
    sys.stdout.write(dumps_qgc(table, system_id, 1, __version__) if output is ExportFormat.qgc
                     else dumps_mp(table))


@app.command("presets")
def presets(output: OutputFormat = format_option()) -> None:
    """List the built-in parameter sets."""
    from sim.model.params import preset_names

    if output is OutputFormat.json:
        print_json({"presets": preset_names()})
        return
    for name in preset_names():
        typer.echo(name)
