"""The installed imulog version: provenance of every file imulog writes."""

from __future__ import annotations

from functools import cache
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version


@cache
def imulog_version() -> str:
    """The installed distribution's version (``0+unknown`` when imulog is not installed)."""
    try:
        return _dist_version("imulog")
    except PackageNotFoundError:
        return "0+unknown"
