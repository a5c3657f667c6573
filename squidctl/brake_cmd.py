"""``squidctl brake``: the braking tests of Chapter 3."""

import typer

app = typer.Typer(no_args_is_help=True)
