"""What is in a session, for ``imulog info``: counts, rates and gaps per topic."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import numpy as np

from imulog.schemas import topics
from imulog.schemas.session import Session

#: A step in the IMU stamps longer than this many nominal periods counts as a gap.
GAP_FACTOR = 1.5


def iso_utc(stamp_ns: int) -> str:
    """``2024-06-15T12:30:45.500Z`` from ns since the Unix epoch."""
    dt = datetime.fromtimestamp(stamp_ns / 1e9, tz=UTC)
    return dt.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def imu_gaps(stamp_ns: np.ndarray, rate_hz: float | None = None) -> list[dict[str, float]]:
    """Gaps in a stream of stamps (int64 ns): steps longer than ``GAP_FACTOR`` nominal periods.

    The nominal period is ``1/rate_hz``, or the median step when the rate is not given. Each gap is
    ``{"at_s": seconds since the first stamp, "length_s": step length, "missing": frames}``.
    """
    if len(stamp_ns) < 2:
        return []
    steps = np.diff(stamp_ns)
    period = 1e9 / rate_hz if rate_hz else float(np.median(steps))
    at = np.flatnonzero(steps > GAP_FACTOR * period)
    return [
        {
            "at_s": float((stamp_ns[i] - stamp_ns[0]) / 1e9),
            "length_s": float(steps[i] / 1e9),
            "missing": int(round(steps[i] / period)) - 1,
        }
        for i in at.tolist()
    ]


def _topic_row(stamp_ns: np.ndarray) -> dict[str, Any]:
    n = len(stamp_ns)
    span = (stamp_ns[-1] - stamp_ns[0]) / 1e9 if n > 1 else 0.0
    return {"count": n, "rate_hz": round((n - 1) / span, 3) if span > 0 else None}


def describe(session: Session) -> dict[str, Any]:
    """A JSON-ready description of ``session``: metadata, start, duration, topics, IMU gaps, loss.

    Each topic row is ``{"count", "rate_hz"}``; ``/imu/raw_bytes`` (when the session was read
    with ``raw_bytes=True``) also has ``"bytes"``, the total of its blocks.
    """
    rows = {topics.IMU: _topic_row(session.imu.stamp_ns)}
    if len(session.mag):
        rows[topics.MAG] = _topic_row(session.mag.stamp_ns)
    for topic, readings in {**session.speed, **session.distance}.items():
        rows[topic] = _topic_row(readings.stamp_ns)
    if len(session.events):
        rows[topics.EVENTS] = _topic_row(session.events.stamp_ns)
    raw = session.raw_bytes
    if len(raw):  # read only with read_session(..., raw_bytes=True)
        rows[topics.RAW_BYTES] = {
            **_topic_row(raw.stamp_ns),
            "bytes": sum(len(d) for d in raw.data),
        }
    meta = session.metadata
    return {
        "file": str(session.path) if session.path else None,
        "kind": meta.kind,
        "start": iso_utc(session.start_ns),
        "duration_s": round(session.duration_s, 3),
        "topics": rows,
        "imu_gaps": imu_gaps(session.imu.stamp_ns, meta.rate_hz),
        "events": [
            {
                "at_s": round((int(s) - session.start_ns) / 1e9, 3),
                "kind": k,
                "label": lab,
                "text": t,
            }
            for s, k, lab, t in zip(
                session.events.stamp_ns,
                session.events.kind,
                session.events.label,
                session.events.text,
                strict=True,
            )
        ],  # fmt: skip
        "metadata": meta.to_record(),
        "loss": session.loss.describe() if session.loss else None,
    }
