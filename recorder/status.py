"""The status line while recording, messages above it, and the summary at the end.

:func:`format_status` and :func:`format_summary` are pure (a :class:`Snapshot` in, text out);
:class:`Console` draws on stderr: on a terminal the status line is redrawn in place (``\\r`` and
erase-line) about twice a second and messages scroll above it; otherwise only messages are printed,
one per line; with ``quiet`` nothing is.
"""

from __future__ import annotations

import shutil
import sys
import threading
from dataclasses import dataclass
from typing import TextIO

from imulog.schemas.units import mps_to_kmh


@dataclass
class Snapshot:
    """What the status line shows (counts since the start of the recording)."""

    elapsed_s: float = 0.0
    rate_hz: float | None = None
    frames: int = 0
    dropped: int = 0
    rejected: int = 0  # rejected frames + checksum errors
    skipped_bytes: int = 0
    file_bytes: int = 0
    last_speed_mps: float | None = None
    last_speed_source: str = ""
    disconnected: tuple[str, ...] = ()
    gaps: int = 0  # disconnects of a port (each marked in /events)
    #: Gaps in the IMU stamps written and the samples they miss
    #: (:func:`imulog.schemas.summary.gap_counts`, as ``imulog info`` counts them); ``None``
    #: until the recording ends.
    imu_gaps: tuple[int, int] | None = None
    guide: str = ""  # calibration guide state
    typing: str = ""  # what the operator has typed so far


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n} B"  # pragma: no cover


def _clock(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}"


def format_status(snap: Snapshot) -> str:
    """One status line: elapsed, rate, frames, dropped, rejected, last speed, file size."""
    rate = "--" if snap.rate_hz is None else f"{snap.rate_hz:.1f}"
    speed = (
        "--"
        if snap.last_speed_mps is None
        else f"{mps_to_kmh(snap.last_speed_mps):.0f} km/h ({snap.last_speed_source})"
    )
    parts = [
        _clock(snap.elapsed_s),
        f"{rate} Hz",
        f"{snap.frames} frames",
        f"{snap.dropped} dropped",
        f"{snap.rejected} rejected",
        f"speed {speed}",
        _size(snap.file_bytes),
    ]
    if snap.disconnected:
        parts.append("DISCONNECTED " + ",".join(snap.disconnected))
    if snap.guide:
        parts.append(snap.guide)
    line = " | ".join(parts)
    if snap.typing:
        line += f" > {snap.typing}"
    return line


def format_summary(path: str, snap: Snapshot) -> str:
    """The closing summary: what was recorded where."""
    rate = "" if snap.rate_hz is None else f" at {snap.rate_hz:.1f} Hz"
    gaps = ""
    if snap.imu_gaps is not None:
        gaps = f"imu gaps {snap.imu_gaps[0]} ({snap.imu_gaps[1]} frames missing), "
    return (
        f"recorded {path}: {snap.frames} frames{rate} in {_clock(snap.elapsed_s)}, "
        f"{snap.dropped} dropped, {snap.rejected} rejected, {snap.skipped_bytes} bytes skipped, "
        f"{gaps}{snap.gaps} disconnects, {_size(snap.file_bytes)}"
    )


class Console:
    """Draws the status line and messages on ``stream`` (stderr by default). Thread-safe."""

    def __init__(self, stream: TextIO | None = None, quiet: bool = False) -> None:
        self.stream = stream or sys.stderr
        self.quiet = quiet
        try:
            self.live = (not quiet) and self.stream.isatty()
        except (AttributeError, ValueError):
            self.live = False
        self._lock = threading.Lock()
        self._status = ""

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):
            pass  # a closed terminal must not stop the recording

    def message(self, text: str) -> None:
        """Print ``text`` above the status line (or on its own line)."""
        if self.quiet:
            return
        with self._lock:
            if self.live:
                self._write(f"\r\x1b[2K{text}\n{self._status}")
            else:
                self._write(text + "\n")

    def status(self, text: str) -> None:
        """Redraw the status line (only on a terminal)."""
        if not self.live:
            return
        width = shutil.get_terminal_size((120, 24)).columns
        if len(text) >= width:
            text = text[: max(width - 1, 10)]
        with self._lock:
            self._status = text
            self._write(f"\r\x1b[2K{text}")

    def finish(self, summary: str) -> None:
        """Clear the status line and print the summary."""
        with self._lock:
            if self.live:
                self._write("\r\x1b[2K")
                self._status = ""
        self.message(summary)
