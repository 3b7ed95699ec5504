"""``imulog view PATH``: what PATH is (a processed drive, a results folder, a drive session), its
recording, and where it goes."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from imulog.viewers import drive, folder
from imulog.viewers.blueprint import drive_blueprint, folder_blueprint
from imulog.viewers.errors import ViewerError
from imulog.viewers.spawn import SERVE_WEB, Output, Target, check


@dataclass
class Recording:
    """A recording ready to be sent: its application id and name, its blueprint, and the
    function that logs its data to a stream."""

    application_id: str
    name: str
    blueprint: rrb.Blueprint
    log: Callable[[rr.RecordingStream], None]


def recording_for(path: str | Path, calibration: str | Path | None = None) -> Recording:
    """The recording of ``path``: a processed drive folder (``OUT/<drive_id>``), a results folder
    (``OUT``), or a drive session (``.mcap``, processed in memory; with ``calibration`` if
    given, else with the drive's in-run bias).

    Raises:
        ViewerError: ``path`` is none of these; ImulogError: it cannot be read or processed.
    """
    path = Path(path)
    if path.is_file() and path.suffix == ".mcap":
        data = drive.drive_from_session(path, calibration)
    elif path.is_dir() and drive.is_drive_folder(path):
        data = drive.load_drive_folder(path)
    elif path.is_dir() and folder.is_results_folder(path):
        results = folder.load_folder(path)
        return Recording(
            folder.APPLICATION_ID,
            f"{path.resolve().name} ({len(results.drives)} drives)",
            folder_blueprint(
                list(results.drives),
                folder.longest_s(results),
                folder.segment_drives(results),
                bool(results.segments),
                folder.quality_flags(results),
                folder.value_spans(results),
            ),
            lambda rec: folder.log_folder(rec, results),
        )
    elif path.is_dir() and next(path.rglob("*.mcap"), None) is not None:
        raise ViewerError(
            path,
            "holds sessions, not results: run `imulog process "
            f"{path} -o OUT` and view OUT (or view one drive session .mcap)",
        )
    elif not path.exists():
        raise ViewerError(path, "no such file or folder")
    else:
        raise ViewerError(
            path,
            "not a processed drive (<drive>/integrated.parquet), a results "
            "folder (summary.parquet) or a drive session (.mcap)",
        )
    return Recording(
        drive.APPLICATION_ID,
        data.drive_id,
        drive_blueprint(data.layout()),
        lambda rec: drive.log_drive(rec, data),
    )


def view(
    path: str | Path,
    target: Target,
    *,
    calibration: str | Path | None = None,
    announce: Callable[[str], None] | None = None,
    serve: Callable[[], None] | None = None,
) -> str:
    """Send the recording of ``path`` to ``target``; return what was done, for the user.

    For ``serve-web``, ``announce`` gets the address to open before serving starts, and the call
    returns when ``serve()`` does (by default on Ctrl-C). An ``.rrd`` is complete or not there.

    Raises:
        NoDisplayError: a viewer is to be spawned and cannot be (checked before any work).
        ImulogError: ``path`` cannot be read or processed, or the target cannot be reached.
    """
    check(target)
    recording = recording_for(path, calibration)
    out = Output(target, recording.application_id, recording.name, recording.blueprint)
    try:
        recording.log(out.rec)
    except BaseException:
        out.abort()
        raise
    if target.kind == SERVE_WEB and announce is not None:
        announce(out.message)
    out.close(serve=serve)
    return out.message
