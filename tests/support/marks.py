"""Marking a whole folder slow from its conftest.py (the rule: tests/conftest.py):

    from tests.support.marks import slow_folder

    pytest_collection_modifyitems = slow_folder(__file__)
"""

from __future__ import annotations

from pathlib import Path

import pytest


def slow_folder(conftest_file: str):
    """The collection hook that marks every test under ``conftest_file``'s folder slow."""
    folder = Path(conftest_file).resolve().parent

    def pytest_collection_modifyitems(items):
        for item in items:
            if folder in Path(item.path).resolve().parents:
                item.add_marker(pytest.mark.slow)

    return pytest_collection_modifyitems
