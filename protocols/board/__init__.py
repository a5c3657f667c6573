"""The board side of the protocol (docs/protocol.md): :mod:`.core` (the board's behaviour,
driven by a clock, writing to a servo sink), :mod:`.link` (TCP, one controller at a time,
SQUID_BOARD_BUSY to the rest) and :mod:`.runtime` (``squidctl board serve``: the core on a
real servo driver and the wall clock).  ``protocols.emulator`` is the core with the 6-DOF
model and lockstep (``squidctl board emulate``)."""
