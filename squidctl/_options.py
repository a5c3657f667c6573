"""The options every group shares, defined once: the same name, metavar and help for the same
thing in every command (``--params``, ``--chart``, ``--target``, ``--baud``, ``--key``,
``--format``, ``--current``).  Import-light: typer only."""

from __future__ import annotations

import typer

from ._output import OutputFormat

TARGETS = ("sim (in-process model), loop:// (an in-process board emulator) or a board URL: "
           "socket://HOST:PORT (Model-4's XPort, an emulator), /dev/ttyUSB0, COM3, "
           "rfc2217://HOST:PORT")


def params_option(what: str = "Parameter TOML file (default: the model4 preset)."):
    return typer.Option(None, "--params", metavar="FILE.toml", help=what)


def chart_option(default: str | None = "ch4"):
    return typer.Option(default, "--chart", metavar="ch4|ch3|FILE.toml",
                        help="Fin chart: ch4 (default), ch3 or a chart TOML file "
                             "(`squidctl chart fit --out`).")


def target_option(default, what: str = "", targets: str = TARGETS, short: bool = False):
    names = ("--target", "-t") if short else ("--target",)
    return typer.Option(default, *names, metavar="URL",
                        help=(what + " " if what else "") + targets + ".")


def baud_option(what: str = "Serial baud rate of a device target (ignored on TCP)."):
    return typer.Option(115200, "--baud", metavar="BAUD", help=what)


def key_option():
    return typer.Option(None, "--key", metavar="FILE",
                        help="MAVLink 2 signing key file (32 bytes or 64 hex digits).")


def current_option(what: str = ""):
    return typer.Option(None, "--current", metavar="VX,VY[,VZ]",
                        help="A constant ocean current [m/s] in the earth frame the run starts "
                             "in: X along the vehicle's heading at the start, Y to its port "
                             "side, Z up; e.g. 0.05,0,0 flows the way it faces (at most 3 m/s)"
                             + (f" ({what})" if what else "") + ".")


def format_option(what: str = "Output: a table to read (default) or JSON for programs, on "
                              "stdout.", default=OutputFormat.table,
                  metavar: str = "table|json"):
    return typer.Option(default, "--format", metavar=metavar, help=what)
