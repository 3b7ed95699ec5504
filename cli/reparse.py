"""``imulog reparse``: parse a session's raw bytes again (a fixed parser, or the right protocol)."""

from __future__ import annotations

from pathlib import Path

import click

from imulog.cli.common import reports_errors
from imulog.recorder.drivers import parse_options
from imulog.recorder.recording import PROTOCOLS
from imulog.schemas.errors import InputError


@click.command("reparse")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--protocol", type=click.Choice(PROTOCOLS), required=True, help="IMU protocol.")
@click.option(
    "--columns",
    default=None,
    metavar="MAP",
    help="csv only: column map, e.g. 't_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6', optionally "
    "followed by scales to SI units, e.g. ';acc_scale=9.80665;gyro_scale=0.0174533'.",
)
@click.option(
    "--port",
    default=None,
    metavar="NAME",
    help="The port whose raw bytes are the IMU's (default: the recorded --device, or the only one).",
)
@click.option(
    "--clock",
    type=click.Choice(["anchored", "device"]),
    default="anchored",
    show_default=True,
    help="Stamps as imulog record --clock: device time anchored to the host clock, or device "
    "time plus a fixed offset.",
)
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
    from imulog.recorder.reparse import reparse as reparse_file

    options: dict[str, object] = {}
    if protocol == "csv":
        if not columns:
            raise InputError("--columns", "the csv protocol needs a column map")
        options = parse_options("csv", f"columns={columns}")
    elif columns:
        raise InputError("--columns", "only for --protocol csv")
    result = reparse_file(
        file, output, protocol, options, port=port, device_clock=clock == "device", force=force
    )
    click.echo(result.describe())
