"""``imulog simulate SCENARIO --serve PROTOCOL``: a device emulator streaming the simulated session.

Not a command of its own: :func:`serve_options` adds the options to ``imulog simulate`` and
:func:`serve_session` runs when ``--serve`` is given. The emulator opens a pseudo-terminal (prints
its slave path, or ``--link PATH``, a stable symlink to it) or, for ``motionnode``, a TCP port
(prints ``host:port``), and streams the session in real time or ``--speedup 10x`` faster.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from imulog.recorder.simulation.emulator import (
    SERVE_PROTOCOLS,
    Faults,
    build_emulator,
    check_link,
    parse_speedup,
    serve,
    truth_speed_track,
)
from imulog.schemas.errors import InputError

SERVE_OPTION_NAMES = (
    "serve",
    "speedup",
    "link",
    "port",
    "gps_rate",
    "garbage",
    "bit_flips",
    "drop_bytes",
    "fault_seed",
    "disconnect_after",
    "reconnect_after",
)


def serve_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """The ``--serve`` options of ``imulog simulate``."""
    options = [
        click.option(
            "--serve",
            type=click.Choice(SERVE_PROTOCOLS),
            default=None,
            help="Instead of writing a file, emulate a device streaming the session in "
            "this protocol (a pty; TCP for motionnode).",
        ),
        click.option(
            "--speedup",
            default="1x",
            show_default=True,
            metavar="FACTOR",
            help="--serve: session seconds per real second, e.g. 10x, or max.",
        ),
        click.option(
            "--link",
            type=click.Path(dir_okay=False, path_type=Path),
            default=None,
            help="--serve: a stable symlink to the pty (survives --disconnect-after).",
        ),
        click.option(
            "--port",
            type=click.IntRange(0, 65535),
            default=0,
            help="--serve motionnode: TCP port (default: any free one).",
        ),
        click.option(
            "--gps-rate",
            type=click.FloatRange(0.1, 50.0),
            default=1.0,
            show_default=True,
            help="--serve nmea: fixes per second.",
        ),
        click.option(
            "--garbage",
            type=click.FloatRange(0.0, 1.0),
            default=0.0,
            help="--serve: probability per frame of a burst of random bytes.",
        ),
        click.option(
            "--bit-flips",
            type=click.FloatRange(0.0, 1.0),
            default=0.0,
            help="--serve: probability per byte of a flipped bit.",
        ),
        click.option(
            "--drop-bytes",
            type=click.FloatRange(0.0, 1.0),
            default=0.0,
            help="--serve: probability per byte of losing it.",
        ),
        click.option("--fault-seed", type=int, default=0, help="--serve: seed of the faults."),
        click.option(
            "--disconnect-after",
            type=click.FloatRange(0.0, None),
            default=None,
            metavar="S",
            help="--serve: unplug after S session seconds.",
        ),
        click.option(
            "--reconnect-after",
            type=click.FloatRange(0.0, None),
            default=1.0,
            show_default=True,
            metavar="S",
            help="--serve: come back after S real seconds.",
        ),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def check_serve_options(**options: Any) -> float:
    """The ``--speedup`` factor, checked before anything is simulated.

    Raises:
        InputError: ``--speedup`` is not a positive factor or ``max``.
        DeviceError: ``--link`` names something other than an emulator's old symlink.
    """
    if options.get("link") is not None:
        check_link(Path(options["link"]))  # before anything is simulated
    try:
        return parse_speedup(str(options["speedup"]))
    except ValueError as err:
        raise InputError("--speedup", str(err)) from None


def serve_session(sim: Any, **options: Any) -> None:
    """Emulate ``options["serve"]`` streaming the simulated session ``sim`` (blocks)."""
    rate = check_serve_options(**options)
    faults = Faults(
        garbage=options["garbage"],
        bit_flips=options["bit_flips"],
        drop_bytes=options["drop_bytes"],
        seed=options["fault_seed"],
    )
    emulator = build_emulator(
        options["serve"],
        sim.session,
        rate=rate,
        track=truth_speed_track(sim.truth),
        faults=faults if faults.any else None,
        link=options["link"],
        port=options["port"],
        gps_rate_hz=options["gps_rate"],
        disconnect_after_s=options["disconnect_after"],
        reconnect_after_s=options["reconnect_after"],
    )
    kind = "TCP" if emulator.transport == "tcp" else "pty"

    def announce(address: str) -> None:
        click.echo(address)
        click.echo(
            f"imulog: serving {options['serve']} on {kind} {address}: "
            f"{sim.session.duration_s:.0f} s of session at {options['speedup']}; "
            "Ctrl-C stops",
            err=True,
        )

    with contextlib.suppress(KeyboardInterrupt):
        serve(emulator, announce)
