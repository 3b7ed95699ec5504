"""Errors the viewers raise. All derive from :class:`imulog.schemas.errors.ImulogError`."""

from __future__ import annotations

from pathlib import Path

from imulog.schemas.errors import ImulogError

#: How to see a recording without a local viewer window; every "cannot show it here" message
#: ends with it.
ALTERNATIVES = (
    "use --save FILE.rrd (and open it with `rerun FILE.rrd` where there is a display) "
    "or --serve-web (rerun's web viewer, in a browser)"
)


class ViewerError(ImulogError):
    """Something cannot be shown: names what (a path, a URL, the viewer) and what is wrong."""

    def __init__(self, where: str | Path, reason: str) -> None:
        self.where = str(where)
        self.reason = reason
        super().__init__(f"{self.where}: {reason}")


class NoDisplayError(ViewerError):
    """The rerun viewer cannot be opened here (no display, or it failed to start). The message
    names the ``--save`` and ``--serve-web`` alternatives."""

    def __init__(self, reason: str, alternatives: str = ALTERNATIVES) -> None:
        self.bare_reason = reason
        super().__init__("rerun viewer", f"{reason}; {alternatives}")

    def __reduce__(self) -> tuple:
        return type(self), (self.bare_reason, self.reason.removeprefix(f"{self.bare_reason}; "))


#: What ``imulog record`` offers instead of a viewer window (its option is ``--view-save``).
RECORD_ALTERNATIVES = (
    "use --view-save FILE.rrd (and open it with `rerun FILE.rrd` where there is a display)"
)
