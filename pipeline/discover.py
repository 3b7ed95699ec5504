"""Finding the session files below a folder (or a URL prefix), and what says a file is unchanged."""

from __future__ import annotations

import os
from pathlib import Path

from imulog.pipeline import storage
from imulog.pipeline.errors import PipelineError


def discover(
    input_path: str | Path, out_dir: str | Path | storage.StorePath | None = None
) -> list[tuple[str, str]]:
    """``(path, drive_id)`` of every ``*.mcap`` below ``input_path`` (or the file itself), sorted;
    the id is the path below the folder without ``.mcap``. Files inside ``out_dir`` are skipped.
    A URL is listed in its store (:func:`imulog.pipeline.storage.find_sessions`).

    Raises:
        PipelineError: ``input_path`` does not exist (or cannot be listed).
    """
    if storage.is_url(input_path):
        return storage.find_sessions(str(input_path), out_dir)
    root = Path(input_path)
    if root.is_file():
        return [(str(root), root.stem)]
    if not root.is_dir():
        raise PipelineError(root, "no such folder")
    out = (
        Path(storage.local_path(out_dir)).resolve()
        if out_dir is not None and not storage.is_url(out_dir)
        else None
    )
    found = []
    for path in sorted(root.rglob("*.mcap")):
        if not path.is_file() or (out is not None and out in path.resolve().parents):
            continue
        found.append((str(path), path.relative_to(root).with_suffix("").as_posix()))
    return found


def file_stat(path: str | Path) -> str:
    """``"size:mtime_ns"`` of a file: what says it is unchanged without hashing it (of an
    object at a URL: ``"size:ETag"``, or its generation or modification time)."""
    if storage.is_url(path):
        return storage.file_stat(str(path))
    st = os.stat(path)
    return f"{st.st_size}:{st.st_mtime_ns}"
