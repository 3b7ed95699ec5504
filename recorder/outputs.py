"""Session files the recorder side writes (``record``, ``simulate``, ``import``, ``recover``): the
checks an output path must pass before any work is done, and writing it atomically.

An output is one ``.mcap`` file (``imulog process`` finds sessions by that suffix); an existing
one is replaced only when asked (``--force``). A file is written under a temporary name beside
it and renamed, so no half-written file is left under the final name, and an error names the
output the user gave, never the temporary file.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from imulog.schemas import files
from imulog.schemas.errors import FolderError, ImulogError, SessionFileError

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


def folder_error(path: Path, err: FolderError) -> SessionFileError:
    """The words of the recorder side for the output ``path`` whose folder cannot be made."""
    return SessionFileError(
        path, f"cannot write: cannot create the folder {err.folder} ({err.os_reason.lower()})"
    )


def write_atomically(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` with a temporary path beside ``path``, then move it onto ``path``
    (:func:`imulog.schemas.files.write_atomically`: synced to disk, the temporary file removed on
    any failure).

    Raises:
        SessionFileError: the folder, the temporary file or the rename failed, or ``write``
            raised an :class:`ImulogError` or ``OSError``; the message names ``path``.
    """
    path = Path(path)
    try:
        return files.write_atomically(path, write)
    except FolderError as err:
        raise folder_error(path, err) from err
    except ImulogError:
        raise
    except OSError as err:
        raise SessionFileError(path, f"cannot write: {_reason(err)}") from err
