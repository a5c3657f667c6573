"""The board side is slow throughout (the rule: tests/conftest.py): ptys standing in for the
servo controllers, boards served on the wall clock, ``board serve`` in its own process."""

from tests.support.marks import slow_folder

pytest_collection_modifyitems = slow_folder(__file__)
