"""The pytest fixtures every test folder shares (the helpers under them: tests/support/):

* ``cli`` -- the real ``squidctl`` entry point inside typer's CliRunner;
* ``served`` -- ``mavlink serve``'s bridge on 127.0.0.1 over the in-process model, with a
  pymavlink ground station (tests.support.ground), stopped and closed after the test.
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


# The inner loop is `pytest -m "not slow"` (under a minute); CI runs everything.  Slow are the
# CFD tests and every test that starts processes or terminals -- marked here by module, so a
# new test in one of them is slow without anyone remembering to mark it.
SLOW_MODULES = {
    "tests/mavlink/test_mavlink_cli.py", "tests/protocols/test_contract.py",
    "tests/protocols/test_transport.py", "tests/sim/test_brake_on_vehicle.py",
    "tests/teleop/test_teleop_pty.py", "tests/test_bad_inputs.py",
    "tests/test_result_files.py", "tests/mavlink/test_mavlink_links.py",
    "tests/mavlink/test_mavlink_bridge.py", "tests/protocols/test_fuzz.py",
    "tests/mavlink/test_mavlink_modes.py", "tests/sim/test_sweep_dask.py",
    "tests/sim/test_scenario_on_vehicle.py", "tests/protocols/test_link_state.py",
}
SLOW_FOLDERS = ("tests/cfd/", "tests/robot/")


def pytest_collection_modifyitems(config, items):
    from pathlib import Path

    root = Path(config.rootpath)
    for item in items:
        where = Path(item.fspath).resolve().relative_to(root).as_posix()
        if where in SLOW_MODULES or where.startswith(SLOW_FOLDERS):
            item.add_marker(pytest.mark.slow)
