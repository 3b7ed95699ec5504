"""The one root of imulog's errors. Each subclass builds its message from its own fields."""

from __future__ import annotations

from pathlib import Path

_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def one_line(text: str) -> str:
    """``text`` with every character that is not printable (control characters such as a newline
    in a file name or a terminal escape sequence, line separators, bidi overrides) written as its
    Python escape, so that it prints as one line and cannot drive the terminal."""
    if text.isprintable():
        return text
    return "".join(
        c
        if c.isprintable()
        else _ESCAPES.get(c) or (f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}")
        for c in text
    )


class ImulogError(Exception):
    """Root of every error imulog raises on purpose. ``str(err)`` is one line for the user."""


class SessionFileError(ImulogError):
    """A session file that cannot be read or written: names the file and what is wrong."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(one_line(f"{self.path}: {reason}"))

    def __reduce__(self) -> tuple:  # picklable, so it crosses process pools
        return type(self), (self.path, self.reason)


class DeviceError(ImulogError):
    """A port or device that cannot be opened or read: names the port and what is wrong."""

    def __init__(self, port: str, reason: str) -> None:
        self.port = port
        self.reason = reason
        super().__init__(one_line(f"{port}: {reason}"))

    def __reduce__(self) -> tuple:
        return type(self), (self.port, self.reason)


class InputError(ImulogError):
    """Bad user input (a mapping file, a CSV, an option): names where and what is wrong."""

    def __init__(self, where: str, reason: str) -> None:
        self.where = where
        self.reason = reason
        super().__init__(one_line(f"{where}: {reason}"))

    def __reduce__(self) -> tuple:
        return type(self), (self.where, self.reason)


class FolderError(ImulogError):
    """The folder an output goes in cannot be made: names the folder and what the OS says
    (``os_reason``), or the file in its way (``blocker``: the folder itself or a parent)."""

    def __init__(
        self, folder: str | Path, os_reason: str, blocker: str | Path | None = None
    ) -> None:
        self.folder = str(folder)
        self.os_reason = os_reason
        self.blocker = None if blocker is None else str(blocker)
        if self.blocker is None:
            self.where, self.reason = self.folder, f"cannot create the folder ({os_reason})"
        else:
            inside = (
                "" if self.blocker == self.folder else f" (the output {folder} would be inside it)"
            )
            self.where, self.reason = self.blocker, f"is a file, not a folder{inside}"
        super().__init__(one_line(f"{self.where}: {self.reason}"))

    def __reduce__(self) -> tuple:
        return type(self), (self.folder, self.os_reason, self.blocker)
