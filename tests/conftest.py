"""Shared test helpers: run the real ``squidctl`` entry point inside typer's CliRunner."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from typer.testing import CliRunner


@dataclass
class CliResult:
    exit_code: int
    stdout: str
    stderr: str


def run_cli(*args: str) -> CliResult:
    """Invoke ``squidctl.cli.main`` exactly as the console script does, capturing its streams.

    The entry point (not the bare typer app) is what turns errors into one line with exit
    code 2, so that is what the tests drive."""
    import sys

    from squidctl.cli import main

    runner = CliRunner()
    with runner.isolation() as streams:
        code = 0
        try:
            main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        sys.stdout.flush()
        sys.stderr.flush()
        out, err = streams[0], streams[1]
        stdout = out.getvalue().decode()
        stderr = err.getvalue().decode() if err is not None else ""
    return CliResult(code, stdout, stderr)


@pytest.fixture
def cli():
    return run_cli
