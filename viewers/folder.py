"""A results folder's recording: the velocity and distance of every drive overlaid (one entity per
drive, on the ``time`` timeline: time since each drive's own start), the summary table, and for
the drives with a ``segments`` table each segment's error against the best reference it has,
over its standard deviation: as points at the segment's middle (one series per drive) and as a
table, with a line in the summary saying how many segments lie within 1 and 2 sigma."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from imulog.pipeline import columns as cols
from imulog.schemas.units import KMH_PER_MPS
from imulog.viewers import entities as ent
from imulog.viewers.segments import SegmentFigures, SegmentReference, best_reference, combined_sigma
from imulog.viewers.series import column, send_scalars, span
from imulog.viewers.text import QUALITY_SHOWN, fmt, iso, markdown_table, number

APPLICATION_ID = "imulog_folder"


@dataclass
class FolderData:
    """The drives of a results folder: ``drives`` maps each drive id to its ``integrated`` table,
    ``segments`` each drive that has one to its ``segments`` table (folders processed before it
    existed have none), ``summary`` holds one row per drive (column -> value); ``notes``: drives
    that cannot be shown."""

    root: Path
    drives: dict[str, pa.Table]
    summary: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)
    segments: dict[str, pa.Table] = field(default_factory=dict)


@dataclass(frozen=True)
class SegmentError:
    """One segment of one drive against the best reference it has: the segment's row of the
    ``segments`` table, the reference and its figures, the combined standard deviation ``sigma``
    (m; :func:`~imulog.viewers.segments.combined_sigma`) and ``z = error / sigma`` (dimensionless;
    NaN when the method gives no standard deviation)."""

    drive_id: str
    row: dict[str, Any]
    reference: SegmentReference
    figures: SegmentFigures
    sigma: float

    @property
    def z(self) -> float:
        """The error over its standard deviation (dimensionless; NaN: no sigma)."""
        ok = math.isfinite(self.sigma) and self.sigma > 0
        return self.figures.error / self.sigma if ok else math.nan


def segment_errors(data: FolderData) -> list[SegmentError]:
    """Every segment of every drive that a reference covers, in the order of the drives."""
    found = []
    for drive_id, table in data.segments.items():
        for row in table.to_pylist():
            best = best_reference(row)
            if best is not None:
                found.append(SegmentError(drive_id, row, *best, combined_sigma(row, best[1])))
    return found


def segment_drives(data: FolderData) -> list[str]:
    """The drives with at least one segment error over a finite sigma (those the plot shows)."""
    return list(dict.fromkeys(e.drive_id for e in segment_errors(data) if math.isfinite(e.z)))


def log_folder(rec: rr.RecordingStream, data: FolderData) -> None:
    """Log every drive's velocity (km/h) and distance (m), the summary table, and each
    segment's error over its sigma (at the segment's middle, time since its drive's start) with
    the table of them."""
    rec.log(
        ent.SUMMARY,
        rr.TextDocument(summary_markdown(data), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
    errors = segment_errors(data)
    if data.segments:
        rec.log(
            ent.SEGMENTS,
            rr.TextDocument(segments_markdown(errors), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
    for drive_id in dict.fromkeys(e.drive_id for e in errors):
        mine = [e for e in errors if e.drive_id == drive_id and math.isfinite(e.z)]
        if not mine:
            continue
        stamps = data.drives[drive_id][cols.STAMP_NS]
        start = int(stamps[0].as_py()) if len(stamps) else 0  # as the drive's curves
        middle = np.array(
            [(e.row[cols.START_NS] + e.row[cols.END_NS]) // 2 for e in mine], dtype=np.int64
        )
        send_scalars(
            rec,
            ent.drive(ent.SEGMENT_ERRORS, drive_id),
            middle,
            np.array([e.z for e in mine]),
            start,
            False,
        )
    for drive_id, integrated in data.drives.items():
        stamp = column(integrated, cols.STAMP_NS)
        if len(stamp) == 0:
            continue
        start = int(stamp[0])
        velocity = column(integrated, cols.VELOCITY) * KMH_PER_MPS
        distance = column(integrated, cols.DISTANCE)
        send_scalars(rec, ent.drive(ent.VELOCITY, drive_id), stamp, velocity, start, False)
        send_scalars(rec, ent.drive(ent.DISTANCE, drive_id), stamp, distance, start, False)


def summary_markdown(data: FolderData) -> str:
    """One row per drive: its quality flag, start, duration, method, calibration, distance
    against the odometer, maximum speed and the velocity RMSE (m/s) against its best speed
    reference (as ``imulog process`` prints it); a line for each drive whose quality is not
    ``ok``, with the reason."""
    rmse = any(
        math.isfinite(number(r.get(name))) for r in data.summary for _, name in cols.RMSE_COLUMNS
    )
    quality = any(r.get(cols.QUALITY) for r in data.summary)  # older outputs have none
    header = [
        "drive",
        *(["quality"] if quality else []),
        "started",
        "duration (s)",
        "method",
        "calibration",
        "distance (m)",
        "odometer (m)",
        "error (m)",
        "error (%)",
        "max (km/h)",
        *(["speed RMSE (m/s)"] if rmse else []),
    ]
    rows = []
    for r in data.summary:
        calibration = str(r.get(cols.CALIBRATION_SOURCE) or "-")
        max_speed = r.get(cols.MAX_SPEED)
        flag = [QUALITY_SHOWN.get(str(r.get(cols.QUALITY)), str(r.get(cols.QUALITY) or "-"))]
        rows.append(
            [
                str(r.get(cols.DRIVE_ID)),
                *(flag if quality else []),
                iso(r.get(cols.STARTED_AT)),
                fmt(r.get(cols.DURATION_S), 1),
                str(r.get(cols.METHOD) or "-"),
                Path(calibration).name or calibration,
                fmt(r.get(cols.DISTANCE), 1),
                fmt(r.get(cols.ODOMETER_DELTA), 0),
                fmt(r.get(cols.DISTANCE_ERROR), 1, signed=True),
                fmt(r.get(cols.DISTANCE_ERROR_PERCENT), 1, signed=True),
                fmt(max_speed * KMH_PER_MPS if math.isfinite(number(max_speed)) else None, 1),
                *([_first_rmse(r)] if rmse else []),
            ]
        )
    text = (
        f"## {len(data.drives)} drive(s) in `{data.root.resolve().name}`\n\n"
        + markdown_table(header, rows)
        + "\n"
    )
    flagged = [r for r in data.summary if r.get(cols.QUALITY) not in (None, "", "ok")]
    for r in flagged:
        text += (
            f"\n**{r.get(cols.DRIVE_ID)}: {QUALITY_SHOWN.get(str(r[cols.QUALITY]), r[cols.QUALITY])}"
            f"**: {r.get(cols.QUALITY_REASON) or ''}\n"
        )
    if data.segments:
        text += "\n" + within_sigma_line(segment_errors(data)) + "\n"
    if data.notes:
        text += "\n" + "\n".join(f"- {n}" for n in data.notes) + "\n"
    return text


def _first_rmse(row: dict[str, Any]) -> str:
    """The velocity RMSE (m/s) against the best speed reference the drive has
    (:data:`~imulog.schemas.topics.SPEED_PREFERENCE`, as ``imulog process`` prints it), with that
    reference's name."""
    best = cols.best_speed_rmse(row)
    return f"{fmt(best[1], 2)} ({ent.reference_name(best[0])})" if best else "-"


def quality_flags(data: FolderData) -> dict[str, str]:
    """Drive id -> its ``quality`` flag, for the drives whose flag is not ``ok`` (their legend
    entries say it)."""
    return {
        str(r.get(cols.DRIVE_ID)): str(r[cols.QUALITY])
        for r in data.summary
        if r.get(cols.QUALITY) not in (None, "", "ok")
    }


def value_spans(data: FolderData) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
    """(lowest, highest) of every drive's velocity (km/h) and distance (m) as plotted; ``None``
    when no value is finite (the plots then fit the data)."""

    def plotted(name: str, scale: float) -> list[np.ndarray]:
        return [column(t, name).astype(np.float64) * scale for t in data.drives.values()]

    return span(plotted(cols.VELOCITY, KMH_PER_MPS)), span(plotted(cols.DISTANCE, 1.0))


def longest_s(data: FolderData) -> float | None:
    """Duration of the longest drive shown (s)."""
    spans = [
        (t[cols.STAMP_NS][-1].as_py() - t[cols.STAMP_NS][0].as_py()) / 1e9
        for t in data.drives.values()
        if t.num_rows > 1
    ]
    return max(spans) if spans else None


def within_sigma_line(errors: Sequence[SegmentError]) -> str:
    """How many segments lie within 1 and 2 sigma of their best reference (of those with a
    sigma), and how many could not be counted."""
    judged = [e for e in errors if math.isfinite(e.z)]
    if not judged:
        return (
            "**Segments**: no segment has a standard deviation to judge its error by (the "
            "`ins` method gives one; `paper` and `zupt` do not)."
        )
    n = len(judged)
    one = sum(abs(e.z) <= 1.0 for e in judged)
    two = sum(abs(e.z) <= 2.0 for e in judged)
    text = (
        f"**Segments**: {one} of {n} within 1σ of their best reference ({100 * one / n:.0f} %), "
        f"{two} within 2σ ({100 * two / n:.0f} %)"
    )
    left = len(errors) - n
    if left:
        text += f"; {left} without σ (`paper`, `zupt`) not counted"
    return text + "."


def segments_markdown(errors: Sequence[SegmentError]) -> str:
    """Every segment a reference covers, one row each: its drive, number, start and duration
    (s), the best reference it has, the error ``estimate - reference`` (m), the combined
    sigma (m) and the error over it."""
    header = [
        "drive",
        "#",
        "start (s)",
        "duration (s)",
        "against",
        "error (m)",
        "σ (m)",
        "error / σ",
    ]
    rows = [
        [
            e.drive_id,
            str(e.row.get(cols.SEGMENT, "-")),
            fmt(e.row.get(cols.START_S), 1),
            fmt(e.row.get(cols.DURATION_S), 1),
            e.reference.name,
            fmt(e.figures.error, 1, signed=True),
            fmt(e.sigma, 1),
            fmt(e.z, 2, signed=True),
        ]
        for e in errors
    ]
    lines = ["## Segment errors", ""]
    if not rows:
        lines += ["No segment is covered by a reference.", ""]
        return "\n".join(lines)
    lines += [
        markdown_table(header, rows),
        "",
        "Each segment against the best reference it has (OBD, then speedometer, GPS, "
        "odometer); σ = √(σ_estimate² + σ_reference²).",
        "",
    ]
    return "\n".join(lines)
