"""The link's true state on the client side: how old the board's word is, and errors that name
the real cause.  In-process emulators over pyserial's loop:// pair; every wait is bounded."""

import time

import pytest

from protocols.board.emulator import BoardEmulator
from protocols.client.vehicle import LINK_LOST_AFTER_S, BoardVehicle, LinkLostError, connect
from protocols.links.transport import LoopPair
from protocols.wire import codec
from sim.core.errors import InputError
from sim.core.states import IX, N_STATE

pytestmark = pytest.mark.slow  # boards on the wall clock (tests/conftest.py)


def test_a_silent_board_is_reported_lost_never_current():
    with connect("loop://") as v:
        v.arm()
        assert v.wait_status(lambda s: s.armed, 1.0).armed
        assert not v.link_state().lost and v.link_state().failsafe == "NONE"
        v.emulator.stop()  # the board dies: no more frames
        time.sleep(LINK_LOST_AFTER_S + 0.1)
        state = v.link_state()
        assert state.lost and state.silent_s > LINK_LOST_AFTER_S
        assert state.failsafe is None and state.armed is None  # nothing stale shown as now
        assert "LINK LOST" in state.text() and "failsafe unknown" in state.text()
        first = state.frames_lost
        time.sleep(0.3)
        assert v.link_state().frames_lost > first  # the loss counter keeps rising
        with pytest.raises(LinkLostError, match=r"stopped answering \d+\.\d s ago"):
            v.status(timeout=0.2)
        with pytest.raises(LinkLostError, match="stopped answering"):
            v.advance(1, timeout=0.2)


def test_no_answer_at_all_names_no_baud_rate_on_a_tcp_link():
    pair = LoopPair()  # nothing on the far side
    pair.a.url = "socket://127.0.0.1:10001"
    v = BoardVehicle(pair.a, timeout_s=0.3)
    try:
        with pytest.raises(LinkLostError) as err:
            v.status()
        assert "no answer from socket://127.0.0.1:10001" in str(err.value)
        assert "baud" not in str(err.value)
        with pytest.raises(LinkLostError):  # not "runs on its own clock"
            v.clock()
    finally:
        v.close()
        pair.close()


def test_an_unsigned_client_of_a_signing_board_is_told_so():
    key = bytes(range(32))
    pair = LoopPair()
    board = BoardEmulator(pair.b, signing=codec.Signing(key), physics=False).start()
    v = BoardVehicle(pair.a, timeout_s=0.5)
    try:
        deadline = time.monotonic() + 5
        while v.silent_s() is None and time.monotonic() < deadline:
            time.sleep(0.02)  # the board's signed telemetry arrives
        with pytest.raises(InputError, match="expects signed frames"):
            v.arm()
    finally:
        v.close()
        board.stop()
        pair.close()


def test_a_second_controller_is_told_the_board_is_busy():
    from protocols.board.emulator import BoardEmulator
    from protocols.links.board_server import SessionServerLink

    link = SessionServerLink("127.0.0.1", 0)
    board = BoardEmulator(link, physics=False).start()
    first = connect(f"socket://127.0.0.1:{link.port}", timeout_s=1.0)
    try:
        assert first.arm()
        from sim.core.commands import FinCommand

        first.set_command(FinCommand.both(0.5, 10.0))  # streamed: the watchdog stays fed
        second = connect(f"socket://127.0.0.1:{link.port}", timeout_s=1.0)
        try:
            with pytest.raises(InputError, match="board busy: another controller is connected"):
                second.arm()
        finally:
            second.close()
        assert board.armed and first.status().armed  # the first is still served, undisturbed
    finally:
        first.close()
        board.stop()
        link.close()


def test_once_the_first_controller_leaves_the_waiting_one_is_served_and_not_told_busy():
    from protocols.board.emulator import BoardEmulator
    from protocols.links.board_server import SessionServerLink

    link = SessionServerLink("127.0.0.1", 0)
    board = BoardEmulator(link, physics=False).start()
    first = connect(f"socket://127.0.0.1:{link.port}", timeout_s=1.0)
    second = None
    try:
        assert first.arm()
        first.disarm()
        second = connect(f"socket://127.0.0.1:{link.port}", timeout_s=1.0)
        with pytest.raises(InputError, match="board busy"):
            second.status(timeout=1.0)
        first.close()  # the board rests (disarmed, flat) and takes the one that waited
        status = second.wait_status(lambda s: not s.armed, 5.0)
        assert not status.armed and link.connections == 2
        assert second.arm()  # served: its commands are taken
        board.stop()  # now the board dies: the error says so, not the busy of a minute ago
        time.sleep(LINK_LOST_AFTER_S + 0.1)
        with pytest.raises(LinkLostError, match="stopped answering"):
            second.status(timeout=0.3)
    finally:
        first.close()
        if second is not None:
            second.close()
        board.stop()
        link.close()


def test_after_a_reconnect_the_client_checks_step_and_model_again():
    """The emulator behind the URL is replaced by one with another step: the client's next
    lockstep step says so instead of running on it."""
    from protocols.board.emulator import BoardEmulator
    from protocols.links.board_server import SessionServerLink

    link = SessionServerLink("127.0.0.1", 0)
    port = link.port
    board = BoardEmulator(link, dt=0.01).start()
    v = connect(f"socket://127.0.0.1:{port}", timeout_s=1.0, dt=0.01)
    try:
        v.advance(5)
        board.stop()
        link.close()
        link = SessionServerLink("127.0.0.1", port)
        board = BoardEmulator(link, dt=0.02).start()  # another board there now
        deadline = time.monotonic() + 10
        while v.link.reconnects == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
            try:
                v.ping(timeout=0.2)
            except InputError:
                pass
        assert v.link.reconnects >= 1
        with pytest.raises(InputError, match="steps 0.02 s, this run 0.01 s"):
            v.advance(1)
    finally:
        v.close()
        board.stop()
        link.close()


def test_both_vehicles_behave_as_the_one_vehicle_interface_says():
    """Not only its names: the model in-process and the board (its emulator over loop://),
    driven through the interface alone, boot at rest and disarmed, move nothing on a command
    while disarmed, armed swim the same steps to the same state at the same time, say armed in
    their status and link state, and disarmed say so again with the fins flat."""
    import numpy as np

    from protocols.client.vehicle import Vehicle
    from sim.core.commands import FinCommand

    wave = FinCommand.both(1.0, 45.0)
    swum = []
    with connect("sim") as sim, connect("loop://") as board:
        for vehicle in (sim, board):
            name = type(vehicle).__name__
            assert isinstance(vehicle, Vehicle), name
            assert vehicle.clock().steppable, name  # advance() steps it exactly
            vehicle.reboot()
            assert vehicle.time == 0.0 and not vehicle.status().armed, name
            vehicle.set_command(wave)  # disarmed: refused, the vehicle stays at rest
            np.testing.assert_allclose(vehicle.advance(20), np.zeros(N_STATE), atol=1e-9)
            vehicle.reboot()
            assert vehicle.arm(), name
            vehicle.set_command(wave)
            state = vehicle.advance(100)
            np.testing.assert_array_equal(state, vehicle.state)
            assert vehicle.time == pytest.approx(100 * vehicle.dt), name
            assert state[IX] > 0.02, name  # it swam ahead (0.04 m in its first second)
            assert vehicle.wait_status(lambda s: s.armed, 1.0).applied.right_freq_hz == 1.0
            assert vehicle.link_state().armed is True, name
            swum.append(state)
            vehicle.disarm()
            stopped = vehicle.wait_status(
                lambda s: not s.armed and s.applied.right_freq_hz == 0.0, 1.0)
            assert stopped.applied.left_freq_hz == 0.0, name
            assert vehicle.link_state().armed is False, name
    np.testing.assert_allclose(swum[1], swum[0], rtol=2e-6, atol=2e-6)  # telemetry: float32


def test_in_a_timeout_failsafe_status_heartbeat_and_screen_all_say_disarmed():
    """Issue 25, item 9: a failsafe latches until re-armed, so the board is disarmed and says
    so everywhere -- its status, its HEARTBEAT's armed bit, the client's link line."""
    with connect("loop://") as v:
        assert v.arm()  # and no command streamed: the command watchdog trips
        st = v.wait_status(lambda s: s.failsafe.name == "COMMAND_TIMEOUT", 2.0)
        assert not st.armed
        time.sleep(1.1)  # the board's next 1 Hz HEARTBEAT
        assert v._board_heartbeat is not None and v._board_heartbeat.base_mode & 128 == 0
        state = v.link_state()
        assert state.armed is False and state.failsafe == "COMMAND_TIMEOUT"
        assert "board DISARMED" in state.text()
        assert v.arm() and v.wait_status(lambda s: s.armed, 1.0)  # re-arming recovers
