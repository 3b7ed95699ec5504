"""``imulog info FILE...``: what is in a session file."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from imulog.cli.common import EXIT_USER_ERROR
from imulog.schemas import read_session, topics
from imulog.schemas.errors import ImulogError, one_line
from imulog.schemas.summary import describe, event_text

_MAX_EVENTS_SHOWN = 12


def _print_text(d: dict[str, Any]) -> None:
    """The description as text; whatever the file holds (metadata, event texts, topic names) is
    printed with its control characters escaped, so a file cannot drive the terminal."""

    def echo(text: str) -> None:
        click.echo(one_line(text))

    echo(f"{d['file']}")
    if d.get("raw_bytes_only"):
        protocol = d["metadata"].get("protocol") or "?"
        echo(
            f"  WARNING   raw bytes only ({d['topics'][topics.RAW_BYTES]['bytes']} bytes): no "
            f"{protocol} frame was parsed while recording (wrong --protocol or --baud?); "
            f"imulog reparse {d['file']} --protocol P -o OUT.mcap reads them again"
        )
    echo(f"  kind      {d['kind']}")
    echo(f"  start     {d['start']}")
    echo(f"  duration  {d['duration_s']:.1f} s")
    if d["loss"]:
        echo(f"  WARNING   {d['loss']}")
    echo("  topics")
    for topic, row in d["topics"].items():
        rate = f"{row['rate_hz']:.2f} Hz" if row["rate_hz"] else "-"
        size = f"  ({row['bytes']} bytes)" if "bytes" in row else ""
        echo(f"    {topic:<22} {row['count']:>9}  {rate}{size}")
    gaps = d["imu_gaps"]
    echo(f"  imu gaps  {len(gaps)}" + (":" if gaps else ""))
    for g in gaps[:_MAX_EVENTS_SHOWN]:
        echo(f"    at {g['at_s']:.3f} s: {g['length_s']:.3f} s ({g['missing']} frames missing)")
    events = d["events"]
    echo(f"  events    {len(events)}" + (":" if events else ""))
    for e in events[:_MAX_EVENTS_SHOWN]:
        echo(f"    {e['at_s']:>9.3f} s  {e['kind']:<9} {e['label']:<10} {event_text(e)}")
    if len(events) > _MAX_EVENTS_SHOWN:
        echo(f"    ... {len(events) - _MAX_EVENTS_SHOWN} more (--json shows all)")
    echo("  metadata")
    for key, value in d["metadata"].items():
        if value is not None and value != "":
            echo(f"    {key:<15} {value}")


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="One JSON object per file, one per line.")
def info(files: tuple[Path, ...], as_json: bool) -> None:
    """Show what is in session FILES: kind, start, duration, topics and rates, IMU gaps, events
    (seconds from the start; ISO UTC in --json), metadata. A file that holds only raw bytes (the
    wrong --protocol) says so and how to read them again (imulog reparse). A file that cannot be
    read is reported in one line; the others are still shown."""
    failed = 0
    for path in files:
        try:
            session = read_session(path, raw_bytes=True, require_imu=False)
            if not len(session.imu) and not len(session.raw_bytes):  # nothing of ours at all
                read_session(path, raw_bytes=True)  # raises: no /imu/data_raw, not a session?
            d = describe(session)
        except ImulogError as err:
            click.echo(f"imulog: error: {one_line(str(err))}", err=True)
            failed += 1
            continue
        if as_json:
            click.echo(json.dumps(d))
        else:
            _print_text(d)
    if failed:
        sys.exit(EXIT_USER_ERROR)
