"""Tests of the operator: teleop, its screen and the input devices."""
