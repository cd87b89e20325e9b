"""The installed granpde version (``0+unknown`` when run from a source tree that is not installed)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("granpde")
except PackageNotFoundError:
    __version__ = "0+unknown"
