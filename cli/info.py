"""``imulog info FILE...``: what is in a session file."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from imulog.cli.common import EXIT_USER_ERROR
from imulog.schemas import read_session
from imulog.schemas.errors import ImulogError
from imulog.schemas.summary import describe

_MAX_EVENTS_SHOWN = 12


def _print_text(d: dict[str, Any]) -> None:
    click.echo(f"{d['file']}")
    click.echo(f"  kind      {d['kind']}")
    click.echo(f"  start     {d['start']}")
    click.echo(f"  duration  {d['duration_s']:.1f} s")
    if d["loss"]:
        click.echo(f"  WARNING   {d['loss']}")
    click.echo("  topics")
    for topic, row in d["topics"].items():
        rate = f"{row['rate_hz']:.2f} Hz" if row["rate_hz"] else "-"
        size = f"  ({row['bytes']} bytes)" if "bytes" in row else ""
        click.echo(f"    {topic:<22} {row['count']:>9}  {rate}{size}")
    gaps = d["imu_gaps"]
    click.echo(f"  imu gaps  {len(gaps)}" + (":" if gaps else ""))
    for g in gaps[:_MAX_EVENTS_SHOWN]:
        click.echo(
            f"    at {g['at_s']:.3f} s: {g['length_s']:.3f} s ({g['missing']} frames missing)"
        )
    events = d["events"]
    click.echo(f"  events    {len(events)}" + (":" if events else ""))
    for e in events[:_MAX_EVENTS_SHOWN]:
        click.echo(f"    {e['at_s']:>9.3f} s  {e['kind']:<9} {e['label']:<10} {e['text']}")
    if len(events) > _MAX_EVENTS_SHOWN:
        click.echo(f"    ... {len(events) - _MAX_EVENTS_SHOWN} more (--json shows all)")
    click.echo("  metadata")
    for key, value in d["metadata"].items():
        if value:
            click.echo(f"    {key:<15} {value}")


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="One JSON object per file, one per line.")
def info(files: tuple[Path, ...], as_json: bool) -> None:
    """Show what is in session FILES: kind, start, duration, topics and rates, IMU gaps, events,
    metadata. A file that cannot be read is reported in one line; the others are still shown."""
    failed = 0
    for path in files:
        try:
            d = describe(read_session(path, raw_bytes=True))
        except ImulogError as err:
            click.echo(f"imulog: error: {err}", err=True)
            failed += 1
            continue
        if as_json:
            click.echo(json.dumps(d))
        else:
            _print_text(d)
    if failed:
        sys.exit(EXIT_USER_ERROR)
