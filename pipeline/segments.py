"""Segments stage: the drive between two stops (and before the first and after the last), each
against every reference over the same span.

A segment runs from the last sample of one stop to the first of the next (the first segment
from the first sample, the last to the last sample). Its estimated distance is the difference
of the estimate's ``distance`` over the span; its standard deviation comes from the method
(``ins``: the smoothed covariance of the along-track distance at both ends and between them;
``paper`` and ``zupt`` give none).

For each speed reference (speedometer, OBD, GPS) the distance is the trapezoid of its readings
over the span, with the reference linearly interpolated at the span's ends (or the nearest
reading held there). Its uncertainty from
the reading resolution ``r``: a rounded reading is off by up to ``r / 2`` (standard deviation
``r / sqrt(12)``), and while the speed holds, that error does not average out between readings,
so the bound taken is ``duration * r / sqrt(12)`` (correlated rounding errors). A reference
that does not cover the span (no reading within 3 s, or twice its own median interval between
readings, of each end) gives null. The odometer
gives a delta where two readings bound the segment (read in the rest before and the rest after
it, or within ``gap_s`` of its ends), with the resolution of the two readings.
"""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.pipeline.integrate import cumulative
from imulog.pipeline.static import runs
from imulog.schemas.session import DistanceReadings, SpeedReadings

#: A reference speaks for a segment's end when it has a reading within this many seconds.
REFERENCE_GAP_S = 3.0


def segment_spans(stops: np.ndarray) -> list[tuple[int, int]]:
    """Sample index pairs ``(a, b)`` (both included) of the segments of a drive whose stops are
    ``stops`` (n,) bool: from the last sample of a stop (or the first sample) to the first sample
    of the next stop (or the last sample)."""
    stops = np.asarray(stops, dtype=bool)
    n = len(stops)
    start, end = runs(~stops)
    return [
        (max(int(a) - 1, 0), min(int(b), n - 1))
        for a, b in zip(start, end, strict=True)
        if min(int(b), n - 1) > max(int(a) - 1, 0)
    ]


def reference_distance(
    t_s: np.ndarray, speed: np.ndarray, ta: float, tb: float, gap_s: float
) -> float:
    """Distance (m) from speed readings ``speed`` (k,) m/s at ``t_s`` (k,) s over ``[ta, tb]``:
    the trapezoid of the readings inside and the interpolated speed at both ends; NaN when no
    reading lies within ``gap_s`` of either end."""
    ok = np.isfinite(speed)
    t, v = t_s[ok], speed[ok]
    if len(t) == 0 or np.min(np.abs(t - ta)) > gap_s or np.min(np.abs(t - tb)) > gap_s:
        return math.nan
    inside = (t > ta) & (t < tb)
    tt = np.concatenate(([ta], t[inside], [tb]))
    return float(cumulative(np.interp(tt, t, v), tt)[-1])


def _odometer_delta(
    t_s: np.ndarray,
    reading: np.ndarray,
    resolution: np.ndarray,
    start: tuple[float, float],
    end: tuple[float, float],
) -> tuple[float, float]:
    """The odometer's delta (m) between a reading inside the ``start`` window (s, s) and one
    inside the ``end`` window, the latest of the first and the earliest of the second, and the
    coarser resolution of the two; NaN when a window holds none."""
    first = np.flatnonzero((t_s >= start[0]) & (t_s <= start[1]))
    last = np.flatnonzero((t_s >= end[0]) & (t_s <= end[1]))
    if not len(first) or not len(last) or first[-1] >= last[0]:
        return math.nan, math.nan
    i, j = first[-1], last[0]
    return float(reading[j] - reading[i]), float(max(resolution[i], resolution[j]))


def _rest_bounds(rest_start: np.ndarray, rest_end: np.ndarray, index: int) -> tuple[int, int]:
    """The first and last sample of the rest (runs ``[rest_start, rest_end)``) around sample
    ``index``; ``index`` itself, twice, when it is not at rest."""
    k = int(np.searchsorted(rest_end, index, side="right"))
    if k < len(rest_start) and rest_start[k] <= index:
        return int(rest_start[k]), int(rest_end[k]) - 1
    return index, index


def segments_table(
    stamp_ns: np.ndarray,
    distance: np.ndarray,
    spans: list[tuple[int, int]],
    distance_std: list[float] | None,
    speed: dict[str, SpeedReadings],
    odometer: DistanceReadings | None,
    stops: np.ndarray,
) -> pa.Table:
    """The ``segments`` table (one row per span).

    ``stamp_ns`` (n,) int64 ns and ``distance`` (n,) m of the estimate; ``spans`` sample index
    pairs (:func:`segment_spans`, or the method's own); ``distance_std`` the method's standard
    deviation of each span's distance (m; ``None``: not known); ``speed``: speed topic ->
    readings; ``odometer``: the odometer's readings, or ``None``; ``stops`` (n,) bool: the
    samples at rest (an odometer read anywhere in the rest before or after a segment bounds it).
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    t0 = int(stamp_ns[0]) if len(stamp_ns) else 0
    t = (stamp_ns - t0) / 1e9
    a = np.array([s[0] for s in spans], dtype=np.int64)
    b = np.array([s[1] for s in spans], dtype=np.int64)
    ta, tb = t[a] if len(a) else np.zeros(0), t[b] if len(b) else np.zeros(0)
    est = distance[b] - distance[a] if len(a) else np.zeros(0)
    data: dict[str, object] = {
        cols.SEGMENT: np.arange(len(spans), dtype=np.int64),
        cols.START_NS: stamp_ns[a] if len(a) else np.zeros(0, np.int64),
        cols.END_NS: stamp_ns[b] if len(b) else np.zeros(0, np.int64),
        cols.START_S: ta,
        cols.DURATION_S: tb - ta,
        cols.DISTANCE: est,
        cols.DISTANCE_STD: np.full(len(spans), np.nan)
        if distance_std is None
        else np.asarray(distance_std, dtype=np.float64),
    }
    for topic, prefix in cols.SEGMENT_REFERENCES:
        r = speed.get(topic)
        ref = np.full(len(spans), np.nan)
        ref_std = np.full(len(spans), np.nan)
        if r is not None and len(r):
            tr = (r.stamp_ns - t0) / 1e9
            res = float(np.nanmax(r.resolution)) if np.isfinite(r.resolution).any() else 0.0
            gap = max(REFERENCE_GAP_S, 2.0 * float(np.median(np.diff(tr))) if len(tr) > 1 else 0.0)
            for i in range(len(spans)):  # one per segment, not per sample
                ref[i] = reference_distance(tr, r.speed, ta[i], tb[i], gap)
                ref_std[i] = (
                    (tb[i] - ta[i]) * res / math.sqrt(12.0) if np.isfinite(ref[i]) else math.nan
                )
        data[f"{prefix}_distance"] = ref
        data[f"{prefix}_distance_std"] = ref_std
        data[f"{prefix}_error"] = est - ref
        data[f"{prefix}_error_percent"] = np.where(
            ref > 0, 100.0 * (est - ref) / np.where(ref > 0, ref, 1.0), np.nan
        )
    odo = np.full(len(spans), np.nan)
    odo_res = np.full(len(spans), np.nan)
    if odometer is not None and len(odometer):
        to = (odometer.stamp_ns - t0) / 1e9
        rests = runs(np.asarray(stops, dtype=bool))
        gap = REFERENCE_GAP_S
        for i in range(len(spans)):
            before, after = _rest_bounds(*rests, int(a[i]))[0], _rest_bounds(*rests, int(b[i]))[1]
            odo[i], odo_res[i] = _odometer_delta(
                to,
                odometer.distance,
                odometer.resolution,
                (t[before] - gap, ta[i] + gap),
                (tb[i] - gap, t[after] + gap),
            )
    data[cols.ODOMETER_DELTA] = odo
    data[cols.ODOMETER_RESOLUTION] = odo_res
    data[cols.ODOMETER_ERROR] = est - odo
    return cols.SEGMENTS.table(data)
