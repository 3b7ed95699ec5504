"""The one root of imulog's errors. Each subclass builds its message from its own fields."""

from __future__ import annotations

from pathlib import Path


class ImulogError(Exception):
    """Root of every error imulog raises on purpose. ``str(err)`` is one line for the user."""


class SessionFileError(ImulogError):
    """A session file that cannot be read or written: names the file and what is wrong."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")

    def __reduce__(self) -> tuple:  # picklable, so it crosses process pools
        return type(self), (self.path, self.reason)


class DeviceError(ImulogError):
    """A port or device that cannot be opened or read: names the port and what is wrong."""

    def __init__(self, port: str, reason: str) -> None:
        self.port = port
        self.reason = reason
        super().__init__(f"{port}: {reason}")

    def __reduce__(self) -> tuple:
        return type(self), (self.port, self.reason)


class InputError(ImulogError):
    """Bad user input (a mapping file, a CSV, an option): names where and what is wrong."""

    def __init__(self, where: str, reason: str) -> None:
        self.where = where
        self.reason = reason
        super().__init__(f"{where}: {reason}")

    def __reduce__(self) -> tuple:
        return type(self), (self.where, self.reason)
