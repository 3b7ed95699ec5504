"""One drive's recording: what the pipeline wrote for it (or computes in memory from a raw
session), logged as whole columns on the ``time`` and ``sensor_time`` timelines.

Velocity is shown in km/h (the edge of the program, where people read it); everything else keeps
the pipeline's SI units. The odometer readings are placed so that the first one sits on the
estimated distance curve: the later ones then show how far the estimate has drifted from them.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import rerun as rr

from imulog.pipeline import columns as cols
from imulog.pipeline import parquet_io as pio
from imulog.pipeline.drive import process_drive
from imulog.pipeline.params import Params
from imulog.pipeline.runner import load_calibration
from imulog.schemas.reader import read_session
from imulog.schemas.session import Events, ImuFrames, Session
from imulog.viewers import entities as ent
from imulog.viewers.blueprint import DENSE_READINGS, DriveLayout
from imulog.viewers.errors import ViewerError

#: km/h per m/s.
KMH_PER_MPS = 3.6
APPLICATION_ID = "imulog_drive"


@dataclass
class DriveData:
    """Everything a drive's view shows: the pipeline's four tables (``calibration``,
    ``corrected``, ``integrated``, ``comparison``; :mod:`imulog.pipeline.columns`), its summary
    row (column -> value), and from the session, when it can be read, the raw IMU frames and the
    events. ``notes``: what the view could not show, and why."""

    drive_id: str
    tables: dict[str, pa.Table]
    summary: dict[str, Any]
    raw: ImuFrames | None = None
    events: Events = field(default_factory=Events.empty)
    notes: list[str] = field(default_factory=list)

    def table(self, spec: cols.TableSpec) -> pa.Table:
        return self.tables[spec.name]

    @property
    def start_ns(self) -> int:
        """Stamp of the first IMU sample (the zero of the ``time`` timeline)."""
        stamps = self.table(cols.INTEGRATED)[cols.STAMP_NS]
        return int(stamps[0].as_py()) if len(stamps) else 0

    def marks(self) -> list[str]:
        """The kinds of event marks, in order of first appearance."""
        return list(dict.fromkeys(_mark_names(self.events)))

    def layout(self) -> DriveLayout:
        comparison = self.table(cols.COMPARISON)
        topic = comparison[cols.TOPIC].to_pylist()
        quantity = comparison[cols.QUANTITY].to_pylist()
        speed = list(dict.fromkeys(t for t, q in zip(topic, quantity, strict=True)
                                   if q == cols.SPEED_QUANTITY))  # fmt: skip
        counts = Counter(topic)
        dense = [t for t in speed if counts[t] > DENSE_READINGS]
        distance = list(dict.fromkeys(t for t, q in zip(topic, quantity, strict=True)
                                      if q == cols.DISTANCE_QUANTITY))  # fmt: skip
        stamps = self.table(cols.INTEGRATED)[cols.STAMP_NS]
        duration = (stamps[-1].as_py() - stamps[0].as_py()) / 1e9 if len(stamps) > 1 else None
        return DriveLayout(speed_topics=speed, dense_topics=dense, distance_topics=distance, marks=self.marks(),
                           raw=self.raw is not None and len(self.raw) > 0, duration_s=duration)  # fmt: skip


# ---- loading ---------------------------------------------------------------------------------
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
    """A processed drive, ``OUT/<drive_id>``: its four Parquet tables, its summary row (from the
    outputs' metadata, else ``OUT/summary.parquet``), and the raw frames and events of its session
    when the session file named in the outputs' provenance can still be read.

    Raises:
        ViewerError: an output is missing or unreadable.
    """
    folder = Path(folder)
    tables = {spec.name: read_table(folder / spec.file_name) for spec in cols.DRIVE_TABLES}
    meta = pio.read_metadata(folder / cols.COMPARISON.file_name) or {}
    summary = json.loads(meta[pio.KEY_SUMMARY]) if pio.KEY_SUMMARY in meta else {}
    summary = summary or _summary_from_folder(folder)
    drive_id = str(summary.get(cols.DRIVE_ID) or folder.name)
    data = DriveData(drive_id, tables, summary)
    source = meta.get(pio.KEY_INPUT_FILE) or str(summary.get(cols.SOURCE_FILE) or "")
    found = next((p for p in _source_candidates(source, folder, drive_id) if p.is_file()), None)
    if not source or found is None:
        data.notes.append(f"session {source or '(not named in the outputs)'} not found: raw "
                          f"acceleration and events not shown")  # fmt: skip
        return data
    session = read_session(found)
    sha = meta.get(pio.KEY_INPUT_SHA256)
    if sha and pio.sha256_file(found) != sha:
        data.notes.append(f"{found} has changed since it was processed: raw acceleration and "
                          f"events are from the current file")  # fmt: skip
    data.raw, data.events = session.imu, session.events
    return data


def drive_from_session(path: str | Path, calibration: str | Path | None = None,
                       params: Params | None = None) -> DriveData:  # fmt: skip
    """A drive session processed in memory with the pipeline's default parameters (or ``params``),
    with ``calibration`` (a calibration session or file) or, without one, the drive's in-run bias.

    Raises:
        ImulogError: the session or the calibration cannot be read, or the drive not processed.
    """
    path = Path(path)
    session: Session = read_session(path)
    if session.metadata.kind == "calibration":
        raise ViewerError(path, "is a calibration session, not a drive session: `imulog view` "
                          "shows a drive session (.mcap), a processed drive or a results "
                          f"folder; run `imulog calibrate {path}` for a calibration session")  # fmt: skip
    params = params or Params()
    cal = load_calibration(calibration, params) if calibration is not None else None
    out = process_drive(session, cal, params, drive_id=path.stem,
                        source_sha256=pio.sha256_file(path))  # fmt: skip
    out.summary[cols.SOURCE_FILE] = str(path)
    return DriveData(path.stem, dict(out.tables), out.summary, session.imu, session.events)


# ---- logging ---------------------------------------------------------------------------------
def time_columns(
    stamp_ns: np.ndarray, start_ns: int, sensor_time: bool = True
) -> list[rr.TimeColumn]:
    """The ``time`` (duration since ``start_ns``) and ``sensor_time`` (UTC stamp) index columns
    of samples stamped ``stamp_ns`` (int64 ns since the Unix epoch)."""
    stamp = np.asarray(stamp_ns, dtype=np.int64)
    columns = [
        rr.TimeColumn(ent.TIME, duration=(stamp - np.int64(start_ns)).astype("timedelta64[ns]"))
    ]
    if sensor_time:
        columns.append(rr.TimeColumn(ent.SENSOR_TIME, timestamp=stamp.astype("datetime64[ns]")))
    return columns


def send_scalars(rec: rr.RecordingStream, entity: str, stamp_ns: np.ndarray, values: np.ndarray,
                 start_ns: int, sensor_time: bool = True) -> None:  # fmt: skip
    """One whole column (n,) or (n, k) of scalars on ``entity``; nothing when it is empty."""
    if len(stamp_ns) == 0:
        return
    rec.send_columns(entity, indexes=time_columns(stamp_ns, start_ns, sensor_time),
                     columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))  # fmt: skip


def _column(table: pa.Table, name: str) -> np.ndarray:
    return table[name].to_numpy(zero_copy_only=False)


def _mark_names(events: Events) -> list[str]:
    return [str(label) if label else str(kind) for kind, label in
            zip(events.kind, events.label, strict=True)]  # fmt: skip


#: Text log level per kind of event (anything else: INFO).
_LEVELS = {"gap": rr.TextLogLevel.WARN}


def send_events(rec: rr.RecordingStream, events: Events, start_ns: int,
                curves: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:  # fmt: skip
    """The events as a text log on ``/events``, and as marks on each curve of ``curves``
    (plot entity -> (stamp_ns, values)): one series per kind of event, at the curve's value."""
    if len(events) == 0:
        return
    stamp = events.stamp_ns
    text = [f"{kind} {label}".strip() + (f": {body}" if body else "")
            for kind, label, body in zip(events.kind, events.label, events.text, strict=True)]  # fmt: skip
    levels = [_LEVELS.get(str(k), rr.TextLogLevel.INFO) for k in events.kind]
    rec.send_columns(ent.EVENTS, indexes=time_columns(stamp, start_ns),
                     columns=rr.TextLog.columns(text=text, level=levels))  # fmt: skip
    names = np.array(_mark_names(events), dtype=object)
    for plot, (curve_ns, curve) in curves.items():
        if len(curve_ns) == 0:
            continue
        at = np.interp((stamp - start_ns).astype(np.float64),
                       (curve_ns - start_ns).astype(np.float64), curve)  # fmt: skip
        for mark in dict.fromkeys(names.tolist()):
            sel = names == mark
            send_scalars(rec, ent.event_marks(plot, mark), stamp[sel], at[sel], start_ns)


def _odometer_offset(comparison_ns: np.ndarray, integrated: pa.Table) -> float:
    """The estimated distance at the first odometer reading: added to the readings (which count
    from that first reading) to put them on the estimated curve."""
    if len(comparison_ns) == 0:
        return 0.0
    t = _column(integrated, cols.STAMP_NS)
    return float(np.interp(float(comparison_ns.min() - t[0]), (t - t[0]).astype(np.float64),
                           _column(integrated, cols.DISTANCE)))  # fmt: skip


def log_drive(rec: rr.RecordingStream, data: DriveData) -> None:
    """Log one drive (see :mod:`imulog.viewers.entities` for the entity tree)."""
    start = data.start_ns
    corrected, integrated = data.table(cols.CORRECTED), data.table(cols.INTEGRATED)
    comparison = data.table(cols.COMPARISON)
    rec.log(ent.SUMMARY, rr.TextDocument(summary_markdown(data), media_type=rr.MediaType.MARKDOWN),
            static=True)  # fmt: skip
    rec.log(ent.CALIBRATION, rr.TextDocument(calibration_markdown(data),
                                             media_type=rr.MediaType.MARKDOWN), static=True)  # fmt: skip
    if data.raw is not None:
        send_scalars(rec, ent.RAW_ACCELERATION, data.raw.stamp_ns, data.raw.specific_force, start)
    c_ns = _column(corrected, cols.STAMP_NS)
    forward = _column(corrected, cols.ACC[0])
    send_scalars(rec, ent.FORWARD_CORRECTED, c_ns, forward, start)
    i_ns = _column(integrated, cols.STAMP_NS)
    velocity_kmh = _column(integrated, cols.VELOCITY) * KMH_PER_MPS
    distance = _column(integrated, cols.DISTANCE)
    send_scalars(rec, ent.VELOCITY_ESTIMATE, i_ns, velocity_kmh, start)
    send_scalars(rec, ent.DISTANCE_ESTIMATE, i_ns, distance, start)
    topic = np.array(comparison[cols.TOPIC].to_pylist(), dtype=object)
    quantity = np.array(comparison[cols.QUANTITY].to_pylist(), dtype=object)
    ref_ns = _column(comparison, cols.STAMP_NS)
    reference = _column(comparison, cols.REFERENCE).astype(np.float64)
    for name in dict.fromkeys(topic.tolist()):
        sel = (topic == name) & np.isfinite(reference)
        if (quantity[sel] == cols.SPEED_QUANTITY).all():
            send_scalars(rec, ent.reference(ent.VELOCITY, name), ref_ns[sel],
                         reference[sel] * KMH_PER_MPS, start)  # fmt: skip
        else:
            offset = _odometer_offset(ref_ns[sel], integrated)
            send_scalars(rec, ent.reference(ent.DISTANCE, name), ref_ns[sel],
                         reference[sel] + offset, start)  # fmt: skip
    send_events(rec, data.events, start, {
        ent.FORWARD: (c_ns, forward), ent.VELOCITY: (i_ns, velocity_kmh),
        ent.DISTANCE: (i_ns, distance)})  # fmt: skip


# ---- the text panels -------------------------------------------------------------------------
def fmt(value: Any, digits: int = 1, unit: str = "", signed: bool = False) -> str:
    """A number for a table cell: ``-`` when missing or not finite."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, bool | str):
        return str(value)
    text = f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"
    return f"{text} {unit}".strip()


def iso(value: Any) -> str:
    """``started_at`` (ns since the Unix epoch, or a datetime) as ISO 8601 UTC to the second."""
    if isinstance(value, datetime):
        when = value if value.tzinfo else value.replace(tzinfo=UTC)
    elif isinstance(value, int | float) and math.isfinite(value):
        when = datetime.fromtimestamp(value / 1e9, tz=UTC)
    else:
        return "-"
    return when.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A markdown table (cells escaped)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def _kmh(value: Any) -> Any:
    return value * KMH_PER_MPS if isinstance(value, int | float) else value


def summary_markdown(data: DriveData) -> str:
    """The drive's summary figures as a markdown table, with the notes below it."""
    s = data.summary
    rows = [
        ["drive", data.drive_id],
        ["started", iso(s.get(cols.STARTED_AT))],
        ["duration", f"{fmt(s.get(cols.DURATION_S), 1, 's')}, {s.get(cols.SAMPLES, '-')} samples "
                     f"at {fmt(s.get(cols.RATE_HZ), 1, 'Hz')}"],
        ["integration", f"{s.get(cols.METHOD, '-')}; {s.get(cols.STATIC_COUNT, '-')} static "
                        f"interval(s), {fmt(s.get(cols.STATIC_S), 1, 's')}"],
        ["distance, estimate", fmt(s.get(cols.DISTANCE), 1, "m")],
        ["odometer", f"{fmt(s.get(cols.ODOMETER_DELTA), 0, 'm')} "
                     f"(± {fmt(s.get(cols.ODOMETER_RESOLUTION), 0, 'm')})"],
        ["estimate over the odometer span", fmt(s.get(cols.DISTANCE_OVER_ODOMETER), 1, "m")],
        ["distance error", f"{fmt(s.get(cols.DISTANCE_ERROR), 1, 'm', True)} "
                           f"({fmt(s.get(cols.DISTANCE_ERROR_PERCENT), 1, '%', True)})"],
        ["max speed, estimate", fmt(_kmh(s.get(cols.MAX_SPEED)), 1, "km/h")],
    ]  # fmt: skip
    for topic, column in cols.RMSE_COLUMNS:
        value = s.get(column)
        if value is not None and math.isfinite(value):
            rows.append(
                [f"velocity RMSE vs {ent.reference_name(topic)}", fmt(_kmh(value), 2, "km/h")]
            )
    notes = [n for n in str(s.get(cols.NOTES) or "").split("; ") if n] + data.notes
    text = "## Summary\n\n" + markdown_table(["figure", "value"], rows) + "\n"
    if notes:
        text += "\n**Notes**\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"
    return text


def calibration_markdown(data: DriveData) -> str:
    """The calibration applied to the drive, per axis, as a markdown table."""
    cal = data.table(cols.CALIBRATION).to_pylist()
    s = data.summary
    source = Path(str(cal[0].get(cols.SOURCE) or "-")).name if cal else "-"
    method = cal[0].get(cols.METHOD, "-") if cal else "-"
    gravity = next((r[cols.GRAVITY] for r in cal if r.get(cols.GRAVITY) is not None), None)
    rows = [[str(r.get(cols.AXIS, "?")),
             fmt(r.get(cols.BIAS), 4), fmt(r.get(cols.BIAS_DEVIATION), 4),
             fmt(r.get(cols.SCALE_FACTOR), 5), fmt(r.get(cols.SCALE_FACTOR_DEVIATION), 5),
             fmt(r.get(cols.IN_RUN_BIAS), 4)] for r in cal]  # fmt: skip
    header = ["axis", "bias (m/s²)", "± (m/s²)", "scale factor", "±", "in-run bias (m/s²)"]
    lines = [
        "## Calibration applied",
        "",
        f"source `{source}`, method {method}, correction {s.get(cols.CORRECTION, '-')}, "
        f"g = {fmt(gravity, 4, 'm/s²')}",
        "",
        markdown_table(header, rows),
        "",
    ]
    if s.get(cols.ALIGNED):
        lines += [f"levelled: roll {fmt(s.get(cols.ALIGN_ROLL), 2, '°')}, pitch "
                  f"{fmt(s.get(cols.ALIGN_PITCH), 2, '°')}", ""]  # fmt: skip
    return "\n".join(lines)
