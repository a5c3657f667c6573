"""squidctl's tests, a package: shared helpers are imported as ``tests.support.…`` (no
``sys.path`` edits), the pytest fixtures live in ``tests/conftest.py``."""
