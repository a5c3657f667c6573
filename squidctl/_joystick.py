"""Linux kernel joystick interface (``/dev/input/jsN``), read with no extra dependency.

Each event is ``struct js_event { u32 time_ms; s16 value; u8 type; u8 number; }``
(linux/joystick.h); type 0x01 is a button, 0x02 an axis, 0x80 flags the initial state the
driver reports on open.  Axes map to the operator's continuous set-points, buttons to keys.
:class:`Joystick` is an input device of ``sim.operator.realtime.PhysicsLoop`` (it polls it each step).
"""

from __future__ import annotations

import os
import struct

EVENT = struct.Struct("<IhBB")
JS_EVENT_BUTTON = 0x01
JS_EVENT_AXIS = 0x02
JS_EVENT_INIT = 0x80

# A common gamepad layout (Xbox/DualShock under the kernel's xpad/hid drivers):
# left stick X = axis 0, left stick Y = axis 1 (up is negative), right stick Y = axis 4.
AXES = {1: ("surge", -1.0), 0: ("turn", -1.0), 4: ("depth", 1.0)}
BUTTONS = {0: "space", 1: "x", 7: "m"}  # A: brake, B: all stop, Start: arm/disarm
DEADZONE = 0.08


class Joystick:
    realtime = True  # a person's hands: the loop is paced

    def __init__(self, path: str):
        from sim.core.errors import InputError

        try:
            self.fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        except FileNotFoundError:
            raise InputError(f"{path}: no such joystick device") from None
        except PermissionError:
            raise InputError(f"{path}: permission denied (is the user in group 'input'?)") from None
        self.path = path
        self._buffer = b""

    def fileno(self) -> int:
        return self.fd

    def read(self) -> list[tuple[str, str, float]]:
        """Pending events as ("axis", name, value in [−1, 1]) or ("key", key, 1.0)."""
        try:
            self._buffer += os.read(self.fd, EVENT.size * 64)
        except BlockingIOError:
            pass
        out = []
        while len(self._buffer) >= EVENT.size:
            _, value, kind, number = EVENT.unpack_from(self._buffer)
            self._buffer = self._buffer[EVENT.size:]
            kind &= ~JS_EVENT_INIT
            if kind == JS_EVENT_AXIS and number in AXES:
                name, sign = AXES[number]
                x = sign * value / 32767.0
                out.append(("axis", name, 0.0 if abs(x) < DEADZONE else x))
            elif kind == JS_EVENT_BUTTON and number in BUTTONS and value == 1:
                out.append(("key", BUTTONS[number], 1.0))
        return out

    def poll(self, now_s: float, sink) -> None:
        """``sim.operator.realtime.InputDevice``: the pending events, fed to the loop."""
        for kind, name, value in self.read():
            sink.key(name) if kind == "key" else sink.axis(name, value)

    def close(self) -> None:
        os.close(self.fd)
