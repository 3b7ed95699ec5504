"""Static-interval detector: where was the sensor at rest?

A sample is static when the moving variance of the accelerometer *and* of the gyro around it are
both below a threshold taken from the data's own noise: ``factor`` times a low ``quantile`` of the
moving variance over the whole session (the quietest windows are the rest periods; a session whose
rest periods fill at least ``quantile`` of its time is therefore measured against its own rest
noise). Runs of static samples shorter than ``min_duration_s`` are dropped. Because the window is
centred, an interval ends about half a window before the motion starts.

That threshold is relative: a drive that never stops (a highway minute) has its quietest 5 % while
cruising, and a smooth cruise would pass as rest. When the session has a speed reference,
:func:`reference_rest_mask` rules rest out wherever the reference reads more than
``max_rest_speed`` (or its own resolution, if coarser) within ``reference_gap_s`` of the sample;
the runner combines it with the operator's phase marks (:func:`phase_mask`).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.pipeline.params import StaticParams
from imulog.schemas.events import PHASE_KIND, STATIC_PHASE
from imulog.schemas.session import Events


def sample_rate(stamp_ns: np.ndarray) -> float:
    """Median sample rate (Hz) of int64 ns stamps, shape (n,); 0 with fewer than two samples."""
    if len(stamp_ns) < 2:
        return 0.0
    dt = np.median(np.diff(stamp_ns)) / 1e9
    return float(1.0 / dt) if dt > 0 else 0.0


def _moving_sums(rows: np.ndarray, window: int) -> np.ndarray:
    """Centred moving sums over ``window`` samples along axis 1 of ``rows`` (k, n), the ends
    padded with the first and last value; shape (k, n). Rows, not columns: numpy's cumulative sums
    and reductions run several times faster along the contiguous axis."""
    k, n = rows.shape
    left = window // 2
    sums = np.empty((k, n + window), dtype=np.float64)
    sums[:, 0] = 0.0
    sums[:, 1 : left + 1] = rows[:, :1]
    sums[:, left + 1 : left + 1 + n] = rows
    sums[:, left + 1 + n :] = rows[:, -1:]
    np.cumsum(sums, axis=1, out=sums)
    return sums[:, window:] - sums[:, :-window]


def moving_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving mean of ``values`` (n,) or (n, k) over ``window`` samples along axis 0, the
    ends padded with the first and last value (``scipy.ndimage.uniform_filter1d``, mode
    ``nearest``); same shape and unit as ``values``."""
    x = np.asarray(values, dtype=np.float64)
    window = max(int(window), 1)
    if len(x) == 0:
        return x.copy()
    rows = np.ascontiguousarray(x.reshape(len(x), -1).T)
    return (_moving_sums(rows, window) / window).T.reshape(x.shape)


def moving_variance(values: np.ndarray, window: int) -> np.ndarray:
    """Sum over columns of the centred moving variance of ``values`` (n, k) over ``window``
    samples; shape (n,), in the squared unit of ``values``."""
    x = np.asarray(values, dtype=np.float64)
    window = max(int(window), 1)
    if len(x) == 0:
        return np.zeros(0)
    rows = np.ascontiguousarray(x.T) - x.mean(axis=0)[:, None]
    m = _moving_sums(rows, window) / window
    m2 = _moving_sums(rows * rows, window) / window
    return np.maximum(m2 - m * m, 0.0).sum(axis=0)


def static_mask(
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    rate_hz: float,
    params: StaticParams = StaticParams(),  # noqa: B008 - frozen dataclass
    allowed: np.ndarray | None = None,
) -> np.ndarray:
    """Boolean (n,): the sample is at rest. ``specific_force`` (n, 3) m/s^2, ``angular_rate``
    (n, 3) rad/s, ``rate_hz`` the sample rate. ``allowed`` (n,) bool, if given, restricts the
    result (e.g. to the phases the operator marked ``static``)."""
    n = len(specific_force)
    if n == 0:
        return np.zeros(0, dtype=bool)
    window = max(int(round(params.window_s * rate_hz)), 3)
    mask = np.ones(n, dtype=bool)
    for values in (specific_force, angular_rate):
        var = moving_variance(values, window)
        floor = float(np.quantile(var, params.quantile))
        # noise-free data: the floor is rounding error, relative to the data's overall spread
        rows = np.ascontiguousarray(np.asarray(values, dtype=np.float64).T)
        rounding = 1e-12 * float(np.var(rows, axis=1).sum()) + 1e-30
        mask &= var <= params.factor * max(floor, rounding)
    if allowed is not None:
        mask &= np.asarray(allowed, dtype=bool)
    return mask


def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the runs of True in ``mask`` (n,)."""
    padded = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return edges[0::2], edges[1::2]


def interval_table(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    position: list[str | None] | None = None,
    repetition: list[int | None] | None = None,
) -> pa.Table:
    """The ``static_intervals`` table for the intervals ``[start, end)`` (sample indices), with the
    mean and standard deviation of ``specific_force`` (n, 3) m/s^2 over each."""
    f = np.asarray(specific_force, dtype=np.float64)
    ref = f.mean(axis=0) if len(f) else np.zeros(3)
    rows = np.ascontiguousarray(f.T) - ref[:, None]  # (3, n): see _moving_sums
    cs = np.zeros((3, len(f) + 1))
    cs2 = np.zeros((3, len(f) + 1))
    np.cumsum(rows, axis=1, out=cs[:, 1:])
    np.cumsum(rows * rows, axis=1, out=cs2[:, 1:])
    count = (end - start).astype(np.float64)[:, None]
    mean = (cs[:, end] - cs[:, start]).T / count
    var = (
        np.maximum((cs2[:, end] - cs2[:, start]).T / count - mean**2, 0.0)
        * count
        / np.maximum(count - 1, 1)
    )
    k = len(start)
    data: dict[str, object] = {
        cols.START_INDEX: start.astype(np.int64),
        cols.END_INDEX: end.astype(np.int64),
        cols.START_NS: stamp_ns[start] if k else np.zeros(0, np.int64),
        cols.END_NS: stamp_ns[end - 1] if k else np.zeros(0, np.int64),
        cols.DURATION_S: (stamp_ns[end - 1] - stamp_ns[start]) / 1e9 if k else np.zeros(0),
        cols.SAMPLES: (end - start).astype(np.int64),
        cols.POSITION: position if position is not None else [None] * k,
        cols.REPETITION: repetition if repetition is not None else [None] * k,
    }
    for i in range(3):
        data[cols.MEAN[i]] = mean[:, i] + ref[i]
        data[cols.STD[i]] = np.sqrt(var[:, i])
    return cols.STATIC_INTERVALS.table(data)


def detect_static(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    params: StaticParams = StaticParams(),  # noqa: B008 - frozen dataclass
    allowed: np.ndarray | None = None,
) -> pa.Table:
    """Static intervals of a session, as a ``static_intervals`` table (one row per interval).

    ``stamp_ns`` int64 (n,) ns; ``specific_force`` (n, 3) m/s^2; ``angular_rate`` (n, 3) rad/s;
    ``allowed`` optional bool (n,) restricting where rest may be found. Intervals shorter than
    ``params.min_duration_s`` are dropped.
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    mask = static_mask(specific_force, angular_rate, sample_rate(stamp_ns), params, allowed)
    return intervals_from_mask(stamp_ns, specific_force, mask, params)


def intervals_from_mask(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    mask: np.ndarray,
    params: StaticParams = StaticParams(),  # noqa: B008 - frozen dataclass
) -> pa.Table:
    """The ``static_intervals`` table of the runs of ``mask`` (n,) bool (from
    :func:`static_mask`) that last at least ``params.min_duration_s``."""
    start, end = long_runs(stamp_ns, mask, params.min_duration_s)
    return interval_table(stamp_ns, specific_force, start, end)


def long_runs(
    stamp_ns: np.ndarray, mask: np.ndarray, min_duration_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the runs of True in ``mask`` (n,) that last at least
    ``min_duration_s`` (s) by ``stamp_ns`` (n,) int64 ns."""
    start, end = runs(mask)
    if len(start):
        long_enough = (stamp_ns[end - 1] - stamp_ns[start]) / 1e9 >= min_duration_s
        start, end = start[long_enough], end[long_enough]
    return start, end


def interval_mask(n: int, intervals: pa.Table) -> np.ndarray:
    """Boolean (n,) that is True inside the intervals of a ``static_intervals`` table."""
    return runs_mask(
        n, intervals[cols.START_INDEX].to_numpy(), intervals[cols.END_INDEX].to_numpy()
    )


def runs_mask(n: int, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Boolean (n,) that is True inside the runs ``[start, end)`` (sample indices)."""
    delta = np.zeros(n + 1, dtype=np.int64)
    np.add.at(delta, start, 1)
    np.add.at(delta, end, -1)
    return np.cumsum(delta[:-1]) > 0


def phase_mask(stamp_ns: np.ndarray, events: Events) -> np.ndarray | None:
    """Boolean (n,) True inside the phases marked ``static`` by ``phase`` events (each phase lasts
    until the next phase event) and before the first phase event (nothing was said there);
    ``None`` when the session has no phase events."""
    is_phase = (
        np.asarray(events.kind == PHASE_KIND, dtype=bool) if len(events) else np.zeros(0, bool)
    )
    if not is_phase.any():
        return None
    order = np.argsort(events.stamp_ns[is_phase], kind="stable")
    marks = events.stamp_ns[is_phase][order]
    static = np.asarray(events.label[is_phase][order] == STATIC_PHASE, dtype=bool)
    # index of the last phase mark at or before each sample (-1 before the first mark)
    idx = np.searchsorted(marks, np.asarray(stamp_ns, dtype=np.int64), side="right") - 1
    return np.where(idx >= 0, static[np.maximum(idx, 0)], True)


def reference_speed_at(
    stamp_ns: np.ndarray,
    speed_stamp_ns: np.ndarray,
    speed: np.ndarray,
    max_gap_s: float,
) -> np.ndarray:
    """A speed reference at the times ``stamp_ns`` (n,) int64 ns: ``speed`` (k,) m/s read at
    ``speed_stamp_ns`` (k,) ns, linearly interpolated when a reading lies within ``max_gap_s`` (s)
    on both sides, the nearer reading when only one side has one, NaN when no reading is within
    ``max_gap_s``. Shape (n,), m/s."""
    t = np.asarray(stamp_ns, dtype=np.int64)
    ts = np.asarray(speed_stamp_ns, dtype=np.int64)
    v = np.asarray(speed, dtype=np.float64)
    ok = np.isfinite(v)
    ts, v = ts[ok], v[ok]
    out = np.full(len(t), np.nan)
    if not len(ts) or not len(t):
        return out
    order = np.argsort(ts, kind="stable")
    ts, v = ts[order], v[order]
    nxt = np.searchsorted(ts, t, side="left")  # first reading at or after each sample
    prv = np.searchsorted(ts, t, side="right") - 1  # last reading at or before
    gap = np.int64(round(max_gap_s * 1e9))
    has_prv = (prv >= 0) & (t - ts[np.maximum(prv, 0)] <= gap)
    has_nxt = (nxt < len(ts)) & (ts[np.minimum(nxt, len(ts) - 1)] - t <= gap)
    both = has_prv & has_nxt
    out[both] = np.interp(t[both].astype(np.float64), ts.astype(np.float64), v)
    only_p = has_prv & ~has_nxt
    out[only_p] = v[prv[only_p]]
    only_n = has_nxt & ~has_prv
    out[only_n] = v[nxt[only_n]]
    return out


def reference_rest_mask(
    stamp_ns: np.ndarray,
    speed_stamp_ns: np.ndarray,
    speed: np.ndarray,
    resolution: np.ndarray | float = 0.0,
    params: StaticParams = StaticParams(),  # noqa: B008 - frozen dataclass
) -> np.ndarray:
    """Boolean (n,): False where a speed reference says the car moves, True elsewhere (at rest,
    or nothing known). The reference (:func:`reference_speed_at`, readings within
    ``params.reference_gap_s``) moves when it reads more than ``params.max_rest_speed`` m/s, or
    more than its own ``resolution`` (m/s, scalar or (k,)) if that is coarser.

    A reading counts from its own stamp: a sample before it (with no reading at or before it
    within the gap) is not ruled out by it. And a reading that says the car moves rules rest out
    only when another one within ``params.reference_gap_s`` before the sample says so too: one
    reading alone (a speedometer typed while the car stood, a wrong key) does not veto a rest the
    IMU sees on its own; a reference that streams (OBD, GPS) always has two."""
    t = np.asarray(stamp_ns, dtype=np.int64)
    ts = np.asarray(speed_stamp_ns, dtype=np.int64)
    v = np.asarray(speed, dtype=np.float64)
    value = reference_speed_at(t, ts, v, params.reference_gap_s)
    res = np.asarray(resolution, dtype=np.float64)
    res_max = float(np.nanmax(res)) if res.size and np.isfinite(res).any() else 0.0
    threshold = max(params.max_rest_speed, res_max)
    gap = np.int64(round(params.reference_gap_s * 1e9))
    moving_at = np.sort(ts[np.isfinite(v) & (v > threshold)])
    # readings that say it moves, at or before each sample and within the gap of it
    saying = np.searchsorted(moving_at, t, side="right") - np.searchsorted(moving_at, t - gap)
    return ~((value > threshold) & (saying >= 2))
