"""The installed version of cellsheet (its own module, so that submodules can read it without
importing the package's ``__init__``, which imports them)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cellsheet")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+source"
