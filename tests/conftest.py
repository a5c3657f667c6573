"""The pytest fixtures every test folder shares (the helpers under them: tests/support/):

* ``cli`` -- the real ``squidctl`` entry point inside typer's CliRunner;
* ``served`` -- ``mavlink serve``'s bridge on 127.0.0.1 over the in-process model, with a
  pymavlink ground station (tests.support.ground), stopped and closed after the test.

Slow tests.  The inner loop is ``pytest -m "not slow"`` (under a minute on 2 cores); CI runs
everything.  Slow are the CFD, the long physics runs (over ~2 s on one core), and every test
that starts processes or terminals or runs on the wall clock (bridges, boards, sensor-level
boards: their timing is real time, so they cost seconds and are the first to wobble under
load).

They are marked one way, ``pytest.mark.slow``, written where the tests are: on a test
(``@pytest.mark.slow  # why``), on a module (``pytestmark = pytest.mark.slow  # why``: a new
test there is slow without anyone remembering), or on a folder slow throughout, in its own
conftest.py (``pytest_collection_modifyitems = slow_folder(__file__)``: tests/cfd, and
tests/robot -- the board side's ptys, served boards and ``board serve``).  No list of paths
here: a mark moves with its test when the folders are cut into wings, where a list of paths
would go stale without a sound.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from typer.testing import CliRunner

from tests.support.ground import start_bridge, stop_bridge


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


@pytest.fixture
def served():
    """A fresh bridge and its ground station per test (``served.client``, ``served.bridge``)."""
    s = start_bridge()
    try:
        yield s
    finally:
        stop_bridge(s)
