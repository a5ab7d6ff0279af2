"""depal: pose and size of every pickable item on a mixed pallet from one top-down capture."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("depal")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
