"""A segment (a row of the ``segments`` table: a drive between two stops) against each reference:
the reference's distance, its standard deviation and the error of the estimate, all in m, and
which reference a segment is judged against. The drive's view shows every reference, a folder's
view each segment's best one."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from imulog.pipeline import columns as cols
from imulog.schemas import topics
from imulog.viewers.text import number


@dataclass(frozen=True)
class SegmentReference:
    """A reference's columns in the ``segments`` table: its distance over the segment (m), the
    column of that distance's standard deviation (m; ``None``: the odometer, whose standard
    deviation comes from its resolution), the error ``estimate - reference`` (m) and the error
    in % (``None``: computed here)."""

    topic: str
    name: str
    distance: str
    std: str | None
    error: str
    error_percent: str | None


_SHORT_NAMES = {topics.SPEEDOMETER: "speedometer", topics.OBD_SPEED: "OBD", topics.GPS_SPEED: "GPS"}
#: The references of the segments table, in the order of its columns.
SEGMENT_REFERENCES: tuple[SegmentReference, ...] = (
    *(
        SegmentReference(
            topic,
            _SHORT_NAMES.get(topic, prefix),
            f"{prefix}_distance",
            f"{prefix}_distance_std",
            f"{prefix}_error",
            f"{prefix}_error_percent",
        )
        for topic, prefix in cols.SEGMENT_REFERENCES
    ),
    SegmentReference(
        topics.ODOMETER, "odometer", cols.ODOMETER_DELTA, None, cols.ODOMETER_ERROR, None
    ),
)
#: The reference a segment's error is judged against: the first of these it has.
BEST_REFERENCE_ORDER = (*topics.SPEED_PREFERENCE, topics.ODOMETER)


@dataclass(frozen=True)
class SegmentFigures:
    """One reference over one segment: its distance (m) and standard deviation (m), the error
    ``estimate - reference`` (m) and in % of the reference; NaN where unknown."""

    distance: float
    std: float
    error: float
    error_percent: float


def segment_figures(row: dict[str, Any], ref: SegmentReference) -> SegmentFigures:
    """The figures of ``ref`` in one row of the ``segments`` table. The odometer's standard
    deviation is ``resolution / sqrt(6)``: the delta of two readings, each off by up to one
    step (rounded or truncated), whose errors are independent and uniform."""
    distance = number(row.get(ref.distance))
    if ref.std is not None:
        std = number(row.get(ref.std))
    else:
        std = number(row.get(cols.ODOMETER_RESOLUTION)) / math.sqrt(6.0)
    error = number(row.get(ref.error))
    if ref.error_percent is not None:
        percent = number(row.get(ref.error_percent))
    else:
        percent = 100.0 * error / distance if distance > 0 else math.nan
    if not math.isfinite(distance):
        return SegmentFigures(math.nan, math.nan, math.nan, math.nan)
    return SegmentFigures(distance, std, error, percent)


def segment_references(rows: Sequence[dict[str, Any]]) -> list[SegmentReference]:
    """The references with a distance in at least one of ``rows`` (segments table rows), the
    best first (``BEST_REFERENCE_ORDER``)."""
    by_topic = {ref.topic: ref for ref in SEGMENT_REFERENCES}
    return [
        by_topic[t]
        for t in BEST_REFERENCE_ORDER
        if any(math.isfinite(segment_figures(r, by_topic[t]).distance) for r in rows)
    ]


def best_reference(row: dict[str, Any]) -> tuple[SegmentReference, SegmentFigures] | None:
    """The best reference a segment (a row of the ``segments`` table) has, the first of
    ``BEST_REFERENCE_ORDER`` with an error there, and its figures; ``None``: no reference covers
    the segment."""
    by_topic = {ref.topic: ref for ref in SEGMENT_REFERENCES}
    for topic in BEST_REFERENCE_ORDER:
        figures = segment_figures(row, by_topic[topic])
        if math.isfinite(figures.error):
            return by_topic[topic], figures
    return None


def combined_sigma(row: dict[str, Any], figures: SegmentFigures) -> float:
    """The standard deviation (m) of a segment's error against a reference: ``sqrt(distance_std^2
    + reference_std^2)``, the reference's taken as 0 when unknown; NaN when the method gives no
    ``distance_std`` (``paper``, ``zupt``)."""
    other = figures.std if math.isfinite(figures.std) else 0.0
    return math.hypot(number(row.get(cols.DISTANCE_STD)), other)
