"""One drive's recording: the pipeline's tables for it (read from what ``imulog process`` wrote,
:mod:`imulog.viewers.results`, or computed by ``imulog view FILE.mcap``), logged as whole columns
on the ``time`` and ``sensor_time`` timelines.

Velocity is shown in km/h (the edge of the program, where people read it); everything else keeps
the pipeline's SI units (the road pitch in degrees, as the pipeline writes it). The odometer
readings are placed so that the first one sits on the estimated distance curve: the later ones
then show how far the estimate has drifted from them.

When the method gives a standard deviation with its estimate (``--method ins``: the
``velocity_std`` and ``distance_std`` columns of ``integrated.parquet``), the velocity and the
distance get a band, the estimate +- 2 sigma, and the estimated road pitch its own plot. The
``segments`` table (``segments.parquet``, absent from folders processed before it existed) is a
text document: each drive between two stops against each reference over the same span.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from imulog.pipeline import columns as cols
from imulog.schemas import topics
from imulog.schemas.session import Events, ImuFrames
from imulog.schemas.units import KMH_PER_MPS
from imulog.viewers import entities as ent
from imulog.viewers.blueprint import DENSE_READINGS, DriveLayout
from imulog.viewers.segments import segment_figures, segment_references
from imulog.viewers.series import (
    column,
    mark_names,
    send_events,
    send_scalars,
    span,
)
from imulog.viewers.text import QUALITY_SHOWN, events_markdown, fmt, iso, markdown_table, number

APPLICATION_ID = "imulog_drive"
#: The band drawn around an estimate: this many standard deviations either side.
BAND_SIGMAS = 2.0


@dataclass
class DriveData:
    """Everything a drive's view shows: the pipeline's four tables (``calibration``,
    ``corrected``, ``integrated``, ``comparison``; :mod:`imulog.pipeline.columns`) and the
    ``segments`` table when there is one, its summary row (column -> value), and from the
    session, when it can be read, the raw IMU frames and the events. ``notes``: what the view
    could not show, and why."""

    drive_id: str
    tables: dict[str, pa.Table]
    summary: dict[str, Any]
    raw: ImuFrames | None = None
    events: Events = field(default_factory=Events.empty)
    notes: list[str] = field(default_factory=list)

    def table(self, spec: cols.TableSpec) -> pa.Table:
        return self.tables[spec.name]

    @property
    def segments(self) -> pa.Table | None:
        """The ``segments`` table, or ``None`` (an output folder written before it existed)."""
        return self.tables.get(cols.SEGMENTS.name)

    @property
    def start_ns(self) -> int:
        """Stamp of the first IMU sample (the zero of the ``time`` timeline)."""
        stamps = self.table(cols.INTEGRATED)[cols.STAMP_NS]
        return int(stamps[0].as_py()) if len(stamps) else 0

    def marks(self) -> list[str]:
        """The kinds of event marks, in order of first appearance."""
        return list(dict.fromkeys(mark_names(self.events)))

    def layout(self) -> DriveLayout:
        comparison = self.table(cols.COMPARISON)
        topic = comparison[cols.TOPIC].to_pylist()
        quantity = comparison[cols.QUANTITY].to_pylist()
        speed = list(
            dict.fromkeys(
                t for t, q in zip(topic, quantity, strict=True) if q == cols.SPEED_QUANTITY
            )
        )
        counts = Counter(topic)
        dense = [t for t in speed if counts[t] > DENSE_READINGS]
        distance = list(
            dict.fromkeys(
                t for t, q in zip(topic, quantity, strict=True) if q == cols.DISTANCE_QUANTITY
            )
        )
        stamps = self.table(cols.INTEGRATED)[cols.STAMP_NS]
        duration = (stamps[-1].as_py() - stamps[0].as_py()) / 1e9 if len(stamps) > 1 else None
        integrated = self.table(cols.INTEGRATED)
        velocity, distance_values, strokes = self._plotted()
        return DriveLayout(
            speed_topics=speed,
            dense_topics=dense,
            distance_topics=distance,
            marks=self.marks(),
            raw=self.raw is not None and len(self.raw) > 0,
            duration_s=duration,
            velocity_band=_finite_any(integrated, cols.VELOCITY_STD),
            distance_band=_finite_any(integrated, cols.DISTANCE_STD),
            road_pitch=_finite_any(integrated, cols.ROAD_PITCH),
            segments=self.segments is not None,
            velocity_range=span(velocity),
            distance_range=span(distance_values),
            odometer_range=bool(strokes),
        )

    def _plotted(self) -> tuple[list[np.ndarray], list[np.ndarray], int]:
        """The values the velocity (km/h) and distance (m) plots draw (estimate, band,
        references as placed by :func:`log_drive`), and how many odometer readings get a
        +- resolution stroke."""
        integrated, comparison = self.table(cols.INTEGRATED), self.table(cols.COMPARISON)
        v = column(integrated, cols.VELOCITY).astype(np.float64)
        d = column(integrated, cols.DISTANCE).astype(np.float64)
        velocity, distance = [v * KMH_PER_MPS], [d]
        for std, values, out, scale in (
            (cols.VELOCITY_STD, v, velocity, KMH_PER_MPS),
            (cols.DISTANCE_STD, d, distance, 1.0),
        ):
            if std in integrated.schema.names:
                sigma = BAND_SIGMAS * column(integrated, std).astype(np.float64)
                out += [(values + sigma) * scale, (values - sigma) * scale]
        strokes = 0
        for name, stamp, value, resolution, speed in _references(comparison):
            if speed:
                velocity.append(value * KMH_PER_MPS)
            else:
                at = value + _odometer_offset(stamp, integrated)
                distance.append(at)
                ok = np.isfinite(resolution) & (resolution > 0)
                distance += [at[ok] + resolution[ok], at[ok] - resolution[ok]]
                strokes += int(ok.sum()) if name == topics.ODOMETER else 0
        return velocity, distance, strokes


def _references(
    comparison: pa.Table,
) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, bool]]:
    """Each reference of the ``comparison`` table: ``(topic, stamp_ns, reference, resolution,
    is_speed)``, the readings with a finite value (SI units)."""
    topic = np.array(comparison[cols.TOPIC].to_pylist(), dtype=object)
    quantity = np.array(comparison[cols.QUANTITY].to_pylist(), dtype=object)
    stamp = column(comparison, cols.STAMP_NS)
    reference = column(comparison, cols.REFERENCE).astype(np.float64)
    resolution = column(comparison, cols.RESOLUTION).astype(np.float64)
    out = []
    for name in dict.fromkeys(topic.tolist()):
        sel = (topic == name) & np.isfinite(reference)
        out.append(
            (
                str(name),
                stamp[sel],
                reference[sel],
                resolution[sel],
                bool((quantity[sel] == cols.SPEED_QUANTITY).all()),
            )
        )
    return out


def _finite_any(table: pa.Table, name: str) -> bool:
    """Whether ``table`` has the column ``name`` with at least one finite value."""
    if name not in table.schema.names:
        return False
    return bool(np.isfinite(column(table, name).astype(np.float64)).any())


def send_band(
    rec: rr.RecordingStream,
    entity: str,
    table: pa.Table,
    value: str,
    std: str,
    start_ns: int,
    scale: float = 1.0,
) -> None:
    """The band ``value +- BAND_SIGMAS * std`` of ``table`` (columns in SI units, times
    ``scale`` for the view: e.g. ``KMH_PER_MPS``) as one entity of two series, upper then
    lower, at the samples where the standard deviation is finite; nothing when the table has no
    ``std`` column or no finite value in it (``paper``, ``zupt``)."""
    if std not in table.schema.names:
        return
    sigma = column(table, std).astype(np.float64)
    ok = np.isfinite(sigma)
    if not ok.any():
        return
    centre = column(table, value).astype(np.float64)[ok]
    half = BAND_SIGMAS * sigma[ok]
    send_scalars(
        rec,
        entity,
        column(table, cols.STAMP_NS)[ok],
        np.column_stack((centre + half, centre - half)) * scale,
        start_ns,
    )


def send_odometer_range(
    rec: rr.RecordingStream,
    stamp_ns: np.ndarray,
    at: np.ndarray,
    resolution: np.ndarray,
    start_ns: int,
) -> None:
    """Each odometer reading's +- resolution (m) as a vertical stroke from ``at - resolution``
    to ``at + resolution`` at its time, all on ``ent.ODOMETER_RANGE``: two values at the
    reading's stamp, then a NaN 1 ns later that ends the stroke (rerun draws no line through
    NaN). Readings without a resolution get none."""
    ok = np.isfinite(resolution) & (resolution > 0) & np.isfinite(at)
    if not ok.any():
        return
    t = np.asarray(stamp_ns, dtype=np.int64)[ok]
    stamps = np.column_stack([t, t, t + 1]).reshape(-1)
    values = np.column_stack(
        [at[ok] - resolution[ok], at[ok] + resolution[ok], np.full(ok.sum(), np.nan)]
    ).reshape(-1)
    send_scalars(rec, ent.ODOMETER_RANGE, stamps, values, start_ns)


def _odometer_offset(comparison_ns: np.ndarray, integrated: pa.Table) -> float:
    """The estimated distance at the first odometer reading: added to the readings (which count
    from that first reading) to put them on the estimated curve."""
    if len(comparison_ns) == 0:
        return 0.0
    t = column(integrated, cols.STAMP_NS)
    return float(
        np.interp(
            float(comparison_ns.min() - t[0]),
            (t - t[0]).astype(np.float64),
            column(integrated, cols.DISTANCE),
        )
    )


def log_drive(rec: rr.RecordingStream, data: DriveData) -> None:
    """Log one drive (see :mod:`imulog.viewers.entities` for the entity tree)."""
    start = data.start_ns
    corrected, integrated = data.table(cols.CORRECTED), data.table(cols.INTEGRATED)
    comparison = data.table(cols.COMPARISON)
    rec.log(
        ent.SUMMARY,
        rr.TextDocument(summary_markdown(data), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
    rec.log(
        ent.CALIBRATION,
        rr.TextDocument(calibration_markdown(data), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
    if data.raw is not None:
        send_scalars(rec, ent.RAW_ACCELERATION, data.raw.stamp_ns, data.raw.specific_force, start)
    c_ns = column(corrected, cols.STAMP_NS)
    forward = column(corrected, cols.ACC[0])
    send_scalars(rec, ent.FORWARD_CORRECTED, c_ns, forward, start)
    i_ns = column(integrated, cols.STAMP_NS)
    velocity_kmh = column(integrated, cols.VELOCITY) * KMH_PER_MPS
    distance = column(integrated, cols.DISTANCE)
    send_scalars(rec, ent.VELOCITY_ESTIMATE, i_ns, velocity_kmh, start)
    send_scalars(rec, ent.DISTANCE_ESTIMATE, i_ns, distance, start)
    send_band(
        rec, ent.VELOCITY_BAND, integrated, cols.VELOCITY, cols.VELOCITY_STD, start, KMH_PER_MPS
    )
    send_band(rec, ent.DISTANCE_BAND, integrated, cols.DISTANCE, cols.DISTANCE_STD, start)
    if cols.ROAD_PITCH in integrated.schema.names:
        pitch = column(integrated, cols.ROAD_PITCH).astype(np.float64)
        ok = np.isfinite(pitch)
        send_scalars(rec, ent.ROAD_PITCH_ESTIMATE, i_ns[ok], pitch[ok], start)
    if data.segments is not None:
        rec.log(
            ent.SEGMENTS,
            rr.TextDocument(segments_markdown(data.segments), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
    for name, ref_ns, reference, resolution, speed in _references(comparison):
        if speed:
            send_scalars(
                rec, ent.reference(ent.VELOCITY, name), ref_ns, reference * KMH_PER_MPS, start
            )
            continue
        at = reference + _odometer_offset(ref_ns, integrated)
        send_scalars(rec, ent.reference(ent.DISTANCE, name), ref_ns, at, start)
        if name == topics.ODOMETER:
            send_odometer_range(rec, ref_ns, at, resolution, start)
    send_events(rec, data.events, start, {ent.FORWARD: (c_ns, forward)})
    rec.log(
        ent.EVENTS_TABLE,
        rr.TextDocument(events_markdown(data.events, start), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )


# ---- the text panels ---------------------------------------------------------------------------
def _kmh(value: Any) -> Any:
    return value * KMH_PER_MPS if isinstance(value, int | float) else value


def _with_sigma(value: Any, sigma: Any, digits: int = 1, unit: str = "") -> str:
    """``value ± sigma unit`` (``value unit`` when ``sigma`` is unknown)."""
    if not math.isfinite(number(sigma)) or not math.isfinite(number(value)):
        return fmt(value, digits, unit)
    return f"{fmt(value, digits)} ± {fmt(sigma, digits, unit)}"


def _ins_rows(s: dict[str, Any]) -> list[list[str]]:
    """The summary rows of the ``ins`` method's own figures (none for the other methods)."""
    rows = []
    acc = [s.get(c) for c in cols.INS_ACC_BIAS_XYZ]
    if any(math.isfinite(number(v)) for v in acc):
        rows.append(
            ["accelerometer bias, ins (x, y, z)", ", ".join(fmt(v, 4) for v in acc) + " m/s²"]
        )
    gyro = [s.get(c) for c in cols.INS_GYRO_BIAS_XYZ]
    if any(math.isfinite(number(v)) for v in gyro):
        rows.append(["gyro bias, ins (x, y, z)", ", ".join(fmt(v, 5) for v in gyro) + " rad/s"])
    if s.get(cols.NOISE_MODEL):
        rows.append(["noise model", str(s[cols.NOISE_MODEL])])
    if s.get(cols.REFUSED_STOPS) is not None:
        rows.append(["stops refused", str(s[cols.REFUSED_STOPS])])
    return rows


def summary_markdown(data: DriveData) -> str:
    """The drive's summary figures as a markdown table, with the notes below it."""
    s = data.summary
    rows = [
        ["drive", data.drive_id],
        ["started", iso(s.get(cols.STARTED_AT))],
        [
            "duration",
            f"{fmt(s.get(cols.DURATION_S), 1, 's')}, {s.get(cols.SAMPLES, '-')} samples "
            f"at {fmt(s.get(cols.RATE_HZ), 1, 'Hz')}",
        ],
        [
            "integration",
            f"{s.get(cols.METHOD, '-')}; {s.get(cols.STATIC_COUNT, '-')} static "
            f"interval(s), {fmt(s.get(cols.STATIC_S), 1, 's')}",
        ],
        ["distance, estimate", _with_sigma(s.get(cols.DISTANCE), s.get(cols.DISTANCE_STD), 1, "m")],
        *(
            [
                [
                    "odometer",
                    f"{fmt(s.get(cols.ODOMETER_DELTA), 0, 'm')} "
                    f"(± {fmt(s.get(cols.ODOMETER_RESOLUTION), 0, 'm')})",
                ],
                [
                    "estimate over the odometer span",
                    fmt(s.get(cols.DISTANCE_OVER_ODOMETER), 1, "m"),
                ],
                [
                    "distance error",
                    f"{fmt(s.get(cols.DISTANCE_ERROR), 1, 'm', True)} "
                    f"({fmt(s.get(cols.DISTANCE_ERROR_PERCENT), 1, '%', True)})",
                ],
            ]
            if math.isfinite(number(s.get(cols.ODOMETER_DELTA)))
            else [["odometer", "none (no two readings)"]]
        ),
        ["max speed, estimate", fmt(_kmh(s.get(cols.MAX_SPEED)), 1, "km/h")],
    ]
    if s.get(cols.SEGMENT_COUNT) is not None:
        rows.append(["segments (between stops)", str(s[cols.SEGMENT_COUNT])])
    for topic, name in cols.RMSE_COLUMNS:
        value = s.get(name)
        if value is not None and math.isfinite(value):
            rows.append([f"velocity RMSE vs {ent.reference_name(topic)}", fmt(value, 2, "m/s")])
    rows += _ins_rows(s)
    notes = [n for n in str(s.get(cols.NOTES) or "").split("; ") if n] + data.notes
    text = "## Summary\n\n" + quality_markdown(s) + markdown_table(["figure", "value"], rows) + "\n"
    if notes:
        text += "\n**Notes**\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"
    return text


def quality_markdown(summary: dict[str, Any]) -> str:
    """The drive's ``quality`` flag and its reason as a line above the summary table (``""``
    for outputs written before the column existed)."""
    flag = summary.get(cols.QUALITY)
    if not flag:
        return ""
    why = summary.get(cols.QUALITY_REASON) or ""
    shown = QUALITY_SHOWN.get(str(flag), str(flag))
    return f"**quality: {shown}**" + (f": {why}" if why else "") + "\n\n"


def calibration_markdown(data: DriveData) -> str:
    """The calibration applied to the drive, per axis, as a markdown table."""
    cal = data.table(cols.CALIBRATION).to_pylist()
    s = data.summary
    source = Path(str(cal[0].get(cols.SOURCE) or "-")).name if cal else "-"
    method = cal[0].get(cols.METHOD, "-") if cal else "-"
    gravity = next((r[cols.GRAVITY] for r in cal if r.get(cols.GRAVITY) is not None), None)
    rows = [
        [
            str(r.get(cols.AXIS, "?")),
            fmt(r.get(cols.BIAS), 4),
            fmt(r.get(cols.BIAS_DEVIATION), 4),
            fmt(r.get(cols.SCALE_FACTOR), 5),
            fmt(r.get(cols.SCALE_FACTOR_DEVIATION), 5),
            fmt(r.get(cols.IN_RUN_BIAS), 4),
        ]
        for r in cal
    ]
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
        lines += [
            f"levelled: roll {fmt(s.get(cols.ALIGN_ROLL), 2, '°')}, pitch "
            f"{fmt(s.get(cols.ALIGN_PITCH), 2, '°')}",
            "",
        ]
    return "\n".join(lines)


def segments_markdown(segments: pa.Table) -> str:
    """The ``segments`` table as markdown, one row per segment: its start and duration (s), the
    estimated distance +- its standard deviation (m), and for each reference present its distance
    +- its own standard deviation (m) and the error ``estimate - reference`` in m and %."""
    rows = segments.to_pylist()
    refs = segment_references(rows)
    header = [
        "#",
        "start (s)",
        "duration (s)",
        "estimate (m)",
        *(h for ref in refs for h in (f"{ref.name} (m)", "error")),
    ]
    body = []
    for r in rows:
        cells = [
            str(r.get(cols.SEGMENT, "-")),
            fmt(r.get(cols.START_S), 1),
            fmt(r.get(cols.DURATION_S), 1),
            _with_sigma(r.get(cols.DISTANCE), r.get(cols.DISTANCE_STD)),
        ]
        for ref in refs:
            f = segment_figures(r, ref)
            error = fmt(f.error, 1, "m", True)
            if math.isfinite(f.error_percent):
                error += f", {fmt(f.error_percent, 2, '%', True)}"
            cells += [_with_sigma(f.distance, f.std), error if math.isfinite(f.error) else "-"]
        body.append(cells)
    lines = ["## Segments", ""]
    if not rows:
        lines += ["No segment: the drive has no sample outside its stops.", ""]
        return "\n".join(lines)
    lines += [markdown_table(header, body), ""]
    sigma = (
        "estimate ± 1σ"
        if any(math.isfinite(number(r.get(cols.DISTANCE_STD))) for r in rows)
        else "the method gives no σ"
    )
    lines += [
        f"One row per part of the drive between stops, and before the first and after the "
        f"last ({sigma}); each reference over the same span, ± its own σ (a speed "
        "reference: duration × resolution / √12; the odometer: resolution / √6); error = "
        "estimate − reference.",
        "",
    ]
    return "\n".join(lines)
