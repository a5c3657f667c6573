"""Errors the libraries raise; the CLI turns :class:`InputError` into one line and exit code 2."""


class SquidError(Exception):
    """Base class of every error squidctl's libraries raise on purpose."""


class InputError(SquidError, ValueError):
    """The user asked for something that cannot be done (bad value, bad file, bad name)."""


class NoEquilibriumError(InputError):
    """The fin chart never balances the drag: there is no steady speed to brake from."""


class SquidWarning(UserWarning):
    """A legal but odd input, or a result to read with care; the CLI shows it as one line."""
