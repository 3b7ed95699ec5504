"""The options that choose and set up an IMU parser, shared by ``imulog record`` and
``imulog reparse``: ``--protocol``, ``--columns`` (plain CSV) and ``--clock``."""

from __future__ import annotations

from typing import Any

import click

from imulog.recorder.drivers import PROTOCOLS, parse_options
from imulog.schemas.errors import InputError
from imulog.schemas.units import STANDARD_GRAVITY

PROTOCOL = click.option(
    "--protocol", type=click.Choice(tuple(PROTOCOLS)), required=True, help="IMU protocol."
)
COLUMNS = click.option(
    "--columns",
    default=None,
    metavar="MAP",
    help="csv only: column map, e.g. 't_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6', optionally "
    f"followed by scales to SI units, e.g. ';acc_scale={STANDARD_GRAVITY};gyro_scale=0.0174533'.",
)
CLOCK = click.option(
    "--clock",
    type=click.Choice(["anchored", "device"]),
    default="anchored",
    show_default=True,
    help="Stamps: device time anchored to the host clock (follows it), or device time "
    "plus a fixed offset (keeps the device's spacing exactly).",
)


def parser_config(protocol: str, columns: str | None) -> dict[str, Any]:
    """The parser options of ``--protocol`` and ``--columns``.

    Raises:
        InputError: csv without a column map, a column map for another protocol, or a bad map.
    """
    if protocol == "csv":
        if not columns:
            raise InputError("--columns", "the csv protocol needs a column map")
        return parse_options("csv", f"columns={columns}")  # "map[;acc_scale=...;...]"
    if columns:
        raise InputError("--columns", "only for --protocol csv")
    return {}
