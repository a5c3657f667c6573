"""The other GCS links (udpin, tcpin) and the board backend (loop:// emulator) behind the
MAVLink face; all on 127.0.0.1."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from protocols.client.vehicle import connect
from protocols.ground.gcs_bridge import GcsBridge, GcsLink
from protocols.wire.dialect import load
from tests.support.ground import Client, mavutil
from tests.support.net import free_udp_port

pytestmark = pytest.mark.slow  # bridges on the wall clock (tests/conftest.py)


def _serve(link_url: str, vehicle="sim"):
    bridge = GcsBridge(connect(vehicle), GcsLink(link_url))
    thread = threading.Thread(target=bridge.serve, kwargs={"duration_s": 30.0}, daemon=True)
    thread.start()
    return bridge, thread


def _stop(bridge, thread):
    bridge.stop()
    thread.join(5.0)
    bridge.close()
    bridge.vehicle.close()
    assert not thread.is_alive()


def test_udpin_answers_the_last_sender():
    bridge, thread = _serve("udpin:127.0.0.1:0")
    d = load()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    try:
        assert bridge.link.sock.getsockname()[0] == "127.0.0.1"
        mav = d.MAVLink(None, srcSystem=255, srcComponent=190)
        target = ("127.0.0.1", bridge.link.local_port)
        seen = set()
        # the vehicle's HEARTBEAT comes at 1 Hz between 10-50 Hz telemetry: send our heartbeat
        # and the arm command at 5 Hz (not once per datagram received, which floods the
        # bridge with commands and its answers on a loaded machine) and keep reading
        deadline = time.monotonic() + 8.0
        next_send = 0.0
        while time.monotonic() < deadline and not {"HEARTBEAT", "COMMAND_ACK"} <= seen:
            if time.monotonic() >= next_send:
                sock.sendto(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav), target)
                sock.sendto(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav),
                            target)
                next_send = time.monotonic() + 0.2
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            for msg in mav.parse_buffer(data) or []:
                seen.add(msg.get_type())
        assert {"HEARTBEAT", "COMMAND_ACK"} <= seen and bridge.armed
    finally:
        sock.close()
        _stop(bridge, thread)


def test_tcpin_serves_a_tcp_ground_station():
    bridge, thread = _serve("tcpin:127.0.0.1:0")
    mu = mavutil()
    conn = mu.mavlink_connection(f"tcp:127.0.0.1:{bridge.link.local_port}", source_system=255,
                                 source_component=190, retries=3)
    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=4.0)
        assert hb is not None and hb.type == mu.mavlink.MAV_TYPE_SUBMARINE
        conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3.0)
        assert ack is not None and ack.result == 0
    finally:
        conn.close()
        _stop(bridge, thread)


def test_board_backend_over_the_emulator():
    port = free_udp_port()
    client = Client(port)
    bridge, thread = _serve(f"udpout:127.0.0.1:{port}", vehicle="loop://")
    try:
        client.wait("HEARTBEAT", 4.0)
        assert client.arm().result == 0
        p0 = client.wait("LOCAL_POSITION_NED", 2.0)
        client.drive(2.0, x=1000)
        client.pump()
        p1 = client.wait("LOCAL_POSITION_NED", 2.0)
        assert p1.x - p0.x > 0.2  # the emulator's model, driven over the board protocol
        client.conn.mav.param_set_send(1, 1, b"BODY_MASS", 60.0, 9)
        echo = client.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "BODY_MASS")
        assert abs(echo.param_value - 62.8) < 1e-4  # a board's constants are read-only
    finally:
        _stop(bridge, thread)
        client.close()
