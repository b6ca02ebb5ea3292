"""The package version, read from the installed distribution's metadata.

``pyproject.toml`` is the one place the version is written; submodules import it from
here rather than from the package root, so that no module depends on :mod:`rmvm` itself.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rmvm")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
