"""Writing a file so that no half-written file is ever left under its name, the folder it goes in,
and the SHA-256 of a file: what every writer of imulog (session files, Parquet outputs, ``.rrd``
recordings, the last-run record) does the same way.

A file is written under a temporary name beside it, ``.<name>.<pid>.<token>.tmp`` (a dot file, so
no ``*.mcap`` or ``*.parquet`` glob matches it; ``pid`` is the writing process, ``token`` makes the
name unique within it), then flushed and forced to disk (``fsync``), renamed onto the target
(``os.replace``, atomic on POSIX and Windows) and the folder forced to disk too: a reader, or a run
killed at any instant, or a power cut, sees the old complete file or the new complete file. On any
failure the temporary file is removed, and the error names the target, never the temporary file.

A process killed while writing leaves its temporary file; :func:`remove_stale_temporaries` removes
those of writers that are gone (their pid names no running process) and those nobody has written to
for :data:`STALE_AFTER_S` (a pid reused since, as in a container where every run has the same pid).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

from imulog.schemas.errors import FolderError, SessionFileError

#: The suffix of every temporary file (and of the temporary keys in an object store).
TEMP_SUFFIX = ".tmp"
#: A temporary file nobody has written to for this long (s) is a leftover, whatever its pid.
STALE_AFTER_S = 3600.0
#: Bytes read at a time when hashing a file.
HASH_CHUNK = 1 << 20


def temp_name(name: str, pid: int | None = None) -> str:
    """The temporary name of the file ``name``: ``.<name>.<pid>.<token>.tmp`` (``pid``: this
    process unless given)."""
    return f".{name}.{os.getpid() if pid is None else pid}.{uuid.uuid4().hex[:8]}{TEMP_SUFFIX}"


def is_temporary(name: str) -> bool:
    """Whether the file name ``name`` is a temporary's (``.*.tmp``)."""
    return name.startswith(".") and name.endswith(TEMP_SUFFIX)


def writer_pid(name: str) -> int | None:
    """The pid in a temporary's name ``.<name>.<pid>.<token>.tmp``; ``None`` if it names none."""
    parts = name[: -len(TEMP_SUFFIX)].rsplit(".", 2)
    return int(parts[1]) if len(parts) == 3 and parts[1].isdigit() else None


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (a zombie, killed and not yet reaped, does
    not)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[-1].split()[0]
        return state not in (b"Z", b"X")
    except FileNotFoundError:
        return False
    except OSError:
        pass
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def make_folder(folder: str | Path) -> Path:
    """Make ``folder`` (and its parents) unless it exists; ``folder`` as a path.

    Raises:
        FolderError: it cannot be made; ``blocker`` is the file in its way (``folder`` itself or
            a parent) when there is one.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        blocker = next((p for p in (folder, *folder.parents) if p.exists()), None)
        if blocker is not None and blocker.is_dir():
            blocker = None
        raise FolderError(folder, err.strerror or str(err), blocker) from err
    return folder


def _fsync_folder(folder: Path) -> None:
    """Force the folder's entries (a rename) to disk, where the OS can (not on Windows)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


class AtomicFile:
    """The file ``target`` being written under a temporary name beside it (:attr:`temp`, made
    empty on construction, readable by others like any file the user creates) until
    :meth:`commit` moves it onto ``target``; :meth:`discard` removes it. As a context manager:
    committed when the block ends, discarded when it raises. The folder must exist.

    Raises (on construction, on commit; and on leaving the block for what it raised about the
    temporary file):
        OSError, SessionFileError: naming ``target``, never the temporary file.
    """

    def __init__(self, target: str | Path) -> None:
        self.target = Path(target)
        self.temp = self.target.with_name(temp_name(self.target.name))
        try:
            self.temp.open("xb").close()
        except OSError as err:
            raise self._naming_target(err) from err

    def commit(self) -> Path:
        """Force the temporary file to disk, rename it onto ``target`` and force the folder to
        disk; ``target``. The temporary file is removed if that fails."""
        try:
            with open(self.temp, "rb+") as f:
                os.fsync(f.fileno())
            os.replace(self.temp, self.target)
        except OSError as err:
            self.discard()
            raise self._naming_target(err) from err
        _fsync_folder(self.target.parent)
        return self.target

    def discard(self) -> None:
        """Remove the temporary file, if it is still there."""
        with contextlib.suppress(OSError):
            self.temp.unlink()

    def _naming_target(self, err: BaseException) -> BaseException:
        """``err`` as it reads when it names ``target`` instead of the temporary file (same
        type, same errno); ``err`` itself when it is about something else."""
        temp, target = str(self.temp), str(self.target)
        if isinstance(err, SessionFileError) and err.path == temp:
            return SessionFileError(target, err.reason.replace(temp, target))
        if isinstance(err, OSError) and (err.filename == temp or temp in str(err)):
            if err.strerror is not None:
                return OSError(err.errno, err.strerror.replace(temp, target), target)
            return OSError(str(err).replace(temp, target))
        return err

    def __enter__(self) -> Path:
        return self.temp

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            self.commit()
            return
        self.discard()
        renamed = self._naming_target(exc)
        if renamed is not exc:
            raise renamed from exc


def write_atomically(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Make ``path``'s folder, call ``write(temp)`` with a temporary path beside ``path``, and move
    the complete file onto ``path`` (see :class:`AtomicFile`); ``path``. Nothing is left under
    either name when ``write`` or the move fails.

    Raises:
        FolderError: the folder cannot be made.
        OSError, SessionFileError: the file cannot be written; naming ``path``. What else
            ``write`` raises goes through unchanged.
    """
    path = Path(path)
    make_folder(path.parent)
    with AtomicFile(path) as temp:
        write(temp)
    return path


def write_bytes_atomically(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """:func:`write_atomically` for a writer of an open binary file: ``write(f)``."""

    def to_file(temp: Path) -> None:
        with open(temp, "wb") as f:
            write(f)

    return write_atomically(path, to_file)


def remove_stale_temporaries(folder: str | Path, max_age_s: float = STALE_AFTER_S) -> list[Path]:
    """Delete the temporary files (``.*.tmp``) in ``folder`` that no running writer will finish:
    those whose name names no pid, or a pid that runs no process, and those not written to for
    ``max_age_s`` (s); the ones deleted. A missing folder has none.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    now = time.time()
    for temp in folder.glob(f".*{TEMP_SUFFIX}"):
        pid = writer_pid(temp.name)
        with contextlib.suppress(OSError):
            if pid is not None and process_alive(pid) and now - temp.stat().st_mtime < max_age_s:
                continue
            temp.unlink()
            removed.append(temp)
    return removed


def sha256_of(f: BinaryIO, chunk: int = HASH_CHUNK) -> str:
    """Hex SHA-256 of what is left to read in the binary file ``f``, read ``chunk`` bytes at a
    time."""
    h = hashlib.sha256()
    while block := f.read(chunk):
        h.update(block)
    return h.hexdigest()


def sha256(path: str | Path, chunk: int = HASH_CHUNK) -> str:
    """Hex SHA-256 of the file ``path``.

    Raises:
        OSError: it cannot be read.
    """
    with open(path, "rb") as f:
        return sha256_of(f, chunk)
