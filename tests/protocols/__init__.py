"""Tests of protocols/: the wire, the links, the emulator and the vehicle client."""
