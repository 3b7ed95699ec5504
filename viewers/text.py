"""The text of the views' panels (markdown): numbers, times and durations as table cells, markdown
tables, the events table. Values come from the pipeline's tables in SI units; a unit, where one
is shown, is the caller's."""

from __future__ import annotations

import math
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

from imulog.schemas.events import replace_hold_end
from imulog.schemas.session import Events

#: How each quality flag is shown (``summary.parquet``'s ``quality``).
QUALITY_SHOWN = {"ok": "ok", "doubtful": "⚠ DOUBTFUL", "unusable": "⛔ UNUSABLE"}


def number(value: Any) -> float:
    """``value`` as a float; NaN when it is missing or not a number."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    return math.nan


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


def clock(ns: int) -> str:
    """A duration (ns) as ``m:ss.s`` (``h:mm:ss.s`` from an hour; ``-`` before the start)."""
    sign = "-" if ns < 0 else ""
    tenths = round(abs(ns) / 1e8)
    s, t = divmod(tenths, 10)
    m, s = divmod(s, 60)
    h, m = divmod(m, 60)
    return f"{sign}{h}:{m:02d}:{s:02d}.{t}" if h else f"{sign}{m}:{s:02d}.{t}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A markdown table (cells escaped)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def events_markdown(events: Events, start_ns: int) -> str:
    """The events as a markdown table: time from the drive's start (``m:ss.s``), kind, label,
    text (an ``end=<ns>`` there as the time from the start too)."""
    if len(events) == 0:
        return "## Events\n\nNo events in the session.\n"
    rows = []
    for stamp, kind, label, text in zip(
        events.stamp_ns.tolist(), events.kind, events.label, events.text, strict=True
    ):
        body = replace_hold_end(str(text), lambda end_ns: f"end={clock(end_ns - start_ns)}")
        rows.append([clock(int(stamp) - start_ns), str(kind), str(label), body])
    return "## Events\n\n" + markdown_table(["time", "kind", "label", "text"], rows) + "\n"
