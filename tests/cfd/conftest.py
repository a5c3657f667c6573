"""Every CFD test is slow (the rule: tests/conftest.py)."""

from tests.support.marks import slow_folder

pytest_collection_modifyitems = slow_folder(__file__)
