"""The ``served`` fixture: a fresh bridge on 127.0.0.1 and a pymavlink client per test,
stopped and closed afterwards (tests/mavlink/mavlink_helpers.py)."""

from __future__ import annotations

import pytest
from mavlink_helpers import start_bridge, stop_bridge


@pytest.fixture
def served():
    s = start_bridge()
    try:
        yield s
    finally:
        stop_bridge(s)
