"""The record of the last run: what lets an unchanged re-run do nothing, and do it at once.

After a run in which no session failed, the runner writes ``OUT/.imulog-last-run.json``: the run's
key (input folder, parameters, the calibration file given, imulog version), the size and
modification time of every session it found (taken before it read any), the identity (size,
modification time, inode) of every output it left, and its results. :func:`unchanged_run` compares
that with the folder as it is now: the same key, the same sessions unchanged and every output still
the very file that run wrote mean there is nothing to do, and the report comes from the record
alone, reading no session and no Parquet file, and loading neither numpy nor pyarrow (the command
line checks it before it imports the pipeline). Anything else - a session added, removed or
touched, an output deleted or rewritten, other parameters, another version - and the runner does
its usual work, deciding file by file from the provenance in each Parquet file's metadata (the
authority; this record is only a shortcut to "all of it is up to date"). A run whose sessions or
outputs are at a URL (:mod:`imulog.pipeline.storage`) keeps no record: it decides file by file.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterable
from pathlib import Path

from imulog.pipeline import storage
from imulog.pipeline.discover import discover, file_stat
from imulog.pipeline.errors import PipelineError
from imulog.pipeline.params import Params
from imulog.pipeline.report import SKIPPED, FileResult, RunReport, jsonable
from imulog.schemas.version import imulog_version

FILE_NAME = ".imulog-last-run.json"
FORMAT = "imulog.last-run/1"


def run_key(input_path: str | Path, params: Params, calibration: str | Path | None) -> str | None:
    """What a run depends on besides its sessions, as canonical JSON; ``None`` when the
    calibration file given cannot be looked at (the run reports it), or the sessions are at a URL
    (no record)."""
    if storage.is_url(input_path):
        return None
    cal = None
    if calibration is not None:
        try:
            cal = [str(Path(calibration).resolve()), file_stat(calibration)]
        except OSError:
            return None
    key = {
        "format": FORMAT,
        "input": str(Path(input_path).resolve()),
        "params": params.to_dict(),
        "calibration": cal,
        "version": imulog_version(),
    }
    return json.dumps(key, sort_keys=True, separators=(",", ":"))


def session_stats(sessions: Iterable[tuple[str, str]]) -> list[list[str]] | None:
    """``[path, drive_id, "size:mtime_ns"]`` of each found session; ``None`` if one cannot be
    looked at."""
    try:
        return [[path, drive_id, file_stat(path)] for path, drive_id in sessions]
    except OSError:
        return None


def _identity(path: Path) -> str:
    st = os.stat(path)
    return f"{st.st_size}:{st.st_mtime_ns}:{st.st_ino}"


def encode(
    key: str,
    sessions: list[list[str]],
    report: RunReport,
    outputs: Iterable[Path],
    out_dir: str | Path,
) -> bytes:
    """The record of a finished run (``sessions`` from :func:`session_stats` before the run;
    ``outputs``: every file it left, ``report.summary_path`` included), as JSON bytes."""
    out = Path(out_dir)
    results = [
        {**dataclasses.asdict(r), "summary": None if r.summary is None else jsonable(r.summary)}
        for r in report.results
    ]
    return json.dumps(
        {
            "key": key,
            "sessions": sessions,
            "outputs": {Path(p).relative_to(out).as_posix(): _identity(Path(p)) for p in outputs},
            "summary": Path(report.summary_path).relative_to(out).as_posix(),
            "results": results,
            "notes": report.notes,
        }
    ).encode()


def unchanged_run(input_path: str | Path, out_dir: str | Path, key: str | None) -> RunReport | None:
    """The report of a run with nothing to do (every result ``skipped``) when the last run's record
    says everything is as that run left it; ``None`` otherwise (the run must look)."""
    if key is None or storage.is_url(out_dir):
        return None
    out = Path(out_dir)
    try:
        data = json.loads((out / FILE_NAME).read_bytes())
        if data["key"] != key or session_stats(discover(input_path, out)) != data["sessions"]:
            return None
        if any(_identity(out / rel) != ident for rel, ident in data["outputs"].items()):
            return None
        results = [FileResult(**{**r, "status": SKIPPED}) for r in data["results"]]
        return RunReport(results, out / data["summary"], data["notes"])
    except (OSError, ValueError, KeyError, TypeError, PipelineError):  # no usable record
        return None
