"""Ground stations for the tests: :class:`Client`, pymavlink's mavutil listening for
``mavlink serve`` (a :class:`~protocols.ground.gcs_bridge.GcsBridge` on 127.0.0.1 in a thread:
:func:`start_bridge`, :func:`stop_bridge`; the ``served`` fixture in tests/conftest.py), and
:class:`Station`, a pilot station sending MANUAL_CONTROL and arm commands to a vehicle that
listens (``teleop --pilot udpin:…``).

Everything binds to 127.0.0.1 on ports the kernel hands out; every bridge thread is stopped
and joined, every socket closed, and every wait has a deadline.
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time

from protocols.wire.dialect import load
from tests.support.net import free_udp_port

os.environ.setdefault("MAVLINK20", "1")  # pymavlink's mavutil reads this when picking a dialect


def mavutil():
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil as mu

    if mu.mavlink is None or mu.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        mu.set_dialect("ardupilotmega")  # what MAVProxy and QGC speak
    return mu


class Client:
    """A ground station: pymavlink's mavutil listening on 127.0.0.1 (udpin), the bridge
    sends to it (udpout), as QGroundControl and MAVProxy are usually set up."""

    def __init__(self, port: int, signing_key: bytes | None = None):
        mu = mavutil()
        self.conn = mu.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                          source_component=190)
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.latest: dict[str, object] = {}
        self.seen: list[tuple[float, object]] = []

    def pump(self) -> None:
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            self.latest[msg.get_type()] = msg
            self.seen.append((time.monotonic(), msg))

    def wait(self, kind: str, timeout: float = 3.0, where=lambda m: True):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type=kind, blocking=True,
                                       timeout=max(0.01, min(0.2, deadline - time.monotonic())))
            if msg is not None:
                self.latest[kind] = msg
                self.seen.append((time.monotonic(), msg))
                if where(msg):
                    return msg
        raise AssertionError(f"no {kind} within {timeout} s")

    def ack(self, command: int, timeout: float = 2.0):
        """The COMMAND_ACK for ``command``; every frame before it is kept in :attr:`seen`
        (:meth:`wait` drops the other types, and a refusal's STATUSTEXT comes just before
        its ACK)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            self.latest[msg.get_type()] = msg
            self.seen.append((time.monotonic(), msg))
            if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                return msg
        raise AssertionError(f"no COMMAND_ACK for command {command} within {timeout} s")

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID

    def manual(self, x=0, y=0, z=500, r=0, buttons=0, target=1) -> None:
        self.conn.mav.manual_control_send(target, x, y, z, r, buttons)

    def drive(self, seconds: float, **sticks) -> None:
        """Stick input and GCS heartbeats at 10 Hz for ``seconds``, as a joystick would."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.manual(**sticks)
            self.heartbeat()
            time.sleep(0.1)
            self.pump()

    def arm(self, timeout: float = 2.0):
        self.conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        return self.wait("COMMAND_ACK", timeout, lambda m: m.command == 400)

    def close(self) -> None:
        self.conn.close()


class Served:
    def __init__(self, bridge, thread, client):
        self.bridge, self.thread, self.client = bridge, thread, client


def start_bridge(signing_key: bytes | None = None, client_key: bytes | None = None,
                 vehicle=None, **kw) -> Served:
    """``vehicle``: what the bridge serves (default the in-process model, ``connect("sim")``;
    e.g. ``protocols.client.vehicle.in_process_sensor_board()``, a board that measures like the
    real one)."""
    from protocols.client.vehicle import connect
    from protocols.ground.gcs_bridge import GcsBridge, GcsLink

    port = free_udp_port()
    client = Client(port, signing_key=client_key)
    link = GcsLink(f"udpout:127.0.0.1:{port}")
    bridge = GcsBridge(connect("sim") if vehicle is None else vehicle, link,
                       signing_key=signing_key, **kw)
    thread = threading.Thread(target=bridge.serve, kwargs={"duration_s": 60.0},
                              name="gcs-bridge-test", daemon=True)
    thread.start()
    client.wait("HEARTBEAT", 3.0)  # the bridge is up; the client now knows where it is
    return Served(bridge, thread, client)


def stop_bridge(served: Served) -> None:
    served.bridge.stop()
    served.thread.join(5.0)
    served.client.close()
    served.bridge.close()
    served.bridge.vehicle.close()
    assert not served.thread.is_alive(), "the bridge loop did not stop"


class Station:
    """A ground station on a UDP socket: pymavlink packs and parses its frames."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = port
        station = self

        class Out:
            def write(self, data):
                try:
                    station.sock.sendto(bytes(data), ("127.0.0.1", station.port))
                except OSError:  # nobody listening yet (ICMP from an earlier frame)
                    pass

        self.mav = load().MAVLink(Out(), srcSystem=255, srcComponent=190)
        self.heard = []

    def sticks(self, x=0, z=500, r=0, buttons=0, target=1):
        self.mav.manual_control_send(target, x, 0, z, r, buttons)

    def arm(self, on=True):
        self.mav.command_long_send(1, 1, 400, 0, 1.0 if on else 0.0, 0, 0, 0, 0, 0, 0)

    def listen(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ready, _, _ = select.select([self.sock], [], [], 0.02)
            if ready:
                data = self.sock.recv(65536)
                self.heard += [m for m in self.mav.parse_buffer(data) or []]

    def close(self):
        self.sock.close()
