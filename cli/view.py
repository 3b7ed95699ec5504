"""``imulog view``: open a processed drive, a results folder or a drive session in the rerun
viewer. A drive session is processed here, by the pipeline, and its tables handed to the viewer;
what ``imulog process`` wrote the viewer reads itself."""

from __future__ import annotations

from pathlib import Path

import click

from imulog.cli.common import reports_errors
from imulog.pipeline.calibration import load_calibration
from imulog.pipeline.drive import process_drive
from imulog.pipeline.params import Params
from imulog.pipeline.runner import with_provenance
from imulog.schemas.files import sha256
from imulog.schemas.reader import read_session
from imulog.viewers.drive import DriveData
from imulog.viewers.errors import ViewerError
from imulog.viewers.spawn import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT, LOOPBACK, Target, check
from imulog.viewers.view import drive_recording, recording_for, show

#: A TCP port number.
PORT = click.IntRange(1, 65535)


@click.command("view")
@click.argument("path", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--save",
    type=click.Path(path_type=Path),
    metavar="FILE.rrd",
    help="Write the recording to FILE.rrd instead of opening a viewer.",
)
@click.option("--force", is_flag=True, help="With --save: replace FILE.rrd if it exists.")
@click.option(
    "--connect",
    metavar="URL",
    help="Send to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy.",
)
@click.option(
    "--serve-web",
    is_flag=True,
    help="Serve rerun's web viewer and print its address (Ctrl-C stops).",
)
@click.option(
    "--port",
    type=PORT,
    default=DEFAULT_GRPC_PORT,
    show_default=True,
    help="Port of the spawned viewer, or of the data server with --serve-web.",
)
@click.option(
    "--web-port",
    type=PORT,
    default=DEFAULT_WEB_PORT,
    show_default=True,
    help="Port of the web viewer (--serve-web).",
)
@click.option(
    "--bind",
    metavar="ADDRESS",
    default=None,
    help="With --serve-web: the address to listen on (default 127.0.0.1, this machine only; "
    "0.0.0.0 shares the drive with anyone who can reach this machine).",
)
@click.option(
    "--calibration",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="For a drive session (.mcap): the calibration to apply (calibration session, or a "
    "file from `imulog calibrate`); default: the drive's in-run bias only.",
)
@reports_errors
def view(
    path: Path,
    save: Path | None,
    force: bool,
    connect: str | None,
    serve_web: bool,
    port: int,
    web_port: int,
    bind: str | None,
    calibration: Path | None,
) -> None:
    """Show PATH in the rerun viewer: a processed drive (OUT/<drive>), a results folder (OUT),
    or a drive session (.mcap, processed in memory with the default method). For a
    calibration session, use `imulog calibrate`.

    Opens a viewer window by default; where there is no display, use --save or --serve-web.
    """
    chosen = [
        name
        for name, given in (("--save", save), ("--connect", connect), ("--serve-web", serve_web))
        if given
    ]
    if len(chosen) > 1:
        raise click.UsageError(
            f"give at most one of --save, --connect, --serve-web (got {', '.join(chosen)})"
        )
    if calibration is not None and path.suffix != ".mcap":
        raise click.UsageError(
            "--calibration applies to a drive session (.mcap) only "
            "(processed results already carry theirs)"
        )
    if force and save is None:
        raise click.UsageError("--force applies to --save only")
    if bind is not None and not serve_web:
        raise click.UsageError("--bind applies to --serve-web only")
    if save is not None:
        target = Target.save(save, overwrite=force)
    elif connect is not None:
        target = Target.connect(connect)
    elif serve_web:
        target = Target.serve_web(web_port=web_port, grpc_port=port, bind=bind or LOOPBACK)
        if target.shared:
            click.echo(
                f"imulog: warning: --bind {bind}: the web viewer (port {web_port}) and the "
                f"drive's data (port {port}) are open to anyone who can reach this "
                f"machine",
                err=True,
            )
    else:
        target = Target(grpc_port=port)
    check(target)  # before any work
    if path.is_file() and path.suffix == ".mcap":
        recording = drive_recording(process_session(path, calibration))
    else:
        recording = recording_for(path)
    message = show(recording, target, announce=click.echo)
    if not serve_web:
        click.echo(message)


def process_session(path: Path, calibration: Path | None = None) -> DriveData:
    """A drive session processed in memory with the pipeline's default parameters, with
    ``calibration`` (a calibration session or file) or, without one, the drive's in-run bias:
    the tables of its view.

    Raises:
        ImulogError: the session or the calibration cannot be read, or the drive not processed.
    """
    session = read_session(path)
    if session.metadata.kind == "calibration":
        raise ViewerError(
            path,
            "is a calibration session, not a drive session: `imulog view` "
            "shows a drive session (.mcap), a processed drive or a results "
            f"folder; run `imulog calibrate {path}` for a calibration session",
        )
    params = Params()
    cal = load_calibration(calibration, params) if calibration is not None else None
    out = process_drive(session, cal, params, drive_id=path.stem)
    summary = with_provenance(out.summary, path.stem, str(path), sha256(path))
    return DriveData(path.stem, dict(out.tables), summary, session.imu, session.events)
