"""``imulog view``: open a drive, a results folder or a raw session in the rerun viewer."""

from __future__ import annotations

from pathlib import Path

import click

from imulog.cli.common import reports_errors
from imulog.viewers.spawn import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT, Target
from imulog.viewers.view import view as view_path


@click.command("view")
@click.argument("path", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--save",
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="FILE.rrd",
    help="Write the recording to FILE.rrd instead of opening a viewer.",
)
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
    type=int,
    default=DEFAULT_GRPC_PORT,
    show_default=True,
    help="Port of the spawned viewer, or of the data server with --serve-web.",
)
@click.option(
    "--web-port",
    type=int,
    default=DEFAULT_WEB_PORT,
    show_default=True,
    help="Port of the web viewer (--serve-web).",
)
@click.option(
    "--calibration",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="For a raw .mcap: the calibration to apply (calibration session, or a file "
    "from `imulog calibrate`); default: the drive's in-run bias only.",
)
@reports_errors
def view(path: Path, save: Path | None, connect: str | None, serve_web: bool, port: int,
         web_port: int, calibration: Path | None) -> None:  # fmt: skip
    """Show PATH in the rerun viewer: a processed drive (OUT/<drive>), a results folder (OUT),
    or a raw drive session (.mcap, processed in memory with the default method).

    Opens a viewer window by default; where there is no display, use --save or --serve-web.
    """
    chosen = [name for name, given in (("--save", save), ("--connect", connect),
                                       ("--serve-web", serve_web)) if given]  # fmt: skip
    if len(chosen) > 1:
        raise click.UsageError(f"give at most one of --save, --connect, --serve-web (got "
                               f"{', '.join(chosen)})")  # fmt: skip
    if calibration is not None and path.suffix != ".mcap":
        raise click.UsageError("--calibration applies to a raw .mcap only (processed results "
                               "already carry theirs)")  # fmt: skip
    if save is not None:
        target = Target.save(save)
    elif connect is not None:
        target = Target.connect(connect)
    elif serve_web:
        target = Target.serve_web(web_port=web_port, grpc_port=port)
    else:
        target = Target(grpc_port=port)
    message = view_path(path, target, calibration=calibration, announce=click.echo)
    if not serve_web:
        click.echo(message)
