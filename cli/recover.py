"""``imulog recover``: a complete indexed copy of a session cut short by a crash."""

from __future__ import annotations

from pathlib import Path

import click

from imulog.cli.common import reports_errors
from imulog.recorder.offline.recovery import recover as recover_file


@click.command("recover")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Where to write the copy (default: beside FILE, its name with .recovered before "
    ".mcap: drive.mcap -> drive.recovered.mcap; imulog process then reads the copy and leaves "
    "drive.mcap out).",
)
@click.option("--force", is_flag=True, help="Overwrite OUTPUT if it exists.")
@reports_errors
def recover(file: Path, output: Path | None, force: bool) -> None:
    """Write a complete, indexed copy of FILE (every complete chunk of it) and say what was lost."""
    click.echo(recover_file(file, output, force=force).describe())
