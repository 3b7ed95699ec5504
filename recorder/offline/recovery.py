"""``imulog recover``: a complete, indexed copy of a session file that was cut short.

A recording killed (SIGKILL, power cut, full disk) leaves an MCAP file without summary and footer,
possibly ending in the chunk that was being written. The reader keeps every complete chunk
(:func:`imulog.schemas.reader.read_session`); this module writes those messages, raw bytes
included, into a new file with summary, indexes and footer, and says what was lost.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from imulog.recorder.outputs import check_output, write_atomically
from imulog.schemas.errors import SessionFileError
from imulog.schemas.reader import read_session
from imulog.schemas.session import ReadLoss, Session
from imulog.schemas.writer import write_session


def recovered_path(path: str | Path) -> Path:
    """Where the copy of ``path`` goes: ``drive.mcap`` -> ``drive.recovered.mcap``."""
    p = Path(path)
    return p.with_name(f"{p.stem}.recovered.mcap")


@dataclass
class Recovery:
    """What :func:`recover` did: the copy's path, what was kept and what the original lost."""

    source: Path
    output: Path
    frames: int
    last_stamp_ns: int | None
    loss: ReadLoss | None

    def describe(self) -> str:
        kept = f"{self.frames} IMU frames"
        if self.last_stamp_ns is not None:
            kept += f" up to {_iso(self.last_stamp_ns)}"
        lost = "nothing lost (the file was complete)" if self.loss is None else self.loss.describe()
        return f"{self.source}: {lost}; wrote {self.output} ({kept})"


def _iso(stamp_ns: int) -> str:
    from datetime import UTC, datetime

    return datetime.fromtimestamp(stamp_ns / 1e9, UTC).isoformat(timespec="milliseconds")


def _last_stamp(session: Session) -> int | None:
    return int(session.imu.stamp_ns[-1]) if len(session.imu) else None


def recover(path: str | Path, output: str | Path | None = None, *, force: bool = False) -> Recovery:
    """Write a complete indexed copy of the readable part of ``path`` to ``output``
    (default :func:`recovered_path`).

    Raises:
        SessionFileError: ``path`` is not a readable session, or ``output`` does not end in
            ``.mcap``, exists (without ``force``) or cannot be written.
    """
    source = Path(path)
    out = recovered_path(source) if output is None else Path(output)
    if out.resolve() == source.resolve():
        raise SessionFileError(out, "the copy must not overwrite the original")
    check_output(out, force=force)
    session = read_session(source, raw_bytes=True)
    write_atomically(out, lambda tmp: write_session(tmp, session))
    return Recovery(source, out, len(session.imu), _last_stamp(session), session.loss)
