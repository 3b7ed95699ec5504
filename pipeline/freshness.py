"""Is it up to date? The one place that decides, for a whole run and for each session's outputs.

**A session's outputs.** Every output carries its provenance in its key-value metadata (the
runner writes it): the session's SHA-256 and ``size:mtime_ns``, the parameters as canonical JSON,
the imulog version, and the session's kind, start, sensor and vehicle. The outputs tell what a
session is without reading it when they were made from this very file (:func:`known_session`:
the same size and modification time, as make and rsync judge it, or the same SHA-256), and they
are up to date when every one of them carries the session's SHA-256, the current parameters and
this imulog version (:func:`outputs_current`). That provenance is the authority.

**The whole run.** After a run in which no session failed, the runner writes
``OUT/.imulog-last-run.json`` (:func:`record_run`): the run's key (input folder, parameters, the
calibration file given, imulog version: :func:`run_key`), the size and modification time of every
session it found (taken before it read any: :func:`session_stats`), the identity (size,
modification time, inode) of every output it left, and its results. :func:`unchanged_run`
compares that with the folder as it is now: the same key, the same sessions unchanged and every
output still the very file that run wrote mean there is nothing to do, and the report comes from
the record alone, reading no session and no Parquet file, and loading neither numpy nor pyarrow
(the command line asks it before it imports the pipeline). Anything else - a session added,
removed or touched, an output deleted or rewritten, other parameters, another version - and the
runner decides file by file as above (this record is only a shortcut to "all of it is up to
date"). A run keeps no record, and is never answered from one, when its sessions or outputs are at
a URL (:mod:`imulog.pipeline.storage`), when its calibration is given as a value rather than a
file, or when it is given a noise model (the record does not know one).

The decisions about the whole run import neither numpy nor pyarrow; those about a session's
outputs read Parquet footers and import pyarrow when they are first asked.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from collections.abc import Iterable
from pathlib import Path, PurePath
from typing import TYPE_CHECKING

from imulog.pipeline import storage
from imulog.pipeline.discover import discover, file_stat
from imulog.pipeline.errors import OutputError, PipelineError
from imulog.pipeline.params import Params
from imulog.pipeline.report import SKIPPED, FileResult, RunReport, jsonable
from imulog.schemas.version import imulog_version

if TYPE_CHECKING:
    from imulog.pipeline.calibration import Calibration
    from imulog.pipeline.columns import TableSpec
    from imulog.pipeline.noise_model import NoiseModel

FILE_NAME = ".imulog-last-run.json"
FORMAT = "imulog.last-run/1"

#: Key-value metadata keys of the provenance that says what session an output is of (besides
#: ``parquet_io``'s input file, SHA-256, parameters and version).
KEY_KIND = "imulog.session_kind"
KEY_START_NS = "imulog.start_ns"
KEY_INPUT_STAT = "imulog.input_stat"
KEY_SENSOR = "imulog.sensor"
KEY_VEHICLE = "imulog.vehicle"


# ---- a session's outputs -------------------------------------------------------------------------
def known_session(
    folder: Path | storage.StorePath, *, stat: str | None = None, sha256: str | None = None
) -> dict[str, str] | None:
    """The metadata of a session's outputs in ``folder`` (a drive's ``comparison``, else a
    calibration session's ``calibration``) when it names the session's kind, start, sensor and
    vehicle and was made from this very file: the same ``stat`` (``size:mtime_ns``; the SHA-256
    is then the one recorded) or the same ``sha256``. ``None`` otherwise."""
    from imulog.pipeline import columns as cols  # pyarrow: only once outputs are looked at
    from imulog.pipeline import parquet_io as pio

    for spec in (cols.COMPARISON, cols.CALIBRATION):
        meta = pio.read_metadata(folder / spec.file_name)
        if (
            meta
            and (stat is None or meta.get(KEY_INPUT_STAT) == stat)
            and meta.get(pio.KEY_INPUT_SHA256)
            and (sha256 is None or meta.get(pio.KEY_INPUT_SHA256) == sha256)
            and KEY_KIND in meta
            and meta.get(KEY_START_NS)
            and KEY_SENSOR in meta
            and KEY_VEHICLE in meta
        ):
            return meta
    return None


def outputs_current(
    folder: Path | storage.StorePath, specs: Iterable[TableSpec], sha256: str, parameters: str
) -> dict[str, str] | None:
    """The metadata of the last of the outputs ``specs`` in ``folder`` when every one carries the
    session's ``sha256``, these ``parameters`` and this imulog version; ``None`` when one is
    missing or out of date."""
    from imulog.pipeline import parquet_io as pio  # pyarrow: only once outputs are looked at

    meta = None
    for spec in specs:
        meta = pio.read_metadata(folder / spec.file_name)
        if (
            meta is None
            or meta.get(pio.KEY_INPUT_SHA256) != sha256
            or meta.get(pio.KEY_PARAMETERS) != parameters
            or meta.get(pio.KEY_VERSION) != imulog_version()
        ):
            return None
    return meta


# ---- the whole run -------------------------------------------------------------------------------
def run_key(
    input_path: str | Path,
    out_dir: str | Path | storage.StorePath,
    params: Params,
    calibration: Calibration | str | Path | None = None,
    noise: NoiseModel | str | Path | None = None,
) -> str | None:
    """What a run depends on besides its sessions, as canonical JSON; ``None`` when the run keeps
    no record (the sessions or outputs at a URL, the calibration given as a value, a noise model
    given) or the calibration file given cannot be looked at (the run reports it)."""
    if storage.is_url(input_path) or storage.is_url(out_dir) or noise is not None:
        return None
    cal = None
    if calibration is not None:
        if not isinstance(calibration, (str, PurePath)):
            return None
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
            "summary": Path(storage.local_path(report.summary_path)).relative_to(out).as_posix(),
            "results": results,
            "notes": report.notes,
        }
    ).encode()


def record_run(
    out_dir: Path | storage.StorePath,
    key: str | None,
    sessions: list[list[str]] | None,
    report: RunReport,
    outputs: Iterable[Path | storage.StorePath],
) -> None:
    """Write the record of this run when no file failed (``key`` from :func:`run_key`,
    ``sessions`` from :func:`session_stats` before the run, ``outputs`` every file it left);
    remove the last one otherwise. It is only a shortcut: when it cannot be written (or an output
    has gone meanwhile), there is none, and the next run looks at every file."""
    if not isinstance(out_dir, Path):  # a store keeps no record
        return
    from imulog.pipeline import parquet_io as pio  # the atomic write

    out = out_dir
    record = out / FILE_NAME
    with contextlib.suppress(OSError, OutputError):
        record.unlink(missing_ok=True)
        if key is not None and sessions is not None and not report.failed:
            local = [storage.local_path(p) for p in outputs]  # below the local out_dir
            pio.atomic_write_bytes(record, encode(key, sessions, report, local, out))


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
