"""A leak detector on a GPIO (Blue Robotics' SOS leak sensor: its signal line goes high when a
probe is wet) through ``gpiozero`` (``squidctl[sensors]``; on a Raspberry Pi 5 or any board
without RPi.GPIO it uses the ``lgpio`` pin factory: ``pip install lgpio``).

The active level is configurable (``leak=gpio:PIN[:high|low]``): active high (the SOS) reads
the pin with the internal pull-down, active low with the pull-up; either way a cut signal
wire reads dry (no detector can tell), so check it on the bench with a wet probe.  Reported as the simulated board reports it:
NAMED_VALUE_INT "LEAK", 1 wet, 0 dry (ArduSub's leak detector says the same in
``failsafe_leak_check``)."""

from __future__ import annotations

from sim.core.errors import InputError


class LeakDetector:
    def __init__(self, pin, active_high: bool = True, pin_factory=None):
        self.pin, self.active_high, self.pin_factory = pin, active_high, pin_factory
        self._dev = None

    def init(self) -> LeakDetector:
        try:
            from gpiozero import DigitalInputDevice
            from gpiozero.exc import GPIOZeroError
        except ImportError:
            raise InputError("the leak detector needs the extra: pip install 'squidctl[sensors]'") from None
        try:
            self._dev = DigitalInputDevice(self.pin, pull_up=not self.active_high,
                                           pin_factory=self.pin_factory)
        except (GPIOZeroError, OSError, ValueError) as exc:
            raise InputError(f"cannot read GPIO {self.pin} for the leak detector: {exc}") from None
        return self

    def read(self) -> bool:
        """True while a probe is wet."""
        if self._dev is None:
            self.init()
        return bool(self._dev.is_active)

    def close(self) -> None:
        if self._dev is not None:
            self._dev.close()
            self._dev = None
