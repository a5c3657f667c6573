"""Tests of the MAVLink face: protocols.gcs_* and ``squidctl mavlink``."""
