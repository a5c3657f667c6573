"""`squidctl brake --target`: the model's command schedule run on a vehicle.

The in-process 6-DOF vehicle and the board emulator over TCP (another process) must give
the stopping distances of the 1-DOF model: the 6-DOF surge/yaw equations reduce to it, so the
only differences are float32 on the wire and the whole-step end of the brake (< 0.01%)."""

import json
import shutil
import subprocess

import pytest

pytestmark = pytest.mark.slow  # starts board emulate (tests/conftest.py)


def _rows(result):
    assert result.exit_code == 0, result.stderr
    return {r["brake_freq_hz"]: r for r in json.loads(result.stdout)["rows"]}


def test_in_process_vehicle_matches_the_model(cli):
    rows = _rows(cli("brake", "translational", "--target", "sim", "--format", "json"))
    for f, row in rows.items():
        assert row["distance_cm"] == pytest.approx(row["model_distance_cm"], rel=1e-3), f
        assert row["stop_time_s"] == pytest.approx(row["model_stop_time_s"], rel=1e-3), f
        assert abs(row["distance_dev_pct"]) < 1.0  # and so still Table 3.1


def test_emulator_over_tcp_matches_target_sim(cli):
    exe = shutil.which("squidctl")
    if exe is None:
        pytest.skip("the squidctl console script is not installed")
    emulator = subprocess.Popen([exe, "board", "emulate", "--listen", "socket://127.0.0.1:0",
                                 "--duration", "120"], stdout=subprocess.PIPE, text=True)
    try:
        url = emulator.stdout.readline().strip()
        assert url.startswith("socket://127.0.0.1:")
        board = _rows(cli("brake", "translational", "--target", url, "--brake-freq", "0.5,2",
                          "--format", "json"))
        turn = _rows(cli("brake", "rotational", "--target", url, "--brake-freq", "1",
                         "--format", "json"))
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)
    sim = _rows(cli("brake", "translational", "--target", "sim", "--brake-freq", "0.5,2",
                    "--format", "json"))
    for f in (0.5, 2.0):
        # the whole row on a failure: a rare 1137.5 m (2 of ~6 fresh-clone CI runs, never
        # warm) is not understood yet -- what the row says is the next clue
        assert board[f]["distance_cm"] == pytest.approx(sim[f]["distance_cm"], rel=0.02), \
            (board[f], sim[f])
        assert board[f]["stop_time_s"] == pytest.approx(sim[f]["stop_time_s"], rel=0.02), \
            (board[f], sim[f])
    assert turn[1.0]["stop_time_s"] == pytest.approx(turn[1.0]["model_stop_time_s"], rel=0.02)


def test_unreachable_target_is_one_line(cli):
    result = cli("brake", "translational", "--target", "socket://127.0.0.1:1")
    assert result.exit_code == 2 and "refused" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
