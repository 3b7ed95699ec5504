"""Session files the recorder side writes (``record``, ``simulate``, ``import``, ``recover``): the
checks an output path must pass before any work is done, and writing it atomically.

An output is one ``.mcap`` file (``imulog process`` finds sessions by that suffix); an existing
one is replaced only when asked (``--force``). A file is written under a temporary name beside
it and renamed, so no half-written file is left under the final name, and an error names the
output the user gave, never the temporary file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from imulog.schemas.errors import ImulogError, SessionFileError

#: The suffix of a session file.
SESSION_SUFFIX = ".mcap"


def check_output(path: str | Path, *, force: bool = False) -> Path:
    """``path`` if it may be written as a session file.

    Raises:
        SessionFileError: it does not end in ``.mcap``, is a folder, or exists and ``force`` is
            not set.
    """
    path = Path(path)
    if path.is_dir():
        raise SessionFileError(path, "is a folder; give the path of the .mcap file")
    if path.suffix != SESSION_SUFFIX:
        raise SessionFileError(
            path, "a session file must end in .mcap (imulog process finds *.mcap)"
        )
    if path.exists() and not force:
        raise SessionFileError(path, "exists; choose another name or pass --force")
    return path


def _reason(err: OSError) -> str:
    return err.strerror.lower() if err.strerror else str(err)


def ensure_folder(path: Path) -> None:
    """Create the folder ``path`` goes in.

    Raises:
        SessionFileError: it cannot be created (names ``path``).
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SessionFileError(
            path, f"cannot write: cannot create the folder {path.parent} ({_reason(err)})"
        ) from err


def write_atomically(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` with a temporary path beside ``path``, then rename it to ``path``.

    The temporary file is removed on any failure; the file is readable by others like any file
    the user creates (``umask``).

    Raises:
        SessionFileError: the folder, the temporary file or the rename failed, or ``write``
            raised an :class:`ImulogError` or ``OSError``; the message names ``path``.
    """
    path = Path(path)
    ensure_folder(path)
    try:
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as err:
        raise SessionFileError(path, f"cannot write: {_reason(err)}") from err
    tmp = Path(name)
    try:
        os.close(fd)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; a session file is not
        write(tmp)
        os.replace(tmp, path)
    except SessionFileError as err:
        raise SessionFileError(path, err.reason) from err
    except ImulogError:
        raise
    except OSError as err:
        raise SessionFileError(path, f"cannot write: {_reason(err)}") from err
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()
    return path
