"""squidctl: the command line of the toolkit.  It parses, calls a library, renders; no physics."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("squidctl")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
