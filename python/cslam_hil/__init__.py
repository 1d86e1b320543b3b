"""cslam-hil: collaborative SLAM runtime for autonomous surface craft.

Users import the typed wrappers in :mod:`cslam_hil.core`; ``cslam_hil._core`` is the
private compiled module they wrap.
"""

__all__ = ["__version__"]


def __getattr__(name: str) -> str:
    # __version__ on first use: importlib.metadata costs more than the rest of a CLI start.
    if name != "__version__":
        raise AttributeError(f"module 'cslam_hil' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("cslam-hil")
    except PackageNotFoundError:  # running from a source tree without an install
        value = "0.0.0+unknown"
    globals()["__version__"] = value
    return value
