"""The kernel joystick reader and the stick mapping, fed through a FIFO as a device."""

import os

import pytest

from sim.operator.controls import OperatorControls
from squidctl._joystick import EVENT, JS_EVENT_AXIS, JS_EVENT_BUTTON, JS_EVENT_INIT, Joystick


def test_events_from_a_device_map_to_setpoints(tmp_path):
    path = tmp_path / "js0"
    os.mkfifo(path)
    stick = Joystick(str(path))  # non-blocking read end first, as a device node would allow
    writer = os.open(path, os.O_WRONLY)
    try:
        os.write(writer, EVENT.pack(0, 0, JS_EVENT_AXIS | JS_EVENT_INIT, 1)  # initial state
                 + EVENT.pack(10, -32767, JS_EVENT_AXIS, 1)  # left stick full up: ahead
                 + EVENT.pack(20, 16384, JS_EVENT_AXIS, 0)  # half right
                 + EVENT.pack(30, 1000, JS_EVENT_AXIS, 4)  # inside the dead zone
                 + EVENT.pack(40, 1, JS_EVENT_BUTTON, 0)  # A pressed: brake
                 + EVENT.pack(50, 0, JS_EVENT_BUTTON, 0))  # A released: nothing
        events = stick.read()
    finally:
        os.close(writer)
        stick.close()
    assert events[0] == ("axis", "surge", 0.0)
    assert events[1] == ("axis", "surge", pytest.approx(1.0))
    assert events[2] == ("axis", "turn", pytest.approx(-0.5, abs=1e-4))
    assert events[3] == ("axis", "depth", 0.0)
    assert events[4] == ("key", "space", 1.0) and len(events) == 5

    controls = OperatorControls(armed=True)  # the mapping; arming is tested elsewhere
    controls.axis("surge", 1.0)
    controls.axis("turn", -0.5)
    cmd = controls.command()
    assert cmd.right.freq_hz == pytest.approx(1.5) and cmd.left.freq_hz == pytest.approx(2.0)
    controls.axis("depth", 1.0)
    assert controls.command().right.center_deg == 30.0  # dive: θc up, within the servo range


def test_missing_device_is_a_clear_error(tmp_path):
    from sim.core.errors import InputError

    with pytest.raises(InputError, match="no such joystick"):
        Joystick(str(tmp_path / "js9"))
