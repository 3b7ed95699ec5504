"""A results folder's recording: the velocity and distance of every drive overlaid (one entity per
drive, on the ``time`` timeline: time since each drive's own start), and the summary table."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import rerun as rr

from imulog.pipeline import columns as cols
from imulog.pipeline import parquet_io as pio
from imulog.viewers import entities as ent
from imulog.viewers.drive import KMH_PER_MPS, fmt, iso, markdown_table, read_table, send_scalars
from imulog.viewers.errors import ViewerError

APPLICATION_ID = "imulog_folder"


@dataclass
class FolderData:
    """The drives of a results folder: ``drives`` maps each drive id to its ``integrated`` table,
    ``summary`` holds one row per drive (column -> value); ``notes``: drives that cannot be
    shown."""

    root: Path
    drives: dict[str, pa.Table]
    summary: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)


def is_results_folder(path: Path) -> bool:
    """Whether ``path`` holds processed drives (``summary.parquet`` or ``*/integrated.parquet``)."""
    return (path / cols.SUMMARY.file_name).is_file() or next(
        path.rglob(cols.INTEGRATED.file_name), None) is not None  # fmt: skip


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
            meta = pio.read_metadata(path.parent / cols.COMPARISON.file_name) or {}
            row = json.loads(meta[pio.KEY_SUMMARY]) if pio.KEY_SUMMARY in meta else {}
            rows.append({**row, cols.DRIVE_ID: drive_id})
    drives: dict[str, pa.Table] = {}
    for row in rows:
        drive_id = str(row.get(cols.DRIVE_ID))
        path = root / drive_id / cols.INTEGRATED.file_name
        if path.is_file():
            drives[drive_id] = read_table(path)
        else:
            notes.append(f"{drive_id}: {path} missing, not shown")
    if not drives:
        raise ViewerError(root, "no processed drives here (no summary.parquet or "
                          "<drive>/integrated.parquet): run `imulog process DIR -o OUT`, then view OUT")  # fmt: skip
    return FolderData(root, drives, rows, notes)


def log_folder(rec: rr.RecordingStream, data: FolderData) -> None:
    """Log every drive's velocity (km/h) and distance (m), and the summary table."""
    rec.log(ent.SUMMARY, rr.TextDocument(summary_markdown(data), media_type=rr.MediaType.MARKDOWN),
            static=True)  # fmt: skip
    for drive_id, integrated in data.drives.items():
        stamp = integrated[cols.STAMP_NS].to_numpy()
        if len(stamp) == 0:
            continue
        start = int(stamp[0])
        velocity = integrated[cols.VELOCITY].to_numpy(zero_copy_only=False) * KMH_PER_MPS
        distance = integrated[cols.DISTANCE].to_numpy(zero_copy_only=False)
        send_scalars(rec, ent.drive(ent.VELOCITY, drive_id), stamp, velocity, start, False)
        send_scalars(rec, ent.drive(ent.DISTANCE, drive_id), stamp, distance, start, False)


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def summary_markdown(data: FolderData) -> str:
    """One row per drive: start, duration, method, calibration, distance against the odometer,
    maximum speed and the velocity RMSE against each speed reference any drive has."""
    rmse = [(topic, name) for topic, name in cols.RMSE_COLUMNS
            if any(_finite(r.get(name)) for r in data.summary)]  # fmt: skip
    header = ["drive", "started", "duration (s)", "method", "calibration", "distance (m)",
              "odometer (m)", "error (m)", "error (%)", "max (km/h)",
              *(f"RMSE {ent.reference_name(t)} (km/h)" for t, _ in rmse)]  # fmt: skip
    rows = []
    for r in data.summary:
        calibration = str(r.get(cols.CALIBRATION_SOURCE) or "-")
        max_speed = r.get(cols.MAX_SPEED)
        rows.append([
            str(r.get(cols.DRIVE_ID)), iso(r.get(cols.STARTED_AT)), fmt(r.get(cols.DURATION_S), 1),
            str(r.get(cols.METHOD) or "-"), Path(calibration).name or calibration,
            fmt(r.get(cols.DISTANCE), 1), fmt(r.get(cols.ODOMETER_DELTA), 0),
            fmt(r.get(cols.DISTANCE_ERROR), 1, signed=True),
            fmt(r.get(cols.DISTANCE_ERROR_PERCENT), 1, signed=True),
            fmt(max_speed * KMH_PER_MPS if _finite(max_speed) else None, 1),
            *(fmt(r[n] * KMH_PER_MPS if _finite(r.get(n)) else None, 2) for _, n in rmse),
        ])  # fmt: skip
    text = (
        f"## {len(data.drives)} drive(s) in `{data.root.resolve().name}`\n\n"
        + markdown_table(header, rows)
        + "\n"
    )
    if data.notes:
        text += "\n" + "\n".join(f"- {n}" for n in data.notes) + "\n"
    return text


def longest_s(data: FolderData) -> float | None:
    """Duration of the longest drive shown (s)."""
    spans = [(t[cols.STAMP_NS][-1].as_py() - t[cols.STAMP_NS][0].as_py()) / 1e9
             for t in data.drives.values() if t.num_rows > 1]  # fmt: skip
    return max(spans) if spans else None
