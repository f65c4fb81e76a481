"""robodress: dressing control for Dynamixel servo arms with a MuJoCo twin."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("robodress")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

__all__ = ["__version__"]
