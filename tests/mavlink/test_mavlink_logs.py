"""``mavlink serve --tlog FILE``: the stream both ways as pymavlink's telemetry log, read back
by pymavlink's own ``mavlogdump.py`` (the reader MAVExplorer and the field use)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import pytest

from protocols.ground.tlog import TlogWriter
from tests.support.ground import mavutil, start_bridge, stop_bridge
from tests.support.net import free_udp_port

pytestmark = pytest.mark.slow  # bridges on the wall clock, mavlink serve's console script (tests/conftest.py)


def test_the_bridge_logs_both_directions_and_mavlogdump_reads_it(tmp_path):
    path = tmp_path / "run.tlog"
    served = start_bridge(tlog=TlogWriter(path))
    try:
        c = served.client
        t0 = time.time()
        c.drive(1.5, x=300)
        assert c.arm().result == 0
        c.drive(1.0, x=300)
    finally:
        stop_bridge(served)  # closes the log: renamed from run.tlog.partial
    assert path.exists() and not (tmp_path / "run.tlog.partial").exists()
    mu = mavutil()
    log = mu.mavlink_connection(str(path))
    counts: dict[str, int] = {}
    stamps = []
    while (msg := log.recv_match()) is not None:
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
        stamps.append(msg._timestamp)
    assert counts["HEARTBEAT"] >= 4 and counts["ATTITUDE"] >= 20  # ours and the station's
    assert counts["MANUAL_CONTROL"] >= 20 and counts["COMMAND_LONG"] >= 1  # what came in
    assert counts["COMMAND_ACK"] >= 1
    assert t0 - 5 < stamps[0] <= stamps[-1] < time.time() + 1 and stamps == sorted(stamps)
    dump = shutil.which("mavlogdump.py") or str(__import__("pathlib").Path(sys.executable)
                                                 .with_name("mavlogdump.py"))
    if not __import__("os").path.exists(dump):
        pytest.skip("pymavlink's mavlogdump.py is not installed")
    done = subprocess.run([sys.executable, dump, "--types", "COMMAND_ACK", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "COMMAND_ACK" in done.stdout and "command : 400" in done.stdout


def test_mavlink_serve_cli_writes_the_tlog(tmp_path):
    path = tmp_path / "cli.tlog"
    port = free_udp_port()
    done = subprocess.run([sys.executable, "-m", "squidctl", "mavlink", "serve", "--target", "sim",
                           "--gcs", f"udpout:127.0.0.1:{port}", "--duration", "2",
                           "--tlog", str(path), "--format", "json"],
                          capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, done.stderr
    log = mavutil().mavlink_connection(str(path))
    types = set()
    while (msg := log.recv_match()) is not None:
        types.add(msg.get_type())
    assert {"HEARTBEAT", "SYS_STATUS", "ATTITUDE"} <= types
