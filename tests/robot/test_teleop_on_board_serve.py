"""The operator's terminal on the robot side: ``squidctl teleop --target`` drives ``board
serve`` (sim servo driver, no sensors).  The board has its own clock and measures no state, so
the key script is paced to the wall clock and the screen/summary say the state is NOT
MEASURED rather than showing zeros as if measured; the servo targets wave while armed and are
back at neutral when the session ends."""

from __future__ import annotations

import json

import numpy as np


def test_teleop_drives_board_serve_and_says_the_state_is_not_measured(cli, tmp_path):
    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.links.board_server import SessionServerLink

    link = SessionServerLink("127.0.0.1", 0)
    driver = SimDriver(Calibration.default())
    runtime = BoardRuntime(link, driver, rate_hz=50.0).start()
    seen = []
    write = driver.write

    def spy(outputs):  # every update the servos were sent, at the driver
        seen.append(np.array(outputs, dtype=float))
        return write(outputs)

    driver.write = spy
    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n0 w\n0 w\n0 w\n0 w\n")
    try:
        result = cli("teleop", "--keys", str(keys), "--duration", "3", "--target", link.url,
                     "--format", "json")
    finally:
        runtime.stop()
        link.close()
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert "NOT MEASURED" in summary["link"] and summary["safe_stop"].startswith("confirmed")
    assert 2.5 < summary["wall_time_s"] < 8.0  # paced: the board keeps its own clock
    rays = np.array(seen)[:, :34]
    assert np.abs(rays - 1500.0).max() > 300.0  # 45° at 10 µs/deg: the fins waved
    assert np.abs(rays[-1] - 1500.0).max() < 1.0  # and ended flat


def test_teleop_failsafe_params_on_board_serve_without_sensors(cli, tmp_path):
    """``teleop --failsafe-params`` against ``board serve`` (sim servo driver, no sensors): the
    file's settings load, and a board that reports no battery and no leak detector arms and
    swims -- its unknown inputs trigger no failsafe (nothing is invented) -- and ends flat."""
    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.links.board_server import SessionServerLink

    link = SessionServerLink("127.0.0.1", 0)
    driver = SimDriver(Calibration.default())
    runtime = BoardRuntime(link, driver, rate_hz=50.0).start()
    params = tmp_path / "tank.param"
    params.write_text("BATT_LOW_VOLT,7.5\nBATT_FS_LOW_ACT,2\nFS_LEAK_ENABLE,2\n")
    keys = tmp_path / "k.txt"
    keys.write_text("0 m\n0 w\n0 w\n")
    try:
        result = cli("teleop", "--keys", str(keys), "--duration", "2", "--target", link.url,
                     "--failsafe-params", str(params), "--format", "json")
    finally:
        runtime.stop()
        link.close()
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["failsafes"] == [], summary["failsafes"]
    assert not any(str(e).startswith("PreArm:") for e in summary.get("events", [])), summary
    rays = np.array([o for _, o in driver.history])[:, :34]
    assert np.abs(rays - 1500.0).max() > 200.0  # armed and swimming
    assert np.all(driver.last[:34] == 1500.0)  # ended flat
