"""The recordings of ``imulog view``: a drive's (from its tables, :class:`DriveData`) or a results
folder's (:class:`FolderData`), each with its blueprint, and where they go.

The views take the pipeline's tables: a processed drive or a results folder is read back from
its Parquet files (:mod:`imulog.viewers.results`); a drive session is processed by the caller
(``imulog view FILE.mcap`` runs the pipeline on it) and handed over as a :class:`DriveData`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from imulog.viewers import drive, folder, results
from imulog.viewers.blueprint import drive_blueprint, folder_blueprint
from imulog.viewers.drive import DriveData
from imulog.viewers.errors import ViewerError
from imulog.viewers.folder import FolderData
from imulog.viewers.spawn import SERVE_WEB, Output, Target, check


@dataclass
class Recording:
    """A recording ready to be sent: its application id and name, its blueprint, and the
    function that logs its data to a stream."""

    application_id: str
    name: str
    blueprint: rrb.Blueprint
    log: Callable[[rr.RecordingStream], None]


def drive_recording(data: DriveData) -> Recording:
    """The recording of one drive's tables."""
    return Recording(
        drive.APPLICATION_ID,
        data.drive_id,
        drive_blueprint(data.layout()),
        lambda rec: drive.log_drive(rec, data),
    )


def folder_recording(data: FolderData) -> Recording:
    """The recording of a results folder's drives."""
    return Recording(
        folder.APPLICATION_ID,
        f"{data.root.resolve().name} ({len(data.drives)} drives)",
        folder_blueprint(
            list(data.drives),
            folder.longest_s(data),
            folder.segment_drives(data),
            bool(data.segments),
            folder.quality_flags(data),
            folder.value_spans(data),
        ),
        lambda rec: folder.log_folder(rec, data),
    )


def recording_for(path: str | Path) -> Recording:
    """The recording of what ``imulog process`` wrote at ``path``: a processed drive folder
    (``OUT/<drive_id>``) or a results folder (``OUT``).

    Raises:
        ViewerError: ``path`` is neither (a session must be processed first); ImulogError: it
            cannot be read.
    """
    path = Path(path)
    if path.is_dir() and results.is_drive_folder(path):
        return drive_recording(results.load_drive_folder(path))
    if path.is_dir() and results.is_results_folder(path):
        return folder_recording(results.load_folder(path))
    if path.is_file() and path.suffix == ".mcap":
        raise ViewerError(
            path,
            "is a session, not results: the views take the pipeline's tables "
            "(`imulog view` processes a drive session first)",
        )
    if path.is_dir() and next(path.rglob("*.mcap"), None) is not None:
        raise ViewerError(
            path,
            "holds sessions, not results: run `imulog process "
            f"{path} -o OUT` and view OUT (or view one drive session .mcap)",
        )
    if not path.exists():
        raise ViewerError(path, "no such file or folder")
    raise ViewerError(
        path,
        "not a processed drive (<drive>/integrated.parquet), a results "
        "folder (summary.parquet) or a drive session (.mcap)",
    )


def show(
    recording: Recording,
    target: Target,
    *,
    announce: Callable[[str], None] | None = None,
    serve: Callable[[], None] | None = None,
) -> str:
    """Send ``recording`` to ``target``; return what was done, for the user.

    For ``serve-web``, ``announce`` gets the address to open before serving starts, and the call
    returns when ``serve()`` does (by default on Ctrl-C). An ``.rrd`` is complete or not there.

    Raises:
        ImulogError: the target cannot be reached.
    """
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


def view(
    path: str | Path,
    target: Target,
    *,
    announce: Callable[[str], None] | None = None,
    serve: Callable[[], None] | None = None,
) -> str:
    """Send the recording of the processed drive or results folder at ``path`` to ``target``
    (:func:`show`); return what was done, for the user.

    Raises:
        NoDisplayError: a viewer is to be spawned and cannot be (checked before any work).
        ImulogError: ``path`` cannot be read, or the target cannot be reached.
    """
    check(target)
    return show(recording_for(path), target, announce=announce, serve=serve)
