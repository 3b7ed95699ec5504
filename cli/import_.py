"""``imulog import csv MAPPING.toml -o OUT.mcap``: CSV logs into a session file."""

from __future__ import annotations

from pathlib import Path

import click

from imulog.cli.common import reports_errors
from imulog.recorder.offline.csv_session import import_csv
from imulog.recorder.outputs import check_output, write_atomically
from imulog.schemas.writer import write_session


@click.group("import")
def import_() -> None:
    """Turn logs made by other tools into session files."""


@import_.command("csv")
@click.argument("mapping", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    required=True,
    help="Session file to write (.mcap).",
)
@click.option(
    "--data-dir",
    type=click.Path(path_type=Path),
    help="Folder the mapping's CSV paths are relative to (default: the mapping's folder).",
)
@click.option("--force", is_flag=True, help="Replace OUTPUT if it exists.")
@reports_errors
def csv(mapping: Path, output: Path, data_dir: Path | None, force: bool) -> None:
    """Import the CSV files described by MAPPING (a TOML file, see docs/import.md) into one
    session file. Nothing is resampled; units become SI; the sensor axes are rotated into the
    vehicle frame when the mapping says how the sensor sits."""
    check_output(output, force=force)
    session = import_csv(mapping, data_dir)
    write_atomically(output, lambda tmp: write_session(tmp, session))
    refs = ", ".join(f"{t} {len(r)}" for t, r in {**session.speed, **session.distance}.items())
    click.echo(
        f"{output}: {len(session.imu)} IMU frames at {session.metadata.rate_hz:.2f} Hz, "
        f"{session.duration_s:.1f} s" + (f"; {refs}" if refs else "")
    )


# cli/main.py registers the attribute named like the module without its trailing underscore.
