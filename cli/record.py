"""``imulog record``: record a drive (or a guided calibration) from a serial/TCP IMU into one MCAP."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click

from imulog.cli.common import reports_errors
from imulog.cli.parser_options import CLOCK, COLUMNS, PROTOCOL, parser_config
from imulog.recorder import recording
from imulog.recorder.annotations import HELP
from imulog.recorder.outputs import check_output
from imulog.recorder.recording import CalibrationOptions, RecordConfig
from imulog.recorder.status import Console
from imulog.schemas.session import SessionMetadata

if TYPE_CHECKING:
    from imulog.viewers.live import LiveView


@click.command("record", epilog=f"While recording, type: {HELP.removeprefix('keys: ')}")
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="The session file to write (.mcap).",
)
@click.option(
    "--device",
    required=True,
    metavar="PORT_OR_URL",
    help="IMU port: /dev/ttyUSB0, COM3, a pyserial URL, or host:port (motionnode).",
)
@PROTOCOL
@click.option(
    "--baud",
    type=click.IntRange(min=1),
    default=None,
    help="IMU baud rate (default: the protocol's).",
)
@COLUMNS
@click.option(
    "--obd", default=None, metavar="PORT", help="ELM327 OBD-II adapter (speed, odometer)."
)
@click.option("--obd-baud", type=click.IntRange(min=1), default=38400, show_default=True)
@click.option("--gps", default=None, metavar="PORT", help="NMEA GPS receiver (RMC/VTG speed).")
@click.option("--gps-baud", type=click.IntRange(min=1), default=9600, show_default=True)
@click.option(
    "--calibration", is_flag=True, help="Guided six-position calibration instead of a drive."
)
@click.option(
    "--repetitions",
    type=click.IntRange(1, 100),
    default=5,
    show_default=True,
    help="--calibration: rounds of the six positions.",
)
@click.option(
    "--hold",
    type=click.FloatRange(1.0, 3600.0),
    default=60.0,
    show_default=True,
    help="--calibration: seconds to hold each position still.",
)
@click.option(
    "--still-std",
    type=click.FloatRange(0.001, 10.0),
    default=0.1,
    show_default=True,
    help="--calibration: per-axis std (m/s^2) over 1 s below which the sensor is still.",
)
@click.option(
    "--rate-hz",
    type=click.FloatRange(0.1, 10000.0),
    default=None,
    help="The device's nominal output rate (metadata; spreads samples without a clock).",
)
@CLOCK
@click.option(
    "--duration",
    type=click.FloatRange(0.1, None),
    default=None,
    help="Stop after this many seconds (default: until Ctrl-C).",
)
@click.option("--vehicle", default="", help="Vehicle (metadata).")
@click.option("--sensor", default="", help="Sensor model (metadata; default: the protocol).")
@click.option(
    "--latitude",
    type=click.FloatRange(-90.0, 90.0),
    default=None,
    help="Latitude of the site (deg; for gravity).",
)
@click.option("--height", type=float, default=None, help="Height of the site (m; for gravity).")
@click.option("--notes", default="", help="Free text (metadata).")
@click.option(
    "--keyboard/--no-keyboard",
    default=None,
    help="Read annotations from stdin (default: when stdin is a terminal).",
)
@click.option("--force", is_flag=True, help="Overwrite OUTPUT if it exists.")
@click.option("-q", "--quiet", is_flag=True, help="No status line, messages or summary.")
@click.option(
    "--view",
    "view",
    flag_value="spawn",
    default=None,
    help="Stream the frames to a rerun viewer while recording (raw acceleration, gyro, and a "
    "running velocity once a static bias is known).",
)
@click.option(
    "--view-save",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Like --view, but write the live view to this .rrd file (no display needed).",
)
@reports_errors
def record(
    output: Path,
    device: str,
    protocol: str,
    baud: int | None,
    columns: str | None,
    obd: str | None,
    obd_baud: int,
    gps: str | None,
    gps_baud: int,
    calibration: bool,
    repetitions: int,
    hold: float,
    still_std: float,
    rate_hz: float | None,
    clock: str,
    duration: float | None,
    vehicle: str,
    sensor: str,
    latitude: float | None,
    height: float | None,
    notes: str,
    keyboard: bool | None,
    force: bool,
    quiet: bool,
    view: str | None,
    view_save: Path | None,
) -> None:
    """Record a session from an IMU (plus optional OBD-II and GPS references) into OUTPUT.

    Chunks are closed and synced twice a second; Ctrl-C, SIGTERM and SIGHUP finish the file. An
    unplugged device is reopened and the gap marked in /events.
    """
    check_output(output, force=force)
    options = parser_config(protocol, columns)
    use_keyboard = os.isatty(sys.stdin.fileno()) if keyboard is None else keyboard
    config = RecordConfig(
        output=output,
        device=device,
        protocol=protocol,
        baudrate=baud,
        parser_options=options,
        obd=obd,
        obd_baudrate=obd_baud,
        gps=gps,
        gps_baudrate=gps_baud,
        calibration=(
            CalibrationOptions(repetitions=repetitions, hold_s=hold, still_std=still_std)
            if calibration
            else None
        ),
        metadata=SessionMetadata(
            vehicle=vehicle, sensor=sensor, latitude_deg=latitude, height_m=height, notes=notes
        ),
        rate_hz=rate_hz,
        device_clock=clock == "device",
        duration_s=duration,
        keyboard_fd=sys.stdin.fileno() if use_keyboard else None,
    )
    live = _live_view(output, view, view_save, force)
    if live is not None:
        config.frame_observer = live.add_frames
        config.speed_observer = live.add_speed
    try:
        recording.record(config, Console(quiet=quiet))
    finally:
        if live is not None:
            live.close()


def _live_view(
    output: Path, view: str | None, view_save: Path | None, force: bool
) -> LiveView | None:
    """The live view ``--view``/``--view-save`` ask for, or ``None`` (imported only then: rerun
    is not needed to record)."""
    if view is None and view_save is None:
        return None
    from imulog.viewers.errors import RECORD_ALTERNATIVES, NoDisplayError
    from imulog.viewers.live import LiveView
    from imulog.viewers.spawn import Target

    try:
        return LiveView(
            output.stem, Target.save(view_save, overwrite=force) if view_save else Target()
        )
    except NoDisplayError as err:  # record has --view-save, not view's --save / --serve-web
        raise NoDisplayError(err.bare_reason, RECORD_ALTERNATIVES) from None
