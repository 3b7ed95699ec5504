"""Estimate stage: accelerometer bias and scale factor.

From a **calibration session** (each axis held up and down, repeated): the static holds are found
by :mod:`imulog.pipeline.static`, labelled with their position from the ``/events`` marks when the
session has them and from the gravity direction when it does not, and then

- per axis and repetition (the paper's eqs. 3 and 4, errata fixed; an axis pointing up reads +g)::

      bias = (E_up + E_down) / 2          SF = (E_up - E_down) / (2 g) - 1

  with the mean and the sample standard deviation over the repetitions (the paper's Table 1);
- the full model ``out = M f + b`` by weighted least squares over every hold, where ``f`` is the
  specific force the hold's position implies (``+g`` along the axis that points up): ``M`` (3, 3)
  carries ``1 + SF`` on its diagonal and the misalignment / cross-axis terms off it. The residual is
  the RMS misfit of the hold means.

``g`` is the International Gravity Formula at the session's latitude and height
(:func:`imulog.schemas.earth.gravity`); when the session does not say, the default site is used and
a note says so.

From a **drive**: the in-run bias, the mean specific force over a static interval minus the
``(0, 0, g)`` a level sensor would read. On the forward and lateral axes this cannot separate a bias
from the gravity component of a tilt (``g sin(pitch)``); the mounting alignment in
:mod:`imulog.pipeline.correct` is what treats the static gravity direction as the vertical.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.pipeline.calibration import SIX_POSITION, Calibration
from imulog.pipeline.errors import CalibrationError
from imulog.pipeline.params import StaticParams
from imulog.pipeline.static import detect_static, interval_table
from imulog.schemas.earth import DEFAULT_HEIGHT_M, DEFAULT_LATITUDE_DEG, gravity
from imulog.schemas.events import POSITION_KIND, POSITIONS, parse_hold, position_axis
from imulog.schemas.session import Events, Session

#: A hold is labelled from gravity only if one axis carries at least this share of |f|.
DOMINANT_SHARE = 0.9


def site_gravity(latitude_deg: float | None, height_m: float | None) -> tuple[float, list[str]]:
    """g (m/s^2) at the site, and a note when the default latitude or height had to be used."""
    notes = []
    lat, h = latitude_deg, height_m
    if lat is None or not np.isfinite(lat):
        lat = DEFAULT_LATITUDE_DEG
        notes.append(f"session has no latitude: g from the default {DEFAULT_LATITUDE_DEG} deg")
    if h is None or not np.isfinite(h):
        h = DEFAULT_HEIGHT_M
        notes.append(f"session has no height: g from the default {DEFAULT_HEIGHT_M} m")
    g = float(gravity(lat, h))
    if notes:
        notes = [f"{n} (g = {g:.6f} m/s^2)" for n in notes]
    return g, notes


def position_from_gravity(mean: np.ndarray) -> list[str | None]:
    """Position label of each hold from its mean specific force (k, 3) m/s^2: the axis that
    carries the gravity reading and its sign; ``None`` when no axis carries most of it."""
    mean = np.asarray(mean, dtype=np.float64).reshape(-1, 3)
    if not len(mean):
        return []
    axis = np.argmax(np.abs(mean), axis=1)
    comp = mean[np.arange(len(mean)), axis]
    share = np.abs(comp) / np.maximum(np.linalg.norm(mean, axis=1), 1e-12)
    names = np.array(POSITIONS).reshape(3, 2)[:, ::-1]  # per axis: (down, up)
    labels = names[axis, (comp > 0).astype(int)]
    return [
        str(lab) if ok else None for lab, ok in zip(labels, share >= DOMINANT_SHARE, strict=True)
    ]


@dataclass
class HoldLabels:
    """Position labels of static intervals, and what was noticed while labelling."""

    position: list[str | None]
    repetition: list[int | None]
    notes: list[str] = field(default_factory=list)


def _event_holds(events: Events) -> tuple[np.ndarray, np.ndarray, list[str], list[int]]:
    """Spans ``[start, end)`` (ns) of the position marks, with labels and repetition numbers."""
    is_pos = (
        np.asarray(events.kind == POSITION_KIND, dtype=bool) if len(events) else np.zeros(0, bool)
    )
    order = np.argsort(events.stamp_ns[is_pos], kind="stable")
    stamps = events.stamp_ns[is_pos][order]
    labels = [str(v) for v in events.label[is_pos][order]]
    texts = [str(v) for v in events.text[is_pos][order]]
    ends = np.append(stamps[1:], np.iinfo(np.int64).max)[: len(stamps)]
    starts_k, ends_k, labels_k, reps_k = [], [], [], []
    seen: dict[str, int] = {}
    for start, end, label, text in zip(stamps, ends, labels, texts, strict=True):
        if label not in POSITIONS:
            continue  # "moving" and anything else end the previous hold
        seen[label] = seen.get(label, 0) + 1
        rep = parse_hold(text).rep
        starts_k.append(start)
        ends_k.append(end)
        labels_k.append(label)
        reps_k.append(rep if rep is not None else seen[label])
    return np.array(starts_k, np.int64), np.array(ends_k, np.int64), labels_k, reps_k


def label_holds(intervals: pa.Table, events: Events) -> HoldLabels:
    """Label each static interval with its calibration position and repetition.

    With ``position`` events, an interval takes the label of the mark whose span holds its middle;
    an interval whose gravity reading contradicts its mark is left out (with a note). Without them,
    the label comes from the gravity direction, consecutive intervals with one label are one hold,
    and holds of a label are numbered in time order.
    """
    mean = (
        np.column_stack([intervals[m].to_numpy() for m in cols.MEAN])
        if intervals.num_rows
        else np.zeros((0, 3))
    )
    from_gravity = position_from_gravity(mean)
    starts, ends, labels, reps = _event_holds(events)
    notes: list[str] = []
    if len(starts):
        mid = (intervals[cols.START_NS].to_numpy() + intervals[cols.END_NS].to_numpy()) // 2
        idx = np.searchsorted(starts, mid, side="right") - 1
        position: list[str | None] = []
        repetition: list[int | None] = []
        for k, i in enumerate(idx):
            if i < 0 or mid[k] >= ends[i]:
                position.append(None)
                repetition.append(None)
                continue
            if from_gravity[k] != labels[i]:
                notes.append(
                    f"hold marked {labels[i]} (rep {reps[i]}) reads gravity as "
                    f"{from_gravity[k] or 'no axis'}: left out"
                )
                position.append(None)
                repetition.append(None)
                continue
            position.append(labels[i])
            repetition.append(reps[i])
        return HoldLabels(position, repetition, notes)
    position = list(from_gravity)
    repetition = []
    count: dict[str, int] = {}
    previous = None
    for label in position:
        if label is None:
            repetition.append(None)
            continue
        if label != previous:
            count[label] = count.get(label, 0) + 1
        previous = label
        repetition.append(count[label])
    unlabelled = sum(p is None for p in position)
    notes.append("no position marks in /events: positions found from the gravity direction")
    if unlabelled:
        notes.append(f"{unlabelled} static interval(s) with no axis along gravity left out")
    return HoldLabels(position, repetition, notes)


def calibration_holds(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    events: Events,
    params: StaticParams = StaticParams(),  # noqa: B008 - frozen dataclass
) -> tuple[pa.Table, list[str]]:
    """The labelled static holds of a calibration session (a ``static_intervals`` table with
    ``position`` and ``repetition``; unlabelled intervals dropped) and the labelling notes.
    Shapes as :func:`imulog.pipeline.static.detect_static`."""
    found = detect_static(stamp_ns, specific_force, angular_rate, params)
    labels = label_holds(found, events)
    keep = np.array([p is not None for p in labels.position], dtype=bool)
    start = found[cols.START_INDEX].to_numpy()[keep]
    end = found[cols.END_INDEX].to_numpy()[keep]
    pos = [p for p, k in zip(labels.position, keep, strict=True) if k]
    rep = [r for r, k in zip(labels.repetition, keep, strict=True) if k]
    return interval_table(
        np.asarray(stamp_ns, np.int64), specific_force, start, end, pos, rep
    ), labels.notes


def _hold_means(holds: pa.Table) -> tuple[list[tuple[str, int]], np.ndarray, np.ndarray]:
    """Sample-weighted mean specific force per (position, repetition): keys, means (k, 3), counts."""
    pos = holds[cols.POSITION].to_pylist()
    rep = holds[cols.REPETITION].to_pylist()
    n = holds[cols.SAMPLES].to_numpy().astype(np.float64)
    mean = (
        np.column_stack([holds[m].to_numpy() for m in cols.MEAN])
        if holds.num_rows
        else np.zeros((0, 3))
    )
    keys = sorted(set(zip(pos, rep, strict=True)), key=lambda k: (k[1], k[0]))
    index = {k: i for i, k in enumerate(keys)}
    group = np.array([index[k] for k in zip(pos, rep, strict=True)], dtype=np.int64)
    counts = np.bincount(group, weights=n, minlength=len(keys))
    sums = (
        np.column_stack(
            [np.bincount(group, weights=n * mean[:, i], minlength=len(keys)) for i in range(3)]
        )
        if len(keys)
        else np.zeros((0, 3))
    )
    return keys, sums / np.maximum(counts, 1)[:, None], counts


def six_position(holds: pa.Table, g: float) -> pa.Table:
    """Per-axis, per-repetition up/down estimate (``calibration_repetitions`` table).

    ``holds``: labelled ``static_intervals`` table; ``g`` m/s^2. A repetition of an axis needs both
    its up and its down hold. ``bias = (E_up + E_down)/2`` (m/s^2), ``SF = (E_up - E_down)/(2 g) - 1``.
    """
    keys, means, counts = _hold_means(holds)
    lookup = {k: (means[i], counts[i]) for i, k in enumerate(keys)}
    rows: dict[str, list] = {n: [] for n in cols.REPETITION_TABLE.names}
    for i, axis in enumerate(cols.AXES):
        reps = sorted(
            {r for (p, r) in keys if p == f"{axis}_up"}
            & {r for (p, r) in keys if p == f"{axis}_down"}
        )
        for r in reps:
            up, n_up = lookup[(f"{axis}_up", r)]
            down, n_down = lookup[(f"{axis}_down", r)]
            rows[cols.AXIS].append(axis)
            rows[cols.REPETITION].append(r)
            rows[cols.UP_MEAN].append(up[i])
            rows[cols.DOWN_MEAN].append(down[i])
            rows[cols.UP_SAMPLES].append(int(n_up))
            rows[cols.DOWN_SAMPLES].append(int(n_down))
            rows[cols.BIAS].append((up[i] + down[i]) / 2)
            rows[cols.SCALE_FACTOR].append((up[i] - down[i]) / (2 * g) - 1)
    return cols.REPETITION_TABLE.table(rows)


def fit_matrix(holds: pa.Table, g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares fit of ``out = M f + b`` over the holds (weighted by their sample counts).

    Returns ``M`` (3, 3), ``b`` (3,) m/s^2 and the per-axis RMS residual of the hold means (3,)
    m/s^2. Needs all six positions; otherwise everything is NaN.
    """
    keys, means, counts = _hold_means(holds)
    if {p for p, _ in keys} != set(POSITIONS):
        return np.full((3, 3), np.nan), np.full(3, np.nan), np.full(3, np.nan)
    truth = np.zeros((len(keys), 3))
    for k, (p, _) in enumerate(keys):
        axis, sign = position_axis(p)
        truth[k, axis] = sign * g
    design = np.column_stack([truth, np.ones(len(keys))])
    w = np.sqrt(counts)[:, None]
    solution, *_ = np.linalg.lstsq(design * w, means * w, rcond=None)
    residual = means - design @ solution
    return solution[:3].T.copy(), solution[3].copy(), np.sqrt(np.mean(residual**2, axis=0))


def estimate_calibration(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    events: Events,
    g: float,
    params: StaticParams = StaticParams(),  # noqa: B008 - frozen dataclass
    source: str = "",
) -> Calibration:
    """The full calibration of one calibration session. ``stamp_ns`` int64 (n,) ns,
    ``specific_force`` (n, 3) m/s^2, ``angular_rate`` (n, 3) rad/s, ``g`` m/s^2.

    Raises:
        CalibrationError: no complete up/down pair for some axis.
    """
    holds, notes = calibration_holds(stamp_ns, specific_force, angular_rate, events, params)
    reps = six_position(holds, g)
    axis = np.array(reps[cols.AXIS].to_pylist(), dtype=object)
    bias, sf = reps[cols.BIAS].to_numpy(), reps[cols.SCALE_FACTOR].to_numpy()
    out = {k: np.full(3, np.nan) for k in ("b", "sf", "bd", "sfd")}
    count = np.zeros(3, dtype=np.int64)
    for i, a in enumerate(cols.AXES):
        sel = axis == a
        count[i] = int(sel.sum())
        if not count[i]:
            found = sorted({str(p) for p in holds[cols.POSITION].to_pylist()})
            raise CalibrationError(
                source or "calibration session",
                f"no complete {a}_up/{a}_down pair among the static holds "
                f"(found: {', '.join(found) or 'none'})",
            )
        out["b"][i], out["sf"][i] = bias[sel].mean(), sf[sel].mean()
        if count[i] > 1:
            out["bd"][i], out["sfd"][i] = bias[sel].std(ddof=1), sf[sel].std(ddof=1)
    matrix, matrix_bias, residual = fit_matrix(holds, g)
    if not np.isfinite(matrix).all():
        notes.append("not all six positions held: no 3x3 matrix")
    return Calibration(
        bias=out["b"],
        scale_factor=out["sf"],
        bias_deviation=out["bd"],
        scale_factor_deviation=out["sfd"],
        repetitions=count,
        matrix=matrix,
        matrix_bias=matrix_bias,
        residual=residual,
        gravity=g,
        source=source,
        method=SIX_POSITION,
        start_ns=int(stamp_ns[0]) if len(stamp_ns) else None,
        notes=notes,
        repetition_table=reps,
        holds=holds,
    )


def calibrate_session(
    session: Session,
    params: StaticParams = StaticParams(),  # noqa: B008 - frozen dataclass
    source: str | None = None,
    gravity: float | None = None,
) -> Calibration:
    """:func:`estimate_calibration` of a calibration session, with g from its own metadata, or
    ``gravity`` (m/s^2) when given."""
    if gravity is None:
        g, notes = site_gravity(session.metadata.latitude_deg, session.metadata.height_m)
    else:
        g, notes = float(gravity), [f"g = {float(gravity)} m/s^2 given"]
    where = source if source is not None else str(session.path or "calibration session")
    imu = session.imu
    try:
        cal = estimate_calibration(
            imu.stamp_ns, imu.specific_force, imu.angular_rate, session.events, g, params, where
        )
    except CalibrationError as err:
        instead = not_a_calibration(session, where)
        if instead is None:
            raise
        raise instead from err
    cal.notes = notes + cal.notes
    if session.metadata.kind and session.metadata.kind != "calibration":
        cal.notes.append(f"session kind is {session.metadata.kind!r}, not 'calibration'")
    return cal


def not_a_calibration(session: Session, where: str) -> CalibrationError | None:
    """The error to give instead of "no estimate" when the session's metadata says it is not a
    calibration session at all (a drive); ``None`` when it does not say so."""
    kind = session.metadata.kind
    if not kind or kind == "calibration":
        return None
    return CalibrationError(
        where,
        f"is a {kind} session (its metadata kind is {kind!r}), not a "
        f"calibration session (such as one recorded with "
        f"`imulog record --calibration`)",
    )


def in_run_bias(specific_force: np.ndarray, mask: np.ndarray, g: float) -> np.ndarray:
    """In-run bias (3,) m/s^2: the mean specific force over the samples where ``mask`` (n,) is
    True, minus the ``(0, 0, g)`` a level sensor at rest reads. NaN when ``mask`` is empty.
    ``specific_force`` (n, 3) m/s^2. On x and y this includes any tilt (``g sin(angle)``)."""
    f = np.asarray(specific_force, dtype=np.float64)[np.asarray(mask, dtype=bool)]
    if not len(f):
        return np.full(3, np.nan)
    return f.mean(axis=0) - np.array([0.0, 0.0, g])
