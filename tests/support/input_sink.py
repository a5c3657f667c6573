"""What PhysicsLoop offers an input device (``sim.operator.realtime.InputSink``), recorded: the device
tests feed one and read back the keys, axes and screen events the device produced."""

from __future__ import annotations


class Sink:
    def __init__(self):
        self.keys, self.axes, self.events = [], [], []
        self.armed = False

    def key(self, name):
        self.keys.append(name)

    def axis(self, name, value):
        self.axes.append((name, value))

    def event(self, text):
        self.events.append(text)
