"""Compare stage: the estimate against every reference reading, and the per-drive figures.

For each reading of each speed topic, the estimated velocity at the reading's time (linear
interpolation between IMU samples; null outside the IMU span) and the error ``estimate -
reference``. For each distance topic (the odometer), the reading minus the first reading inside the
IMU span against the estimated distance since that first reading's time. The readings' resolution
is carried along: an odometer with 0.1 km steps cannot tell a 750 m drive from an 800 m one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.schemas import topics
from imulog.schemas.session import DistanceReadings, SpeedReadings


def _at(t: np.ndarray, values: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """``values`` (n,) at times ``t`` (n,) s interpolated at ``t_query`` (k,) s; NaN outside."""
    if len(t) == 0:
        return np.full(len(t_query), np.nan)
    out = np.interp(t_query, t, values)
    out[(t_query < t[0]) | (t_query > t[-1])] = np.nan
    return out


def compare(
    stamp_ns: np.ndarray,
    velocity: np.ndarray,
    distance: np.ndarray,
    speed: dict[str, SpeedReadings],
    odometer: dict[str, DistanceReadings],
) -> pa.Table:
    """The ``comparison`` table (one row per reference reading).

    ``stamp_ns`` int64 (n,) ns of the estimate; ``velocity`` (n,) m/s; ``distance`` (n,) m;
    ``speed``: speed topic -> readings (m/s); ``odometer``: distance topic -> readings (m).
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    t0 = int(stamp_ns[0]) if len(stamp_ns) else 0
    t = (stamp_ns - t0) / 1e9
    parts: dict[str, list] = {n: [] for n in cols.COMPARISON.names}

    def add(
        topic: str,
        quantity: str,
        src: np.ndarray,
        stamp: np.ndarray,
        ref: np.ndarray,
        res: np.ndarray,
        est: np.ndarray,
    ) -> None:
        tq = (stamp - t0) / 1e9
        parts[cols.TOPIC].append(np.full(len(stamp), topic, dtype=object))
        parts[cols.QUANTITY].append(np.full(len(stamp), quantity, dtype=object))
        parts[cols.SOURCE].append(np.asarray(src, dtype=object))
        parts[cols.STAMP_NS].append(stamp)
        parts[cols.TIME_S].append(tq)
        parts[cols.REFERENCE].append(ref)
        parts[cols.RESOLUTION].append(res)
        parts[cols.ESTIMATE].append(est)
        parts[cols.ERROR].append(est - ref)

    for topic in sorted(speed, key=_topic_order):
        r = speed[topic]
        est = _at(t, velocity, (r.stamp_ns - t0) / 1e9)
        add(topic, cols.SPEED_QUANTITY, r.source, r.stamp_ns, r.speed, r.resolution, est)
    for topic in sorted(odometer):
        d = odometer[topic]
        tq = (d.stamp_ns - t0) / 1e9
        s = _at(t, distance, tq)
        inside = np.flatnonzero(np.isfinite(s))
        first = inside[0] if len(inside) else 0
        ref = d.distance - (d.distance[first] if len(d) else 0.0)
        est = s - (s[first] if len(inside) else np.nan)
        add(topic, cols.DISTANCE_QUANTITY, d.source, d.stamp_ns, ref, d.resolution, est)
    data: dict[str, Any] = {
        name: np.concatenate(chunks) if chunks else np.zeros(0) for name, chunks in parts.items()
    }
    for name in (cols.TOPIC, cols.QUANTITY, cols.SOURCE):
        data[name] = [str(v) for v in data[name]]
    data[cols.STAMP_NS] = np.asarray(data[cols.STAMP_NS], dtype=np.int64)
    return cols.COMPARISON.table(data)


def _topic_order(topic: str) -> tuple[int, str]:
    order = topics.SPEED_TOPICS
    return (order.index(topic) if topic in order else len(order), topic)


@dataclass
class Figures:
    """Per-drive figures. Distances in m, speeds in m/s; NaN when the reference is missing."""

    distance: float
    max_speed: float
    odometer_delta: float = float("nan")
    odometer_resolution: float = float("nan")
    distance_over_odometer: float = float("nan")
    rmse: dict[str, float] = field(default_factory=dict)

    @property
    def distance_error(self) -> float:
        return self.distance_over_odometer - self.odometer_delta

    @property
    def distance_error_percent(self) -> float:
        if not np.isfinite(self.odometer_delta) or self.odometer_delta == 0:
            return float("nan")
        return 100.0 * self.distance_error / self.odometer_delta


def figures(comparison: pa.Table, velocity: np.ndarray, distance: np.ndarray) -> Figures:
    """Per-drive figures from a ``comparison`` table and the estimate's ``velocity`` (n,) m/s and
    ``distance`` (n,) m: final distance, maximum speed, odometer delta (last minus first reading
    inside the IMU span) with its resolution against the estimated distance over the same span,
    and the velocity RMSE against each speed topic."""
    out = Figures(
        distance=float(distance[-1]) if len(distance) else float("nan"),
        max_speed=float(np.max(velocity)) if len(velocity) else float("nan"),
    )
    topic = np.array(comparison[cols.TOPIC].to_pylist(), dtype=object)
    quantity = np.array(comparison[cols.QUANTITY].to_pylist(), dtype=object)
    est = comparison[cols.ESTIMATE].to_numpy(zero_copy_only=False)
    ref = comparison[cols.REFERENCE].to_numpy(zero_copy_only=False)
    res = comparison[cols.RESOLUTION].to_numpy(zero_copy_only=False)
    valid = np.isfinite(est) & np.isfinite(ref)
    for name in sorted(set(topic[quantity == cols.SPEED_QUANTITY])):
        sel = (topic == name) & valid
        if sel.any():
            out.rmse[str(name)] = float(np.sqrt(np.mean((est[sel] - ref[sel]) ** 2)))
    sel = (topic == topics.ODOMETER) & valid
    if sel.sum() >= 2:
        idx = np.flatnonzero(sel)
        first, last = idx[0], idx[-1]
        out.odometer_delta = float(ref[last] - ref[first])
        out.odometer_resolution = float(max(res[first], res[last]))
        out.distance_over_odometer = float(est[last] - est[first])
    return out
