"""Model-4's fin-command protocol: messages, the MAVLink 2 codec, transports, the board client
and the board emulator (docs/protocol.md).

Layers, kept apart: :mod:`protocols.messages` (dataclasses with units), :mod:`protocols.codec`
(bytes <-> messages, no I/O), :mod:`protocols.transport` (bytes over a link);
:mod:`protocols.vehicle` (BoardVehicle / SimVehicle) and :mod:`protocols.emulator` build on them.
"""
