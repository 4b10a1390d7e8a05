"""The installed package version (``importlib.metadata`` costs ~0.1 s, so it is read on demand)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ehd_pipeline")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0+unknown"
