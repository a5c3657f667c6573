"""Parameter files QGC and Mission Planner load: ``params export --format qgc|mp`` writes
the parameters the bridge serves; ``mavlink serve --params FILE.params|.param`` sets each as
a PARAM_SET would; export -> load -> a pymavlink station reads the same values."""

from __future__ import annotations

import time

import pytest

from protocols.ground.gcs_params import apply_param_file, read_param_file
from tests.support.ground import start_bridge, stop_bridge
from tests.support.net import free_udp_port

pytestmark = pytest.mark.slow  # bridges on the wall clock (tests/conftest.py)


def _read_all(client, count, timeout=4.0):
    client.conn.mav.param_request_list_send(1, 1)
    got = {}
    deadline = time.monotonic() + timeout
    while len(got) < count and time.monotonic() < deadline:
        msg = client.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        if msg is not None:
            got[msg.param_id] = (msg.param_value, msg.param_type)
    return got


@pytest.mark.parametrize("fmt, suffix", [("qgc", ".params"), ("mp", ".param")])
def test_export_load_and_the_station_reads_the_same_values(cli, tmp_path, fmt, suffix):
    result = cli("params", "export", "--format", fmt)
    assert result.exit_code == 0, result.stderr
    text = result.stdout
    if fmt == "qgc":
        assert text.startswith("# Onboard parameters for Vehicle 1\n")
        assert "\n1\t1\tFS_PILOT_TIMEOUT\t3\t9\n" in text
        assert "\n1\t1\tFS_PILOT_INPUT\t1\t6\n" in text
        edited = text.replace("\tFS_PILOT_TIMEOUT\t3\t", "\tFS_PILOT_TIMEOUT\t2.5\t")
    else:
        assert "FS_PILOT_TIMEOUT,3\n" in text
        edited = text.replace("FS_PILOT_TIMEOUT,3\n", "FS_PILOT_TIMEOUT,2.5\n")
    path = tmp_path / f"model4{suffix}"
    path.write_text(edited)
    exported = {name: value for _, name, value in read_param_file(path)}
    served = start_bridge()
    try:
        assert apply_param_file(served.bridge.param_table, path) == len(exported) == 59
        got = _read_all(served.client, len(exported))
        assert set(got) == set(exported)
        for name, value in exported.items():
            assert got[name][0] == pytest.approx(value, rel=1e-6, abs=1e-9), name
        assert got["FS_PILOT_TIMEOUT"][0] == 2.5
        assert served.bridge.failsafe.pilot_timeout_s == 2.5
    finally:
        stop_bridge(served)


@pytest.mark.parametrize("suffix, line, words", [
    (".params", "1\t1\tFS_PILOT_INPUT\t7\t6", "FS_PILOT_INPUT must be in 0..2"),
    (".params", "1\t1\tNO_SUCH_PARAM\t1\t9", "unknown parameter NO_SUCH_PARAM"),
    (".params", "1\t1\tFS_PILOT_INPUT\t1", "5 fields"),
    (".param", "FS_GCS_TIMEOUT,fast", "'fast' is not a number"),
    (".param", "FIN_RAYS,12", "FIN_RAYS is fixed"),
])
def test_mavlink_serve_refuses_a_bad_entry_naming_file_and_line(cli, tmp_path, suffix, line,
                                                                words):
    path = tmp_path / f"bad{suffix}"
    path.write_text("# a ground station's file\n\n" + line + "\n")
    result = cli("mavlink", "serve", "--params", str(path), "--gcs",
                 f"udpout:127.0.0.1:{free_udp_port()}", "--duration", "0.5")
    assert result.exit_code == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{path}:3" in lines[0] and words in lines[0], lines
