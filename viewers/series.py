"""Series for rerun: whole columns of a table or of arrays sent with one ``rr.send_columns`` call
each, on the ``time`` (duration since the drive's first sample) and ``sensor_time`` (UTC)
timelines, both from int64 ns; the events as a text log and as marks on a curve.

Velocity is plotted in km/h (the edge of the program, where people read it; ``KMH_PER_MPS``),
everything else in the pipeline's SI units.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa
import rerun as rr

from imulog.schemas.events import GAP_KIND
from imulog.schemas.session import Events
from imulog.viewers import entities as ent

#: Text log level per kind of event (anything else: INFO).
_LEVELS = {GAP_KIND: rr.TextLogLevel.WARN}


def column(table: pa.Table, name: str) -> np.ndarray:
    """The column ``name`` of ``table`` as a numpy array (nulls as NaN in a float column)."""
    return table[name].to_numpy(zero_copy_only=False)


def span(parts: Sequence[np.ndarray]) -> tuple[float, float] | None:
    """(lowest, highest) finite value of ``parts``; ``None`` when none is finite."""
    values = (
        np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1) for p in parts])
        if parts
        else np.empty(0)
    )
    values = values[np.isfinite(values)]
    return (float(values.min()), float(values.max())) if len(values) else None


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


def send_scalars(
    rec: rr.RecordingStream,
    entity: str,
    stamp_ns: np.ndarray,
    values: np.ndarray,
    start_ns: int,
    sensor_time: bool = True,
) -> None:
    """One whole column (n,) or (n, k) of scalars on ``entity``; nothing when it is empty."""
    if len(stamp_ns) == 0:
        return
    rec.send_columns(
        entity,
        indexes=time_columns(stamp_ns, start_ns, sensor_time),
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
    )


def mark_names(events: Events) -> list[str]:
    """The name of each event's mark: its label, else its kind."""
    return [
        str(label) if label else str(kind)
        for kind, label in zip(events.kind, events.label, strict=True)
    ]


def event_lines(events: Events) -> list[str]:
    """Each event as a line of the text log: ``kind label: text``."""
    return [
        f"{kind} {label}".strip() + (f": {body}" if body else "")
        for kind, label, body in zip(events.kind, events.label, events.text, strict=True)
    ]


def send_events(
    rec: rr.RecordingStream,
    events: Events,
    start_ns: int,
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
) -> None:
    """The events as a text log on ``/events``, and as marks on each curve of ``curves``
    (plot entity -> (stamp_ns, values)): one series per kind of event, at the curve's value."""
    if len(events) == 0:
        return
    stamp = events.stamp_ns
    text = event_lines(events)
    levels = [_LEVELS.get(str(k), rr.TextLogLevel.INFO) for k in events.kind]
    rec.send_columns(
        ent.EVENTS,
        indexes=time_columns(stamp, start_ns),
        columns=rr.TextLog.columns(text=text, level=levels),
    )
    names = np.array(mark_names(events), dtype=object)
    for plot, (curve_ns, curve) in curves.items():
        if len(curve_ns) == 0:
            continue
        at = np.interp(
            (stamp - start_ns).astype(np.float64), (curve_ns - start_ns).astype(np.float64), curve
        )
        for mark in dict.fromkeys(names.tolist()):
            sel = names == mark
            send_scalars(rec, ent.event_marks(plot, mark), stamp[sel], at[sel], start_ns)
