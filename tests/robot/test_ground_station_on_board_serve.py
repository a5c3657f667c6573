"""A ground station flying the robot side: pymavlink as QGroundControl would, through
``mavlink serve``'s bridge, to ``board serve`` with the sim servo driver -- the servo
targets wave while it drives and return to neutral when it disarms."""

from __future__ import annotations

import os
import sys
import threading
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "mavlink"))

from mavlink_helpers import Client, free_udp_port  # noqa: E402


def test_a_ground_station_drives_board_serve_through_the_bridge():
    from protocols.board.link import SessionServerLink
    from protocols.board.runtime import BoardRuntime
    from protocols.gcs_bridge import GcsBridge, GcsLink
    from protocols.servos.calibration import Calibration
    from protocols.servos.sim import SimDriver
    from protocols.vehicle import connect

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
    finally:
        bridge.stop()
        thread.join(5)
        bridge.close()
        bridge.vehicle.close()
        client.close()
        runtime.stop()
        link.close()
