"""cslam-hil: collaborative SLAM runtime for autonomous surface craft.

Users import the typed wrappers in :mod:`cslam_hil.core`; ``cslam_hil._core`` is the
private compiled module they wrap.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cslam-hil")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
