"""Tests of the board side: the board core, servo drivers, sensors and ``board serve``."""
