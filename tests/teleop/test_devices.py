"""The input devices of the one PhysicsLoop: the terminal keyboard, the gamepad, a key script,
and keys pushed from another thread, all through key()/axis()."""

from __future__ import annotations

import os
import termios

import pytest

from sim.core.states import IU
from sim.model.sixdof import Simulator
from sim.operator.controls import OperatorControls
from sim.operator.realtime import KeyScript, OperatorSession, Pacer, PhysicsLoop
from tests.support.input_sink import Sink


def test_terminal_keyboard_reads_keys_and_gives_the_terminal_back():
    import select

    from squidctl._teleop_live import TerminalKeyboard

    master, slave = os.openpty()
    try:
        before = termios.tcgetattr(slave)
        keyboard = TerminalKeyboard(slave)
        assert not termios.tcgetattr(slave)[3] & termios.ICANON  # keys one by one
        sink = Sink()
        keyboard.poll(0.0, sink)
        assert sink.keys == []  # nothing typed: the poll returns at once
        os.write(master, b"w\x1b[Am ")
        select.select([slave], [], [], 2.0)
        keyboard.poll(0.0, sink)
        assert sink.keys == ["w", "up", "m", "space"]
        keyboard.close()
        assert termios.tcgetattr(slave) == before
    finally:
        os.close(master)
        os.close(slave)


def test_the_gamepad_feeds_the_sink(tmp_path):
    from squidctl._joystick import EVENT, JS_EVENT_AXIS, JS_EVENT_BUTTON, Joystick

    path = tmp_path / "js0"
    os.mkfifo(path)
    stick = Joystick(str(path))
    writer = os.open(path, os.O_WRONLY)
    try:
        os.write(writer, EVENT.pack(10, -32767, JS_EVENT_AXIS, 1)
                 + EVENT.pack(20, 1, JS_EVENT_BUTTON, 7))  # full ahead, Start: arm/disarm
        sink = Sink()
        stick.poll(0.0, sink)
    finally:
        os.close(writer)
        stick.close()
    assert sink.axes == [("surge", pytest.approx(1.0))] and sink.keys == ["m"]


def test_a_device_from_the_world_needs_a_paced_loop():
    class Hands:
        realtime = True

        def poll(self, now_s, sink):
            pass

        def close(self):
            pass

    session = OperatorSession(Simulator(dt=0.01), OperatorControls())
    with pytest.raises(ValueError, match="needs a pacer"):
        PhysicsLoop(session, None, [Hands()])
    PhysicsLoop(session, Pacer(100.0), [Hands()])  # paced: fine


def test_a_key_script_and_keys_pushed_from_outside_meet_in_the_same_loop():
    session = OperatorSession(Simulator(dt=0.01), OperatorControls())
    loop = PhysicsLoop(session, None, [KeyScript([(0.0, "m"), (0.0, "w"), (0.5, "w")])])
    loop.key("w")  # another device's key (a thread's push), applied at the next step
    loop.run(1.0)
    assert session.steps == 100 and session.session_time_s == pytest.approx(1.0)
    assert session.command.right.freq_hz == 0.75  # three surge steps: two scripted, one pushed
    assert session.state[IU] > 0.0


def test_arm_and_disarm_set_what_m_toggles():
    c = OperatorControls()
    c.press("arm", 0.0)
    c.press("arm", 0.0)  # a repeated arm command: still armed, not toggled back
    assert c.armed
    c.press("w", 0.0)
    c.press("disarm", 0.0)
    c.press("disarm", 0.0)
    assert not c.armed and c.surge_hz == 0.0
    c.press("m", 0.0)
    assert c.armed


def test_a_stick_at_rest_lets_a_brake_finish_and_a_pushed_stick_ends_it():
    c = OperatorControls(armed=True)
    for _ in range(4):
        c.press("w", 0.0)
    c.press("space", 1.0, surge_speed=0.2)
    c.axis("surge", 0.0)  # a centred stick's event (dead zone, or sticks centred)
    c.axis("turn", 0.0)
    assert c.braking and c.command().right.freq_hz == -1.0
    c.axis("surge", 0.3)
    assert not c.braking and c.command().right.freq_hz == pytest.approx(0.6)
