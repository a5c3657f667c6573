"""What the tests share, one copy each (the pytest fixtures on top of them: tests/conftest.py).

* :mod:`tests.support.net` -- a free port on 127.0.0.1;
* :mod:`tests.support.boards` -- the board: an emulator in-process (a recording link, armed),
  one served on a TCP session link, ``board serve``/``board emulate`` in their own process;
* :mod:`tests.support.ground` -- ground stations: pymavlink's mavutil against ``mavlink serve``
  (a bridge in a thread), and a pilot station sending MANUAL_CONTROL;
* :mod:`tests.support.fakes` -- the hardware's far sides (Maestro and Dynamixel ptys, I2C buses);
* :mod:`tests.support.input_sink` -- what an input device feeds, recorded;
* :mod:`tests.support.marks` -- a folder's conftest marking all of it slow.
"""
