"""``imulog reparse``: parse a session's raw bytes again (a fixed parser, or the right protocol)."""

from __future__ import annotations

from pathlib import Path

import click

from imulog.cli.common import reports_errors
from imulog.cli.parser_options import CLOCK, COLUMNS, PROTOCOL, parser_config


@click.command("reparse")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@PROTOCOL
@COLUMNS
@click.option(
    "--port",
    default=None,
    metavar="NAME",
    help="The port whose raw bytes are the IMU's (default: the recorded --device, or the only one).",
)
@CLOCK
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="The session file to write (.mcap).",
)
@click.option("--force", is_flag=True, help="Overwrite OUTPUT if it exists.")
@reports_errors
def reparse(
    file: Path,
    protocol: str,
    columns: str | None,
    port: str | None,
    clock: str,
    output: Path,
    force: bool,
) -> None:
    """Parse the IMU bytes FILE keeps in /imu/raw_bytes again as PROTOCOL and write OUTPUT: new
    IMU and magnetometer frames, every other topic and the metadata copied."""
    from imulog.recorder.offline.reparse import reparse as reparse_file

    options = parser_config(protocol, columns)
    result = reparse_file(
        file, output, protocol, options, port=port, device_clock=clock == "device", force=force
    )
    click.echo(result.describe())
