"""The version of the installed distribution, read from its metadata.

``pyproject.toml`` is the one place the version is written; this bottom-layer
module reads it back through :mod:`importlib.metadata`, so any module can
import :data:`__version__` from here without importing the package.
"""

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__: str = version("polyrefine")
except PackageNotFoundError:  # a source tree put on sys.path without installing it
    __version__ = "0+unknown"
