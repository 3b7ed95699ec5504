"""What is in a session, for ``imulog info``: counts, rates and gaps per topic."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import numpy as np

from imulog.schemas import topics
from imulog.schemas.events import parse_hold, replace_hold_end
from imulog.schemas.session import DistanceReadings, Session, SpeedReadings

#: The window (s) on each side of a step over which the stamps' lower envelope is taken: long
#: enough to hold a least-delayed sample whatever the host's jitter, short enough that a slowly
#: running clock moves the envelope by much less than half a period.
GAP_WINDOW_S = 1.0
#: The window in samples is kept between these.
GAP_WINDOW_MIN, GAP_WINDOW_MAX = 16, 4096
#: The residuals are averaged over runs of this many samples before their floor is taken: an
#: early outlier (a stamp spread over a block by :mod:`imulog.recorder.offline.reparse`) then does not
#: set the floor alone.
GAP_SMOOTH = 8
#: A step this much longer than a period (s) is a gap even within a window of either end of the
#: stream, where the floor after (or before) it is not seen whole.
GAP_EDGE_S = 0.25


def iso_utc(stamp_ns: int) -> str:
    """``2024-06-15T12:30:45.500Z`` from ns since the Unix epoch."""
    dt = datetime.fromtimestamp(stamp_ns / 1e9, tz=UTC)
    return dt.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _window_min(x: np.ndarray, w: int) -> np.ndarray:
    """``m[i] = min(x[i : i + w])`` for every ``i`` of ``x`` padded with ``w - 1`` ``+inf`` on
    both sides (van Herk / Gil-Werman: a prefix and a suffix minimum per block of ``w``; O(n)).
    ``m[i]`` is then the minimum of ``x[i - w + 1 .. i]`` (indices of ``x``) and ``m[i + w - 1]``
    that of ``x[i .. i + w - 1]``."""
    pad = np.full(w - 1, np.inf)
    y = np.concatenate([pad, x, pad])
    k = -(-len(y) // w)
    blocks = np.concatenate([y, np.full(k * w - len(y), np.inf)]).reshape(k, w)
    prefix = np.minimum.accumulate(blocks, axis=1).reshape(-1)
    suffix = np.minimum.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].reshape(-1)
    m = len(y) - w + 1
    return np.minimum(suffix[:m], prefix[w - 1 : w - 1 + m])


def _window(period_ns: float) -> int:
    """The floor's window (samples) for a period (ns): :data:`GAP_WINDOW_S`, within bounds."""
    return int(np.clip(round(GAP_WINDOW_S * 1e9 / period_ns), GAP_WINDOW_MIN, GAP_WINDOW_MAX))


def _period(t: np.ndarray, index: np.ndarray) -> float:
    """The sample period (ns) of stamps ``t`` (int64, n >= 3), sample ``j`` being the
    ``index[j]``-th the device sent (the missing ones found so far counted).

    Jittered stamps make single steps useless (a late sample, then the next clamped 1 ns after
    it), and a long lag spans gaps not found yet. So: the median of ``(t[j + k] - t[j]) /
    (index[j + k] - index[j])`` over short lags (``k`` = :data:`GAP_WINDOW_MIN`), then refined
    by the slope of the stamps' floor: the median change per sample, from one block of a quarter
    of the window to the next, of the smallest residual in each (the least-delayed samples: a
    precise line whatever the jitter; a block with a gap is one outlier of the median)."""
    n = len(t)
    k = min(GAP_WINDOW_MIN, n - 1)
    period = float(np.median((t[k:] - t[:-k]) / (index[k:] - index[:-k])))
    if period <= 0:
        return 0.0
    for _ in range(4):
        size = max(_window(period) // 4, GAP_WINDOW_MIN)
        blocks = n // size
        if blocks < 3:
            break
        r = (t[: blocks * size] - t[0]).astype(np.float64) - period * index[: blocks * size]
        rows = r.reshape(blocks, size)
        at = rows.argmin(axis=1)
        floors = rows[np.arange(blocks), at]
        where = index[: blocks * size].reshape(blocks, size)[np.arange(blocks), at]
        period += float(np.median(np.diff(floors) / np.maximum(np.diff(where), 1.0)))
    return period


def _find_gaps(t: np.ndarray, period: float) -> list[tuple[int, int]]:
    """``(step, missing)`` for each gap of stamps ``t`` at ``period`` ns (see :func:`imu_gaps`)."""
    n = len(t)
    w = _window(period)
    steps = np.diff(t)
    r = (t - t[0]).astype(np.float64) - period * np.arange(n)
    k = min(GAP_SMOOTH, w // 4)
    c = np.concatenate([[0.0], np.cumsum(r)])
    mean = (c[k:] - c[:-k]) / k  # mean[j] = mean of r[j .. j+k-1], j = 0 .. n-k
    m = _window_min(mean, w - k + 1)  # m[j]: min of mean[j-(w-k) .. j]; m[j+w-k]: of mean[j ..]
    at = np.arange(n - 1)
    # before step i: runs ending at i at the latest (mean[j], j <= i-k+1); after: starting at i+1
    before = np.where(at - k + 1 >= 0, m[np.clip(at - k + 1, 0, len(mean) - 1)], np.inf)
    after = np.where(at + 1 <= n - k, m[np.clip(at + 1 + (w - k), 0, len(m) - 1)], np.inf)
    jump = np.nan_to_num((after - before) / period, nan=0.0, posinf=0.0, neginf=0.0)
    missing = np.rint(jump).astype(np.int64)
    # Within w samples of either end one floor is not seen whole: only a step longer than
    # GAP_EDGE_S (no read is that late) counts there, by its own length.
    edge = (at < w - 1) | (at > n - 1 - w)
    long = steps - period > GAP_EDGE_S * 1e9
    by_step = np.rint(steps / period).astype(np.int64) - 1
    missing = np.where(edge, np.where(long, by_step, 0), missing)
    hit = missing >= 1
    if not hit.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], hit.astype(np.int8), [0]])))
    return [
        (a + int(np.argmax(steps[a:b])), int(missing[a:b].max()))
        for a, b in zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True)
    ]


def imu_gaps(stamp_ns: np.ndarray, rate_hz: float | None = None) -> list[dict[str, float]]:
    """The gaps in a stream of sample stamps (int64 ns, sorted): where samples are missing.

    A stamp is the sample's time plus a delay: none where the device has a clock (its time or
    its sequence count spaces the stamps), the host's jitter where it has none (USB latency, a
    late read: milliseconds, several periods of a fast stream). So a step longer than a period is
    not by itself a gap. With ``P`` the period, the residual ``r_i = t_i - t_0 - i P`` of an
    unbroken stream stays in a band whose floor is the least-delayed samples; each missing
    sample lifts the floor by ``P`` for good, while a delay only lifts one sample. The step after
    sample ``i`` misses ``round((floor after - floor before) / P)`` samples, each floor the
    smallest mean of :data:`GAP_SMOOTH` residuals within ``W`` samples (:data:`GAP_WINDOW_S`)
    on its side; consecutive steps that miss samples (the floor seen before a gap, from each of
    the next ``W`` steps) are one gap, placed at its longest step. Two gaps less than ``W``
    samples apart are one. Within ``W`` samples of either end, a step is a gap only when it is
    :data:`GAP_EDGE_S` longer than a period. ``P`` is measured (:func:`_period`), again once the
    gaps are known, until they do not change; ``rate_hz`` (the nominal rate) is not used: a
    replay or an emulator at another speed runs at another rate.

    Each gap is ``{"at_s": seconds from the first stamp to the sample before it, "length_s": the
    step, "missing": samples missing}``.
    """
    del rate_hz  # kept for callers; see the docstring
    t = np.asarray(stamp_ns, dtype=np.int64)
    n = len(t)
    if n < 3:
        return []
    index = np.arange(n, dtype=np.float64)
    found: list[tuple[int, int]] = []
    for _ in range(4):
        period = _period(t, index)
        if period <= 0:
            return []
        again = _find_gaps(t, period)
        if again == found:
            break
        found = again
        shift = np.zeros(n)
        for step, missing in found:
            shift[step + 1] += missing
        index = np.arange(n, dtype=np.float64) + np.cumsum(shift)
    return [
        {
            "at_s": float((t[step] - t[0]) / 1e9),
            "length_s": float((t[step + 1] - t[step]) / 1e9),
            "missing": missing,
        }
        for step, missing in found
    ]


def gap_counts(stamp_ns: np.ndarray) -> tuple[int, int]:
    """``(gaps, samples missing)`` in a stream of stamps (int64 ns), as :func:`imu_gaps` finds
    them: what ``imulog info``, ``imulog reparse`` and the recorder's summary say."""
    gaps = imu_gaps(stamp_ns)
    return len(gaps), sum(int(g["missing"]) for g in gaps)


def _topic_row(stamp_ns: np.ndarray) -> dict[str, Any]:
    n = len(stamp_ns)
    span = (stamp_ns[-1] - stamp_ns[0]) / 1e9 if n > 1 else 0.0
    return {"count": n, "rate_hz": round((n - 1) / span, 3) if span > 0 else None}


def _stamps(session: Session) -> list[np.ndarray]:
    """The stamps of every topic of ``session`` that has any (ns)."""
    out = [
        session.imu.stamp_ns,
        session.mag.stamp_ns,
        session.events.stamp_ns,
        session.raw_bytes.stamp_ns,
    ]
    references: list[SpeedReadings | DistanceReadings] = [*session.speed.values()]
    references += session.distance.values()
    out += [r.stamp_ns for r in references]
    return [s for s in out if len(s)]


def _event_row(stamp: int, kind: str, label: str, text: str, start_ns: int) -> dict[str, Any]:
    """One event for ``describe``: its time in s from the start and as ISO UTC; an ``end=<ns>``
    in its text also as ``end_s`` (s from the start) and ``end`` (ISO)."""
    row: dict[str, Any] = {
        "at_s": round((stamp - start_ns) / 1e9, 3),
        "at": iso_utc(stamp),
        "kind": kind,
        "label": label,
        "text": text,
    }
    end = parse_hold(text).end_ns
    if end is not None:
        row["end_s"], row["end"] = round((end - start_ns) / 1e9, 3), iso_utc(end)
    return row


def event_text(row: dict[str, Any]) -> str:
    """An event's text for people: an ``end=<ns>`` written as ``end=<s> s`` from the start."""
    if "end_s" not in row:
        return str(row["text"])
    return replace_hold_end(str(row["text"]), f"end={row['end_s']:.3f} s")


def describe(session: Session) -> dict[str, Any]:
    """A JSON-ready description of ``session``: metadata, start, duration, topics, IMU gaps, loss.

    Each topic row is ``{"count", "rate_hz"}``; ``/imu/raw_bytes`` (when the session was read
    with ``raw_bytes=True``) also has ``"bytes"``, the total of its blocks. Events have their
    time in s from the start and in ISO UTC (:func:`_event_row`). Metadata numbers are numbers
    (``null`` when unknown). A session without IMU frames but with raw bytes (recorded with the
    wrong ``--protocol``; read with ``require_imu=False``) has ``"raw_bytes_only": true``, and
    its start is its first stamp of any topic.
    """
    imu = session.imu
    raw = session.raw_bytes
    stamps = _stamps(session)
    start_ns = session.start_ns if len(imu) else min((int(s[0]) for s in stamps), default=0)
    end_ns = max((int(s[-1]) for s in stamps), default=start_ns)
    rows = {topics.IMU: _topic_row(imu.stamp_ns)}
    if len(session.mag):
        rows[topics.MAG] = _topic_row(session.mag.stamp_ns)
    references: dict[str, SpeedReadings | DistanceReadings] = {**session.speed, **session.distance}
    for topic, readings in references.items():
        rows[topic] = _topic_row(readings.stamp_ns)
    if len(session.events):
        rows[topics.EVENTS] = _topic_row(session.events.stamp_ns)
    if len(raw):  # read only with read_session(..., raw_bytes=True)
        rows[topics.RAW_BYTES] = {
            **_topic_row(raw.stamp_ns),
            "bytes": sum(len(d) for d in raw.data),
        }
    meta = session.metadata
    record: dict[str, Any] = meta.to_record()
    for key in ("rate_hz", "latitude_deg", "height_m"):
        record[key] = getattr(meta, key)
    ev = session.events
    return {
        "file": str(session.path) if session.path else None,
        "kind": meta.kind,
        "start": iso_utc(start_ns),
        "duration_s": round(session.duration_s if len(imu) else (end_ns - start_ns) / 1e9, 3),
        "topics": rows,
        "imu_gaps": imu_gaps(imu.stamp_ns, meta.rate_hz),
        "events": [
            _event_row(int(s), k, lab, t, start_ns)
            for s, k, lab, t in zip(ev.stamp_ns, ev.kind, ev.label, ev.text, strict=True)
        ],
        "metadata": record,
        "loss": session.loss.describe() if session.loss else None,
        "raw_bytes_only": bool(len(raw) and not len(imu)),
    }
