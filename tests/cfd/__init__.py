"""Tests of cfd/."""
