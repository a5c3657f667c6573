"""A ground station flying the robot side: pymavlink as QGroundControl would, through
``mavlink serve``'s bridge, to ``board serve`` with the sim servo driver -- the servo
targets wave while it drives and return to neutral when it disarms."""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager

import numpy as np

from tests.support.ground import Client
from tests.support.net import free_udp_port


@contextmanager
def _station_on_board_serve():
    """(runtime, driver, client): ``board serve``'s runtime on the sim servo driver, ``mavlink
    serve``'s bridge on it, and a pymavlink ground station on 127.0.0.1; all closed after."""
    from protocols.board.runtime import BoardRuntime
    from protocols.board.servos.calibration import Calibration
    from protocols.board.servos.sim import SimDriver
    from protocols.client.vehicle import connect
    from protocols.ground.gcs_bridge import GcsBridge, GcsLink
    from protocols.links.board_server import SessionServerLink

    link = SessionServerLink("127.0.0.1", 0)
    driver = SimDriver(Calibration.default())
    runtime = BoardRuntime(link, driver, rate_hz=50.0).start()
    port = free_udp_port()
    client = Client(port)
    bridge = GcsBridge(connect(link.url), GcsLink(f"udpout:127.0.0.1:{port}"))
    thread = threading.Thread(target=bridge.serve, kwargs={"duration_s": 30.0}, daemon=True)
    thread.start()
    try:
        client.wait("HEARTBEAT", 5.0)
        yield runtime, driver, client
    finally:
        bridge.stop()
        thread.join(5)
        bridge.close()
        bridge.vehicle.close()
        client.close()
        runtime.stop()
        link.close()


def test_a_ground_station_drives_board_serve_through_the_bridge():
    with _station_on_board_serve() as (runtime, driver, client):
        assert runtime.core.armed is False  # nothing armed it yet
        assert client.arm().result == 0
        client.drive(2.0, x=1000)  # full ahead on the stick
        with runtime.sink._lock:
            waving = np.array([o for _, o in list(driver.history)[-50:]])
        assert runtime.core.armed and np.abs(waving[:, :34] - 1500.0).max() > 200.0  # > 20°
        client.conn.mav.command_long_send(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)  # disarm
        client.wait("COMMAND_ACK", 2.0, lambda m: m.command == 400)
        time.sleep(0.5)
        assert not runtime.core.armed
        assert np.all(driver.last == 1500.0)  # flat fins at the servos


def test_a_ground_stations_fin_wave_reaches_board_serve_and_stops_with_it():
    """Our SQUID_FIN_WAVE from the station (the direct fin command a plan is flown with):
    ignored while disarmed -- the servos stay at neutral --, waving once armed in MANUAL, and
    back at neutral one FS_PILOT_TIMEOUT after the station stops sending, still armed (the
    pilot-input failsafe's neutral), on ``board serve`` with the sim servo driver."""
    from protocols.wire.dialect import load

    dialect = load()
    wave = (1.0, 40.0, 0.0, 1.0, 1.0, 40.0, 0.0, 1.0)
    with _station_on_board_serve() as (runtime, driver, client):

        def send_waves(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                client.conn.mav.send(dialect.MAVLink_squid_fin_wave_message(1, 1, *wave))
                client.heartbeat()
                time.sleep(0.05)
                client.pump()

        def recent_outputs() -> np.ndarray:
            with runtime.sink._lock:
                return np.array([o for _, o in list(driver.history)[-25:]])

        client.conn.mav.param_set_send(1, 1, b"FS_PILOT_TIMEOUT", 0.5, 9)
        client.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "FS_PILOT_TIMEOUT")
        send_waves(1.0)  # disarmed: nothing may move
        assert not runtime.core.armed and np.all(driver.last == 1500.0)
        assert client.arm().result == 0
        send_waves(2.0)
        assert runtime.core.armed and np.abs(recent_outputs()[:, :34] - 1500.0).max() > 200.0
        end = time.monotonic() + 1.5  # the station stops its waves, keeps its heartbeat
        while time.monotonic() < end:
            client.heartbeat()
            time.sleep(0.1)
            client.pump()
        assert np.all(recent_outputs()[:, :34] == 1500.0)  # neutral at the servos
