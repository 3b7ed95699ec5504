"""What ``imulog process`` wrote, read back for the views: a processed drive (``OUT/<drive_id>``)
as a :class:`~imulog.viewers.drive.DriveData`, a results folder (``OUT``) as a
:class:`~imulog.viewers.folder.FolderData`. The tables are the pipeline's Parquet outputs
(:mod:`imulog.pipeline.columns`), the summary rows those of ``summary.parquet`` or of the outputs'
key-value metadata; nothing is computed here."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from imulog.pipeline import columns as cols
from imulog.pipeline import parquet_io as pio
from imulog.schemas import files
from imulog.schemas.reader import read_session
from imulog.viewers.drive import DriveData
from imulog.viewers.errors import ViewerError
from imulog.viewers.folder import FolderData

#: Tables of a processed drive read when they are there (folders processed before they existed
#: lack them): the segments.
OPTIONAL_TABLES = (cols.SEGMENTS,)


def read_table(path: Path) -> pa.Table:
    """One Parquet output. Raises ViewerError: missing or unreadable."""
    if not path.is_file():
        raise ViewerError(path, "missing: run `imulog process` on the drive first")
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise ViewerError(path, f"cannot read as Parquet ({err})") from err


def is_drive_folder(path: Path) -> bool:
    """Whether ``path`` is a processed drive (``OUT/<drive_id>`` with ``integrated.parquet``)."""
    return (path / cols.INTEGRATED.file_name).is_file()


def is_results_folder(path: Path) -> bool:
    """Whether ``path`` holds processed drives (``summary.parquet`` or ``*/integrated.parquet``)."""
    return (path / cols.SUMMARY.file_name).is_file() or next(
        path.rglob(cols.INTEGRATED.file_name), None
    ) is not None


def _metadata_summary(folder: Path) -> tuple[dict[str, str], dict[str, Any]]:
    """The key-value metadata of a processed drive's outputs and the summary row stored in it
    (``{}`` when there is none)."""
    meta = pio.read_metadata(folder / cols.COMPARISON.file_name) or {}
    return meta, json.loads(meta[pio.KEY_SUMMARY]) if pio.KEY_SUMMARY in meta else {}


def _summary_from_folder(folder: Path) -> dict[str, Any]:
    """The drive's row of the nearest ``summary.parquet`` above it, or ``{}``."""
    here = folder.resolve()
    for parent in list(here.parents)[:6]:
        path = parent / cols.SUMMARY.file_name
        if not path.is_file():
            continue
        for row in read_table(path).to_pylist():
            if (parent / str(row.get(cols.DRIVE_ID, ""))).resolve() == here:
                return row
    return {}


def _source_candidates(source: str, folder: Path, drive_id: str) -> list[Path]:
    path = Path(source)
    found = [path]
    if not path.is_absolute():
        out = folder.resolve()
        for _ in Path(drive_id).parts or ("",):
            out = out.parent
        found += [out / path, out.parent / path]
    return found


def load_drive_folder(folder: str | Path) -> DriveData:
    """A processed drive, ``OUT/<drive_id>``: its four Parquet tables and ``segments.parquet``
    when it is there (``OPTIONAL_TABLES``), its summary row (from the outputs' metadata, else
    ``OUT/summary.parquet``), and the raw frames and events of its session when the session file
    named in the outputs' provenance can still be read.

    Raises:
        ViewerError: an output is missing or unreadable (a table of ``OPTIONAL_TABLES`` may be
            missing, but not unreadable).
    """
    folder = Path(folder)
    tables = {spec.name: read_table(folder / spec.file_name) for spec in cols.DRIVE_TABLES}
    for spec in OPTIONAL_TABLES:
        if spec.name not in tables and (folder / spec.file_name).is_file():
            tables[spec.name] = read_table(folder / spec.file_name)
    meta, summary = _metadata_summary(folder)
    summary = summary or _summary_from_folder(folder)
    drive_id = str(summary.get(cols.DRIVE_ID) or folder.name)
    data = DriveData(drive_id, tables, summary)
    source = meta.get(pio.KEY_INPUT_FILE) or str(summary.get(cols.SOURCE_FILE) or "")
    found = next((p for p in _source_candidates(source, folder, drive_id) if p.is_file()), None)
    if not source or found is None:
        data.notes.append(
            f"session {source or '(not named in the outputs)'} not found: raw "
            f"acceleration and events not shown"
        )
        return data
    session = read_session(found)
    sha = meta.get(pio.KEY_INPUT_SHA256)
    if sha and files.sha256(found) != sha:
        data.notes.append(
            f"{found} has changed since it was processed: raw acceleration and "
            f"events are from the current file"
        )
    data.raw, data.events = session.imu, session.events
    return data


def load_folder(root: str | Path) -> FolderData:
    """Every processed drive below ``root``: those listed in ``summary.parquet`` or, without one,
    every ``<drive_id>/integrated.parquet`` (its summary row from the outputs' metadata).

    Raises:
        ViewerError: no processed drive here, or an output that cannot be read.
    """
    root = Path(root)
    summary_path = root / cols.SUMMARY.file_name
    notes: list[str] = []
    if summary_path.is_file():
        rows = read_table(summary_path).to_pylist()
    else:
        rows = []
        for path in sorted(root.rglob(cols.INTEGRATED.file_name)):
            drive_id = path.parent.relative_to(root).as_posix()
            rows.append({**_metadata_summary(path.parent)[1], cols.DRIVE_ID: drive_id})
    drives: dict[str, pa.Table] = {}
    segments: dict[str, pa.Table] = {}
    for row in rows:
        drive_id = str(row.get(cols.DRIVE_ID))
        path = root / drive_id / cols.INTEGRATED.file_name
        if path.is_file():
            drives[drive_id] = read_table(path)
            if (root / drive_id / cols.SEGMENTS.file_name).is_file():
                segments[drive_id] = read_table(root / drive_id / cols.SEGMENTS.file_name)
        else:
            notes.append(f"{drive_id}: {path} missing, not shown")
    if not drives:
        raise ViewerError(
            root,
            "no processed drives here (no summary.parquet or "
            "<drive>/integrated.parquet): run `imulog process DIR -o OUT`, then view OUT",
        )
    return FolderData(root, drives, rows, notes, segments)
