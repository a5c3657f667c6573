"""Errors the libraries raise; the CLI turns :class:`InputError` into one line and exit code 2."""


class SquidError(Exception):
    """Base class of every error squidctl's libraries raise on purpose."""


class InputError(SquidError, ValueError):
    """The user asked for something that cannot be done (bad value, bad file, bad name)."""


class NoEquilibriumError(InputError):
    """The fin chart never balances the drag: there is no steady speed to brake from."""


def read_toml(path, what: str) -> dict:
    """Parse a TOML file; every failure is one InputError naming the file.

    ``what`` says which kind of file was expected ("parameter file", "scenario file", ...)."""
    import tomllib
    from pathlib import Path

    from .resultfile import read_text

    text = read_text(Path(path), what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: malformed TOML ({exc})") from None
    except RecursionError:  # tomllib recurses per nested array or inline table
        raise InputError(f"{path}: malformed TOML (arrays or tables nested too deeply)") from None


class SquidWarning(UserWarning):
    """A legal but odd input, or a result to read with care; the CLI shows it as one line."""
