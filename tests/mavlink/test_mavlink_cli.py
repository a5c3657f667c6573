"""``squidctl mavlink serve``: bad input is one line with exit code 2; the real console script
serves a pymavlink ground station on 127.0.0.1."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from tests.support.ground import Client, mavutil
from tests.support.net import free_tcp_port as _closed_tcp_port  # nothing listens on it
from tests.support.net import free_udp_port

pytestmark = pytest.mark.slow  # starts mavlink serve's console script (tests/conftest.py)


@pytest.mark.parametrize("args, words", [
    (["--gcs", "udp:127.0.0.1:14550"], "malformed --gcs"),
    (["--gcs", "udpout:127.0.0.1:99999"], "port must be"),
    (["--gcs", "tcpin:127.0.0.1:port"], "port must be"),
    (["--home", "34.8"], "malformed --home"),
    (["--home", "95,135"], "out of range"),
    (["--target", "bogus"], "malformed target"),
    (["--duration", "-1"], "--duration"),
    (["--rate", "30"], "must divide the model rate"),
    (["--rate", "400"], "must divide the model rate"),
])
def test_bad_input_is_one_line_exit_2(cli, args, words):
    result = cli("mavlink", "serve", *args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and lines[0].startswith("squidctl: error:")


def test_unreachable_vehicle_is_one_line_exit_2(cli):
    result = cli("mavlink", "serve", "--target", f"socket://127.0.0.1:{_closed_tcp_port()}",
                 "--duration", "1")
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "refused" in lines[0]


def test_help_does_not_load_pymavlink():
    code = ("import sys\nfrom squidctl.cli import main\n"
            "try:\n    main(['mavlink', 'serve', '--help'])\nexcept SystemExit:\n    pass\n"
            "assert 'pymavlink' not in sys.modules and 'numpy' not in sys.modules\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    assert "--gcs" in done.stdout


@pytest.mark.skipif(shutil.which("squidctl") is None, reason="console script not installed")
def test_console_script_serves_a_ground_station():
    mu = mavutil()
    port = free_udp_port()
    client = Client(port)
    proc = subprocess.Popen([shutil.which("squidctl"), "mavlink", "serve", "--target", "sim",
                             "--gcs", f"udpout:127.0.0.1:{port}", "--duration", "4",
                             "--format", "json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        hb = client.wait("HEARTBEAT", 15.0)  # includes the interpreter and model start-up
        assert hb.type == mu.mavlink.MAV_TYPE_SUBMARINE and mu.mode_string_v10(hb) == "MANUAL"
        assert client.arm().result == 0
        client.drive(1.0, x=1000)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=5)
        client.close()
    assert proc.returncode == 0, err
    summary = json.loads(out)
    assert summary["manual_controls"] >= 5 and "Armed" in summary["events"]
    assert 0.9 < summary["realtime_factor"] < 1.1
    assert "serving sim as MAVLink system 1" in err
