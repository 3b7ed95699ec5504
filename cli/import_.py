"""``imulog import csv MAPPING.toml -o OUT.mcap``: CSV logs into a session file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import click

from imulog.cli.common import reports_errors
from imulog.recorder.csv_import import import_csv
from imulog.schemas.errors import InputError
from imulog.schemas.writer import write_session


@click.group("import")
def import_() -> None:
    """Turn logs made by other tools into session files."""


@import_.command("csv")
@click.argument("mapping", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True,
              help="Session file to write (.mcap).")  # fmt: skip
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
    if output.exists() and not force:
        raise InputError(str(output), "exists (use --force to replace it)")
    if output.is_dir():
        raise InputError(str(output), "is a folder; give the path of the .mcap file")
    session = import_csv(mapping, data_dir)
    output.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{output.name}.", suffix=".part", dir=output.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; a session file is not
    try:
        write_session(tmp, session)
        os.replace(tmp, output)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    refs = ", ".join(f"{t} {len(r)}" for t, r in {**session.speed, **session.distance}.items())
    click.echo(f"{output}: {len(session.imu)} IMU frames at {session.metadata.rate_hz:.2f} Hz, "
               f"{session.duration_s:.1f} s" + (f"; {refs}" if refs else ""))  # fmt: skip


# cli/main.py registers the attribute named like the module without its trailing underscore.
