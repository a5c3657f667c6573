"""The ``squidctl`` entry point: one typer sub-app per command group.

Each group lives in its own module and is registered in ``SUBAPPS``; a module imports only
typer at import time (the libraries are imported inside the commands), so ``squidctl --help``
never loads numba, scipy or pymavlink.

Errors: :class:`sim.core.errors.InputError` from a library and typer's own usage errors become one
line on stderr and exit code 2, with no traceback; any other :class:`sim.core.errors.SquidError` (a
run that failed by itself, such as a diverging CFD run) one line and exit code 1.
"""

from __future__ import annotations

import importlib
import sys

import typer

from . import __version__

# (module under squidctl/, attribute holding the typer app, command name, help)
SUBAPPS: list[tuple[str, str, str, str]] = [
    ("params_cmd", "app", "params", "Vehicle parameter sets"),
    ("fin_cmd", "app", "fin", "Fin-ray kinematics (Eqs. 3.1, 3.2, 4.20)"),
    ("brake_cmd", "app", "brake", "Braking tests of Chapter 3"),
    ("teleop_cmd", "app", "teleop", "Real-time operator mode in the terminal (§4.4.5)."),
    ("sim_cmd", "app", "sim", "6-DOF maneuvering simulator (Chapter 4)"),
    ("chart_cmd", "app", "chart", "Fin open charts (Kx–J)"),
    ("board_cmd", "app", "board", "Model-4's servo board"),
    ("mavlink_cmd", "app", "mavlink", "MAVLink face for ground stations (QGroundControl, MAVProxy)"),
    ("cfd_cmd", "app", "cfd", "Navier–Stokes CFD of the flat plate and undulating fins (Chapter 2)"),
]


def _group_help(sub_app: typer.Typer, what: str) -> str:
    """The group's one-liner with its commands, read from the group itself (a list written
    by hand went stale: board lacked disarm, stop, servo-test, calibrate)."""
    names = [c.name or c.callback.__name__.replace("_", "-") for c in sub_app.registered_commands]
    return f"{what}: {', '.join(names)}." if names else what


app = typer.Typer(
    name="squidctl",
    help="Simulator, braking tests, CFD and board control for the Model-4 squid robot.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Plain help: typer's rich help formatter imports rich.markdown and markdown-it (~0.1 s),
    # which would put `squidctl --help` over its 0.3 s budget.
    rich_markup_mode=None,
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"squidctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version."
    ),
) -> None:
    """Simulator, braking tests, CFD and board control for the Model-4 squid robot."""


for _module, _attr, _name, _what in SUBAPPS:
    _sub = getattr(importlib.import_module(f".{_module}", __package__), _attr)
    _help = _group_help(_sub, _what)
    app.add_typer(_sub, name=_name, help=_help, short_help=_help)


def _tidy_help(command) -> None:
    """Every command's one-liner is its docstring's first paragraph, whole (click would cut it
    at 45 characters or at the first ". ", as in "Eqs."), and help shows no markdown
    backticks (rich markup is off, so they would print raw)."""
    if command.help:
        command.help = command.help.replace("`", "")
        if not command.short_help:
            command.short_help = " ".join(command.help.strip().split("\n\n")[0].split())
    if hasattr(command, "commands") and not command.commands:  # teleop: a group of none
        command.subcommand_metavar = ""
    for sub in getattr(command, "commands", {}).values():
        _tidy_help(sub)
    for param in command.params:
        if getattr(param, "help", None):
            param.help = param.help.replace("`", "")
        _plain_metavar(param)


# what a repeated option's values are, for people (typer would print <list[float]>)
_ELEMENT_WORDS = {"float": "NUMBER", "int": "INTEGER", "str": "TEXT", "Path": "FILE"}


def _plain_metavar(param) -> None:
    """A metavar a person reads: an argument by its upper-case name (``SCENARIO_FILE``, not
    ``{scenario_file}`` and ``<path>``), a repeatable option by what one value is
    (``NUMBER``, not ``<list[float]>``)."""
    if not hasattr(param, "bare_type"):
        return
    if param.param_type_name == "argument":
        if param.metavar is None:
            param.metavar = param.name.upper() + ("..." if param.nargs != 1 else "")
        usage = param.metavar if param.required else f"[{param.metavar}]"
        # typer would write {scenario_file} in the usage line and <path> beside the name
        param._usage_display_name = lambda: usage
        param.display_type_rich = lambda ctx: None
        return
    bare = param.bare_type()
    if param.metavar is None and bare.startswith("list["):
        param.metavar = _ELEMENT_WORDS.get(bare[5:-1], bare[5:-1].upper())


def _one_line(message: str) -> str:
    return " ".join(str(message).split())


# typer's validation speaks pydantic ("Input should be a valid number, unable to parse string
# as a number"); say it as a person would
_PLAIN_WORDS = (
    ("Input should be a valid number, unable to parse string as a number", "not a number"),
    ("Input should be a valid integer, unable to parse string as an integer", "not an integer"),
    ("Input should be a valid integer", "not an integer"),
    ("Input should be a valid number", "not a number"),
    ("Input should be a valid boolean", "not yes/no (true, false, 1, 0)"),
)


def _plain(message: str) -> str:
    for pydantic, plain in _PLAIN_WORDS:
        message = message.replace(pydantic, plain)
    return message


def _warnings_as_lines() -> None:
    """A library's :class:`sim.core.errors.SquidWarning` (a legal but odd value, a chart used outside
    its fitted range) is one line on stderr, like an error, and each is said once."""
    import warnings

    from sim.core.errors import SquidWarning

    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, SquidWarning):
            sys.stderr.write(f"squidctl: warning: {_one_line(message)}\n")
        else:
            shown(message, category, filename, lineno, file, line)

    warnings.showwarning = show
    warnings.simplefilter("default", SquidWarning)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry: run the app, turning every expected error into one line, exit 2."""
    from sim.core.errors import InputError, SquidError  # light: no numpy

    _warnings_as_lines()
    command = typer.main.get_command(app)
    _tidy_help(command)
    try:
        rc = command.main(args=argv, prog_name="squidctl", standalone_mode=False)
        sys.stdout.flush()  # a full or closed stdout fails here, inside the handlers below
    except InputError as exc:
        sys.stderr.write(f"squidctl: error: {_one_line(exc)}\n")
        sys.exit(2)
    except SquidError as exc:  # a run that failed on its own (e.g. a diverging CFD run)
        sys.stderr.write(f"squidctl: failed: {_one_line(exc)}\n")
        sys.exit(1)
    except typer.Abort:
        sys.stderr.write(f"squidctl: aborted{_left_behind()}\n")
        sys.exit(130)
    except typer.TyperException as exc:  # typer's usage errors (bad option, missing argument)
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `squidctl` or `squidctl GROUP`
            sys.stdout.write(exc.ctx.get_help() + "\n")
            sys.exit(0)
        message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        sys.stderr.write(f"squidctl: error: {_plain(_one_line(message))}\n")
        sys.exit(getattr(exc, "exit_code", 2) or 2)
    except BrokenPipeError:  # `squidctl ... | head`: the reader left; nothing to say
        _silence_stdout()
        sys.exit(1)
    except (FileNotFoundError, FileExistsError, PermissionError, IsADirectoryError,
            NotADirectoryError) as exc:
        # a path the user gave that cannot be read or written: bad input, one line
        where = f": {exc.filename}" if exc.filename else ""
        sys.stderr.write(f"squidctl: error: {_one_line(exc.strerror or exc)}{where}\n")
        sys.exit(2)
    except OSError as exc:  # stdout on a full disk or /dev/full, an I/O error
        import errno

        # result files name themselves (sim.core.resultfile); a full disk without a name is stdout
        full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
        where = exc.filename or ("standard output" if full else None)
        _silence_stdout()
        words = _one_line(exc.strerror or exc)
        sys.stderr.write(f"squidctl: failed: cannot write {where}: {words}\n" if where
                         else f"squidctl: failed: {words}\n")
        sys.exit(1)
    except MemoryError:  # a last line of defence: every size a user gives is checked first
        sys.stderr.write("squidctl: failed: out of memory (a smaller run, sweep or grid fits)\n")
        sys.exit(1)
    except RecursionError:  # a structure nested beyond reason in some input
        sys.stderr.write("squidctl: error: an input is nested too deeply to read\n")
        sys.exit(2)
    if rc == 130:  # typer turns Ctrl-C into a silent exit code 130
        sys.stderr.write(f"squidctl: aborted (interrupted){_left_behind()}\n")
    sys.exit(rc if isinstance(rc, int) else 0)


def _left_behind() -> str:
    """The incomplete result files this run leaves (only those that exist)."""
    if "sim.core.resultfile" not in sys.modules:
        return ""
    left = sys.modules["sim.core.resultfile"].left_partial()
    if not left:
        return ""
    return ("; left incomplete: " + ", ".join(str(p) for p in left)
            + " (an earlier complete file of the same name is untouched)")


def _silence_stdout() -> None:
    """Point standard output at /dev/null once it has failed, so the interpreter's own flush
    at exit does not print a second error (Python's documented recipe for a closed pipe)."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass
