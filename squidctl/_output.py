"""Shared rendering for every command: rich tables for people, JSON for programs.

Kept import-light: rich is loaded only when something is printed, so ``squidctl --help``
stays fast.
"""

from __future__ import annotations

import json
import math
import sys
from enum import StrEnum
from typing import Any


class OutputFormat(StrEnum):
    table = "table"
    json = "json"


def _clean(value: Any) -> Any:
    """JSON cannot carry NaN or inf; a figure we could not compute is null, never NaN."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "tolist"):  # numpy scalars and arrays
        return _clean(value.tolist())
    return value


def print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(_clean(data), indent=2, ensure_ascii=False) + "\n")


def console(stderr: bool = False):
    import os

    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    # Piped or captured output has no terminal width; tables would be cut at rich's default 80.
    width = None if (stream.isatty() or "COLUMNS" in os.environ) else 160
    return Console(file=stream, highlight=False, soft_wrap=False, width=width)


def print_table(title: str, columns: list[str], rows: list[list[Any]], caption: str | None = None,
                justify_numbers: bool = True) -> None:
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=escape(title), caption=escape(caption) if caption else None,
                  title_justify="left", caption_justify="left")
    for column in columns:
        table.add_column(escape(column), justify="right" if justify_numbers else "left")
    for row in rows:
        table.add_row(*[escape(fmt(v)) for v in row])
    console().print(table)


def fmt(value: Any, digits: int = 5) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "—"
        return f"{value:.{digits}g}"
    return str(value)


def note(message: str) -> None:
    """A line for the person at the terminal (stderr, so JSON on stdout stays clean)."""
    from rich.markup import escape

    console(stderr=True).print(escape(message))


class progress_bar:
    """A rich progress bar on stderr that appears with the first update, as a context manager
    yielding ``update(done, total)``.  Started lazily, so an error raised before any work
    is done prints its one line alone (no empty line left by a transient bar)."""

    def __init__(self, label: str):
        self.label = label
        self._bar = None
        self._task = None

    def update(self, done: int, total: int, description: str | None = None) -> None:
        """``description``: a line of live figures beside the bar (a solver's step, residuals)."""
        if self._bar is None:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self._bar = Progress(TextColumn("{task.description}"), BarColumn(),
                                 TextColumn("{task.completed}/{task.total}"),
                                 TimeRemainingColumn(), console=console(stderr=True),
                                 transient=True)
            self._bar.start()
            self._task = self._bar.add_task(self.label, total=total)
        self._bar.update(self._task, completed=done, total=total,
                         description=self.label if description is None else description)

    def __enter__(self):
        return self.update

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()
