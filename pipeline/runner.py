"""The batch runner: a folder of sessions to Parquet, in parallel, skipping what is up to date.

:func:`process_folder` finds every ``*.mcap`` below a folder, estimates each calibration session,
pairs each drive with the latest calibration of its sensor recorded before it
(:func:`pair_calibration`; or the one given), and runs the drives through
:func:`imulog.pipeline.drive.process_drive` on any ``concurrent.futures.Executor`` (a
``ProcessPoolExecutor`` locally; a Dask ``client.get_executor()`` works the same, since every job
is a top-level function of picklable arguments). Each output is written atomically, with
provenance in its key-value metadata (input SHA-256, size and mtime, parameters as JSON, imulog
version); a drive whose outputs all carry the current provenance is skipped. After a run in which
no file failed, it records what it saw, so that the next run can tell at once that nothing
changed (the command line asks before importing this module). What is up to date is decided in
:mod:`imulog.pipeline.freshness`.

Layout: ``OUT/<drive_id>/{calibration,static_intervals,corrected,integrated,comparison}.parquet``
for a drive, ``OUT/<calibration_id>/{calibration_repetitions,static_intervals,calibration}.parquet``
for a calibration session, ``OUT/summary.parquet``, and each drive's row of the fleet dataset,
``OUT/fleet/vehicle=<v>/sensor=<s>/part-<drive>.parquet`` (:mod:`imulog.pipeline.fleet`).

The folder and ``OUT`` may be URLs of an object store (``s3://``, ``gs://``, ``file://``): each job
then downloads its one session to a temporary file and writes its outputs to the store, each
atomically (:mod:`imulog.pipeline.storage`); a local path takes exactly the path it always did.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from imulog.pipeline import columns as cols
from imulog.pipeline import fleet, freshness, storage
from imulog.pipeline import parquet_io as pio
from imulog.pipeline.calibration import Calibration, load_calibration
from imulog.pipeline.discover import discover, file_stat
from imulog.pipeline.drive import process_drive, summary_table
from imulog.pipeline.errors import (
    CalibrationSkippedError,
    JobError,
    PipelineError,
)
from imulog.pipeline.multiposition import calibrate_session_any
from imulog.pipeline.noise_model import NoiseModel
from imulog.pipeline.params import Params
from imulog.pipeline.report import (
    CALIBRATION_KIND,
    DONE,
    DRIVE,
    FAILED,
    SKIPPED,
    FileResult,
    RunReport,
    jsonable,
)
from imulog.schemas import files
from imulog.schemas.errors import ImulogError
from imulog.schemas.reader import read_session
from imulog.schemas.session import Session
from imulog.schemas.version import imulog_version


# ---- files and jobs ------------------------------------------------------------------------------
@dataclass
class FileInfo:
    """A session found in the folder: its id, hash, kind, start time and the sensor and vehicle
    its metadata names ("" when it does not say)."""

    path: str
    drive_id: str
    sha256: str
    kind: str
    start_ns: int
    sensor: str = ""
    stat: str = ""  # "size:mtime_ns" of the file when it was hashed
    vehicle: str = ""


def _start_ns(session: Session) -> int:
    if session.metadata.started_at:
        try:
            when = datetime.fromisoformat(session.metadata.started_at.replace("Z", "+00:00"))
            if when.tzinfo is not None:
                return int(when.timestamp() * 1e9)
        except ValueError:
            pass
    return session.start_ns


def cached_info(path: str, drive_id: str, out_dir: str) -> FileInfo | None:
    """The :class:`FileInfo` of a session from the provenance of its outputs, when they were made
    from this very file, unchanged since (:func:`imulog.pipeline.freshness.known_session`);
    ``None`` otherwise."""
    stat = file_stat(path)
    meta = freshness.known_session(storage.as_path(out_dir) / drive_id, stat=stat)
    if meta is None:
        return None
    return _known_info(path, drive_id, meta[pio.KEY_INPUT_SHA256], stat, meta)


def _known_info(path: str, drive_id: str, sha256: str, stat: str, meta: dict) -> FileInfo:
    """The :class:`FileInfo` that the provenance ``meta`` of a session's outputs gives."""
    return FileInfo(
        path,
        drive_id,
        sha256,
        meta[freshness.KEY_KIND],
        int(meta[freshness.KEY_START_NS]),
        meta[freshness.KEY_SENSOR],
        stat,
        meta[freshness.KEY_VEHICLE],
    )


def _cached_or_none(path: str, drive_id: str, out_dir: str) -> FileInfo | None:
    try:
        return cached_info(path, drive_id, out_dir)
    except OSError:  # unreadable: inspect_file reports it
        return None


def inspect_file(path: str, drive_id: str, out_dir: str) -> FileInfo:
    """Hash a session file and find its kind and start time: from the provenance of its outputs
    when they are for this very file (no need to read it), else by reading its head. A session
    at a URL is downloaded once for both.

    Raises:
        SessionFileError: the file cannot be read as a session.
    """
    stat = file_stat(path)
    with storage.local_copy(path) as local:
        sha = files.sha256(local)
        meta = freshness.known_session(storage.as_path(out_dir) / drive_id, sha256=sha)
        if meta is not None:
            return _known_info(path, drive_id, sha, stat, meta)
        session = read_session(local, head_only=True)  # the kind and start: not the rest
    kind = session.metadata.kind or DRIVE
    return FileInfo(
        path,
        drive_id,
        sha,
        kind,
        _start_ns(session),
        session.metadata.sensor or "",
        stat,
        session.metadata.vehicle or "",
    )


def _read_whole(path: str, reader_threads: bool) -> Session:
    """The session at ``path`` (a URL: through a temporary local copy, and named by its URL),
    read with the reader's unpacking thread or not (:func:`read_session`'s ``threads``)."""
    with storage.local_copy(path) as local:
        session = read_session(local, threads=reader_threads)
    if local != path:
        session.path = storage.StorePath(path)  # type: ignore[assignment]  # str() is the URL
    return session


def _provenance(
    info: FileInfo, parameters: str, extra: dict[str, str] | None = None
) -> dict[str, str]:
    return {
        pio.KEY_INPUT_FILE: info.path,
        pio.KEY_INPUT_SHA256: info.sha256,
        pio.KEY_PARAMETERS: parameters,
        pio.KEY_VERSION: imulog_version(),
        freshness.KEY_KIND: info.kind,
        freshness.KEY_START_NS: str(info.start_ns),
        freshness.KEY_SENSOR: info.sensor,
        freshness.KEY_INPUT_STAT: info.stat,
        freshness.KEY_VEHICLE: info.vehicle,
        **(extra or {}),
    }


def calibration_parameters(params: Params) -> str:
    return pio.parameters_json(
        {"stage": "calibration", "static": dataclasses.asdict(params.static)}
    )


def calibration_job(
    info: FileInfo,
    out_dir: str,
    params: Params,
    force: bool = False,
    reader_threads: bool = True,
) -> tuple[Calibration, bool]:
    """Estimate the calibration of one calibration session and write ``OUT/<id>/`` its
    ``calibration_repetitions``, ``static_intervals`` (the holds) and ``calibration`` tables; or
    load them when they are up to date (then the flag is True). ``reader_threads``: see
    :func:`process_folder`.

    Raises:
        ImulogError: the file cannot be read or gives no calibration.
    """
    folder = storage.as_path(out_dir) / info.drive_id
    parameters = calibration_parameters(params)
    if (
        not force
        and freshness.outputs_current(folder, cols.CALIBRATION_OUTPUTS, info.sha256, parameters)
        is not None
    ):
        cal = _load_calibration_output(folder / cols.CALIBRATION.file_name)
        cal.start_ns = info.start_ns
        cal.repetition_table = pio.read_table(folder / cols.REPETITION_TABLE.file_name)
        cal.holds = pio.read_table(folder / cols.STATIC_INTERVALS.file_name)
        return cal, True
    session = _read_whole(info.path, reader_threads)
    cal = calibrate_session_any(session, params.static, source=info.path)
    cal.source_sha256 = info.sha256
    cal.start_ns = info.start_ns
    tables = {
        cols.REPETITION_TABLE.name: cal.repetition_table
        if cal.repetition_table is not None
        else cols.REPETITION_TABLE.table({n: [] for n in cols.REPETITION_TABLE.names}),
        cols.STATIC_INTERVALS.name: cal.holds
        if cal.holds is not None
        else cols.STATIC_INTERVALS.table({n: [] for n in cols.STATIC_INTERVALS.names}),
        cols.CALIBRATION.name: cal.to_table(),
    }
    from imulog.pipeline import noise_session as ns  # numpy and allantools: on first use

    tables[cols.ALLAN.name], noise_json = ns.calibration_allan(session, cal.holds, info.path)
    prov = _provenance(info, parameters, {pio.KEY_NOTES: json.dumps(cal.notes)})
    pio.remove_stale_temporaries(folder)
    pio.atomic_write_bytes(folder / ns.NOISE_FILE, noise_json.encode())
    for spec in cols.CALIBRATION_OUTPUTS:
        pio.write_table(folder / spec.file_name, tables[spec.name], prov)
    return cal, False


def _calibration_noise(calibration: Calibration) -> tuple[NoiseModel | None, list[str]]:
    """The noise model of a calibration given to the run: measured on its holds when it was
    estimated from a calibration session (.mcap); none (and no note) from a calibration file."""
    source = Path(calibration.source) if calibration.source else None
    if source is None or source.suffix != ".mcap" or calibration.holds is None:
        return None, []
    from imulog.pipeline import noise_session as ns

    try:
        return ns.noise_from_holds(read_session(source), calibration.holds, str(source)).model, []
    except ImulogError as err:
        return None, [f"no noise model from the calibration session ({err})"]


def drive_parameters(
    params: Params, calibration: Calibration | None, noise: NoiseModel | None = None
) -> str:
    """The provenance parameters of a drive; the noise model (when there is one) among them, so
    that another noise model processes the drive again."""
    cal = (
        {
            "source": calibration.source,
            "sha256": calibration.source_sha256,
            "method": calibration.method,
        }
        if calibration is not None
        else None
    )
    extra = {"noise": noise.to_dict()} if noise is not None else {}
    return pio.parameters_json({"stage": "drive", **params.to_dict(), "calibration": cal, **extra})


def with_provenance(
    summary: dict[str, Any], drive_id: str, source_file: str, source_sha256: str
) -> dict[str, Any]:
    """A drive's summary row as stored: what :func:`imulog.pipeline.drive.process_drive`
    measured, with what it was made from - the drive id, the session file and its SHA-256 first,
    the imulog version after the notes (the order the rows have always been stored in, in
    ``comparison.parquet``'s metadata and the record of the run)."""
    row = {
        cols.DRIVE_ID: drive_id,
        cols.SOURCE_FILE: source_file,
        cols.SOURCE_SHA256: source_sha256,
    }
    for name, value in summary.items():
        row[name] = value
        if name == cols.NOTES:
            row[cols.VERSION] = imulog_version()
    return row


def drive_job(
    info: FileInfo,
    out_dir: str,
    params: Params,
    calibration: Calibration | None,
    notes: list[str] | None = None,
    noise: NoiseModel | None = None,
    reader_threads: bool = True,
) -> FileResult:
    """Process one drive file and write its outputs (``cols.DRIVE_OUTPUTS``, each atomically,
    ``comparison`` last), then its row of the fleet dataset (:mod:`imulog.pipeline.fleet`).
    ``notes``: what the run knows about the drive (e.g. why it has no calibration); ``noise``:
    the sensor's noise model (from its calibration session, or ``--noise``), for ``ins``;
    ``reader_threads``: see :func:`process_folder`.

    Raises:
        ImulogError: the file cannot be read or processed, or an output cannot be written.
    """
    folder = storage.as_path(out_dir) / info.drive_id
    session = _read_whole(info.path, reader_threads)
    out = process_drive(session, calibration, params, info.drive_id, notes, noise=noise)
    out.summary = with_provenance(out.summary, info.drive_id, info.path, info.sha256)
    parameters = drive_parameters(params, calibration, noise)
    prov = _provenance(info, parameters)
    pio.remove_stale_temporaries(folder)
    for spec in cols.DRIVE_OUTPUTS:
        extra = {pio.KEY_NOTES: json.dumps(out.notes)}
        if spec is cols.COMPARISON:
            extra[pio.KEY_SUMMARY] = json.dumps(jsonable(out.summary))
        pio.write_table(folder / spec.file_name, out.tables[spec.name], {**prov, **extra})
    fleet.write_part(storage.as_path(out_dir), info.vehicle, info.sensor, out.summary, prov)
    return FileResult(info.path, info.drive_id, DRIVE, DONE, summary=out.summary, notes=out.notes)


# ---- the folder ----------------------------------------------------------------------------------
#: ``progress(phase, done, total, result_or_None)``: called after every job.
Progress = Callable[[str, int, int, "FileResult | None"], None]


def _reason(err: BaseException, path: str) -> str:
    """One line naming the file and what is wrong."""
    if isinstance(err, ImulogError):
        text = str(err)
    elif isinstance(err, cf.BrokenExecutor):  # a worker pool that lost a process
        text = "worker process died (out of memory or killed?)"
    else:
        text = f"internal error: {type(err).__name__}: {err}"
    return text if path in text else f"{path}: {text}"


def _guarded(fn: Callable[..., Any], *args: Any) -> Any:
    """Run a job in a worker; an ``ImulogError`` comes back as a :class:`JobError` (which pickles
    whatever the original error's constructor takes)."""
    try:
        return fn(*args)
    except CalibrationSkippedError:
        raise  # picklable as it is: the run tells it from a failure
    except ImulogError as err:
        raise JobError(str(err)) from None


def _run(
    executor: cf.Executor | None, fn: Callable[..., Any], jobs: list[tuple[Any, tuple]]
) -> Iterator[tuple[Any, Any, BaseException | None]]:
    """Run ``fn(*args)`` for each ``(key, args)``; yield ``(key, result, error)`` as each ends."""
    if executor is None:
        for key, args in jobs:
            try:
                result = fn(*args)
            except Exception as err:  # noqa: BLE001 - a job's failure is reported, the batch goes on
                yield key, None, err
            else:
                yield key, result, None
        return
    futures = {executor.submit(_guarded, fn, *args): key for key, args in jobs}
    for fut in cf.as_completed(futures):
        try:
            yield futures[fut], fut.result(), None
        except Exception as err:  # noqa: BLE001 - a job's failure is reported, the batch goes on
            yield futures[fut], None, err


def _same_sensor(a: str, b: str) -> bool:
    return " ".join(a.split()).casefold() == " ".join(b.split()).casefold()


def pair_calibration(
    drive: FileInfo, calibrations: Iterable[tuple[FileInfo, Calibration]]
) -> tuple[Calibration | None, list[str]]:
    """The calibration for ``drive``: the latest of ``calibrations`` recorded at or before it whose
    sensor is the drive's. A calibration belongs to one sensor: when both the drive and the
    calibration session name a sensor and the names differ (ignoring case and spacing), they do
    not pair; when either name is empty, time alone decides (and a note says so). Returns the
    calibration (``None``: none fits) and notes saying why."""
    earlier = sorted(
        (c for c in calibrations if c[0].start_ns <= drive.start_ns),
        key=lambda c: (c[0].start_ns, c[0].drive_id),
    )
    fits = [
        c
        for c in earlier
        if not drive.sensor or not c[0].sensor or _same_sensor(drive.sensor, c[0].sensor)
    ]
    if fits:
        info, cal = fits[-1]
        if not drive.sensor or not info.sensor:
            who = "the drive" if not drive.sensor else f"calibration session {info.drive_id}"
            return cal, [
                f"calibration {info.drive_id} paired by time only: {who} does not name its sensor"
            ]
        return cal, []
    if not earlier:
        return None, ["no calibration session recorded before this drive"]
    others = sorted({c[0].sensor for c in earlier})
    return None, [
        f"no calibration session of this drive's sensor ({drive.sensor!r}) recorded "
        f"before it; the {len(earlier)} earlier one(s) are of "
        f"{', '.join(repr(o) for o in others)}"
    ]


def _calibration_sensor(path: Path, calibration: Calibration) -> str:
    """The sensor a calibration given with ``--calibration`` is of: what the metadata of its
    session says (the .mcap given, or the one a calibration file was estimated from, when it is
    still there); "" when nothing says."""
    for candidate in (path, Path(calibration.source) if calibration.source else None):
        if candidate is not None and candidate.suffix == ".mcap" and candidate.is_file():
            with contextlib.suppress(ImulogError):
                return read_session(candidate).metadata.sensor or ""
    return ""


def _without_recovered_originals(
    found: list[tuple[str, str]],
) -> tuple[list[tuple[str, str]], list[str]]:
    """``found`` less each session that ``imulog recover`` copied beside itself
    (``drive.mcap`` when ``drive.recovered.mcap`` is there: the same drive, complete), and a
    note for each one left out."""
    ids = {drive_id for _, drive_id in found}
    suffix = ".recovered"
    gone = {i[: -len(suffix)] for i in ids if i.endswith(suffix)} & ids
    notes = [
        f"{path}: not processed, {drive_id}{suffix}.mcap (imulog recover) replaces it"
        for path, drive_id in found
        if drive_id in gone
    ]
    return [f for f in found if f[1] not in gone], notes


def process_folder(
    input_path: str | Path,
    out_dir: str | Path,
    params: Params = Params(),  # noqa: B008 - frozen dataclass
    *,
    calibration: Calibration | str | Path | None = None,
    executor: cf.Executor | None = None,
    force: bool = False,
    progress: Progress | None = None,
    noise: NoiseModel | str | Path | None = None,
    reader_threads: bool = True,
) -> RunReport:
    """Process every session below ``input_path`` into ``out_dir`` (see the module docstring).

    ``calibration``: use this one for every drive instead of pairing with calibration sessions
    (a :class:`Calibration`, or a file for
    :func:`imulog.pipeline.calibration.load_calibration`).
    ``noise``: the noise model for every drive (a :class:`NoiseModel`, or a JSON file written by
    ``imulog noise -o``); by default each drive gets the one measured on the static holds of its
    calibration session (``OUT/<calibration_id>/allan.parquet``, :func:`calibration_job`), or
    none.
    ``executor``: where the jobs run (``None``: in this process, one after another). A bad file is
    a failed :class:`FileResult`; the others carry on. ``OUT/summary.parquet`` gets one row per
    drive that is done or up to date.
    ``reader_threads``: whether the jobs read their session with the reader's unpacking thread
    (:func:`read_session`'s ``threads``); off when the executor runs one worker per core, where
    the thread only competes.

    Raises:
        PipelineError: ``input_path`` does not exist or holds no session; CalibrationError:
        the calibration given is unusable; NoiseModelError: the noise model file given is unusable; OutputError: the
        summary cannot be written.
    """
    out = storage.as_path(out_dir)
    remote = storage.is_url(out) or storage.is_url(input_path)  # a store: footers read on threads
    found, replaced_notes = _without_recovered_originals(discover(input_path, out))
    if not found:  # before anything is written: a mistyped folder leaves no empty OUT behind
        raise PipelineError(
            str(input_path), "no *.mcap sessions below it: nothing to process (nothing written)"
        )
    key = freshness.run_key(input_path, out, params, calibration, noise)
    if noise is not None:
        noise = noise if isinstance(noise, NoiseModel) else NoiseModel.load(noise)
    # before anything is read: a later change shows (only the record of the run needs them)
    stats = freshness.session_stats(found) if key is not None else None
    given_notes: list[str] = []
    given: set[Path] = set()  # the calibration given, and the session it was estimated from
    given_sensor = ""  # the sensor the calibration given is of, when its session says
    if calibration is not None and not isinstance(calibration, Calibration):
        path = Path(calibration)
        calibration = load_calibration(path, params)
        given_sensor = _calibration_sensor(path, calibration)
        given = {path.resolve()}
        if calibration.source and calibration.source != str(path):
            given.add(Path(calibration.source).resolve())
            given_notes.append(f"calibration {path} was estimated from {calibration.source}")
            calibration.source = str(path)
    elif calibration is not None and calibration.source:
        given = {Path(calibration.source).resolve()}
    given_noise = noise
    if noise is None and calibration is not None:
        given_noise, more = _calibration_noise(calibration)
        given_notes += more
    pio.ensure_folder(out)
    if storage.is_url(out):  # one listing of the store, not one per drive
        storage.remove_temporaries(out, recursive=True)
    else:
        pio.remove_stale_temporaries(out)  # a run killed while writing the summary left one
        for _path, drive_id in found:
            pio.remove_stale_temporaries(out / drive_id)
        fleet.remove_stale_temporaries(storage.local_path(out))
    results: list[FileResult] = []
    report_notes: list[str] = list(replaced_notes)

    def tick(phase: str, done: int, total: int, result: FileResult | None) -> None:
        if progress is not None:
            progress(phase, done, total, result)

    # 1. what is each file?
    infos: list[FileInfo] = []
    inspect_jobs = []
    # unchanged files are known from their outputs; the rest are hashed
    cached = (
        [None] * len(found)
        if force
        else _each(_cached_or_none, [(p, i, str(out)) for p, i in found], remote)
    )
    for (p, i), known in zip(found, cached, strict=True):
        if known is not None:
            infos.append(known)
        else:
            inspect_jobs.append(((p, i), (p, i, str(out))))
    for k, ((path, drive_id), info, err) in enumerate(
        _run(executor, inspect_file, inspect_jobs), 1
    ):
        if err is not None:
            res = FileResult(path, drive_id, "unknown", FAILED, _reason(err, path))
            results.append(res)
            tick("inspect", k, len(inspect_jobs), res)
        else:
            infos.append(info)
            tick("inspect", k, len(inspect_jobs), None)
    infos.sort(key=lambda i: (i.start_ns, i.drive_id))
    cal_infos = [i for i in infos if i.kind == CALIBRATION_KIND]
    drive_infos = [i for i in infos if i.kind != CALIBRATION_KIND]

    # 2. calibration sessions
    calibrations: list[tuple[FileInfo, Calibration]] = []
    if calibration is None:
        calibration_jobs = [(i, (i, str(out), params, force, reader_threads)) for i in cal_infos]
        for k, (info, got, err) in enumerate(_run(executor, calibration_job, calibration_jobs), 1):
            if isinstance(err, CalibrationSkippedError):  # not a failed file: left out, with why
                res = FileResult(
                    info.path, info.drive_id, CALIBRATION_KIND, SKIPPED, notes=[err.reason]
                )
            elif err is not None:
                res = FileResult(
                    info.path, info.drive_id, CALIBRATION_KIND, FAILED, _reason(err, info.path)
                )
            else:
                cal, cached = got
                calibrations.append((info, cal))
                res = FileResult(
                    info.path,
                    info.drive_id,
                    CALIBRATION_KIND,
                    SKIPPED if cached else DONE,
                    notes=cal.notes,
                )
            results.append(res)
            tick("calibrate", k, len(calibration_jobs), res)
    noises: dict[str, NoiseModel | None] = {}  # calibration id -> its noise model, if any
    if calibration is None and noise is None:
        from imulog.pipeline.noise_session import load_noise_model

        if isinstance(out, storage.StorePath):  # outputs at a URL: read through the store
            noises = {i.drive_id: _noise_in_store(out / i.drive_id) for i, _ in calibrations}
        else:
            noises = {i.drive_id: load_noise_model(out / i.drive_id) for i, _ in calibrations}
    elif unused := [i for i in cal_infos if Path(i.path).resolve() not in given]:
        report_notes.append(
            f"--calibration given: {len(unused)} other calibration session(s) in "
            f"the folder not used"
        )

    # 3. drives
    drive_jobs = []
    done_count = 0
    chosen = []
    for info in drive_infos:
        cal, pair_notes = (
            (calibration, given_notes)
            if calibration is not None
            else pair_calibration(info, calibrations)
        )
        if (
            calibration is not None
            and given_sensor
            and info.sensor
            and not _same_sensor(given_sensor, info.sensor)
        ):
            pair_notes = [
                *pair_notes,
                f"warning: --calibration is of sensor {given_sensor!r}, "
                f"this drive's sensor is {info.sensor!r}: applied as given",
            ]
        model = (
            given_noise
            if given_noise is not None or calibration is not None
            else next((noises.get(i.drive_id) for i, c in calibrations if c is cal), None)
        )
        chosen.append((info, cal, pair_notes, model))
    metas = (
        [None] * len(chosen)
        if force
        else _each(
            freshness.outputs_current,
            [
                (
                    out / info.drive_id,
                    cols.DRIVE_OUTPUTS,
                    info.sha256,
                    drive_parameters(params, cal, model),
                )
                for info, cal, _, model in chosen
            ],
            remote,
        )
    )
    for (info, cal, pair_notes, model), meta in zip(chosen, metas, strict=True):
        if meta is not None and pio.KEY_SUMMARY in meta:
            res = FileResult(
                info.path,
                info.drive_id,
                DRIVE,
                SKIPPED,
                summary=json.loads(meta[pio.KEY_SUMMARY]),
                notes=json.loads(meta.get(pio.KEY_NOTES, "[]")),
            )
            results.append(res)
            done_count += 1
            tick("process", done_count, len(drive_infos), res)
        else:
            drive_jobs.append(
                (info, (info, str(out), params, cal, pair_notes, model, reader_threads))
            )
    for info, res, err in _run(executor, drive_job, drive_jobs):
        if err is not None:
            res = FileResult(info.path, info.drive_id, DRIVE, FAILED, _reason(err, info.path))
        results.append(res)
        done_count += 1
        tick("process", done_count, len(drive_infos), res)

    # 4. summary, the fleet dataset, and the record of this run
    results.sort(key=lambda r: r.drive_id)
    report = RunReport(results, out / cols.SUMMARY.file_name, report_notes)
    provenance = {
        pio.KEY_VERSION: imulog_version(),
        pio.KEY_PARAMETERS: pio.parameters_json(params.to_dict()),
    }
    pio.write_table(report.summary_path, summary_table(report.summary_rows), provenance)
    where = {i.drive_id: (i.vehicle, i.sensor) for i in infos}
    fleet.complete(out, results, where, provenance, lambda fn, calls: _each(fn, calls, remote))
    freshness.record_run(out, key, stats, report, _outputs(out, report, where))
    return report


#: Threads that read the footers of outputs in a store at once (each read waits on the network).
STORE_READERS = 32


def _each(fn: Callable[..., Any], calls: list[tuple], parallel: bool) -> list[Any]:
    """``[fn(*args) for args in calls]``; with ``parallel`` (outputs in a store, where each call
    waits on a request) on :data:`STORE_READERS` threads, in the same order."""
    if not parallel or len(calls) < 2:
        return [fn(*args) for args in calls]
    with cf.ThreadPoolExecutor(min(STORE_READERS, len(calls))) as pool:
        return list(pool.map(lambda args: fn(*args), calls))


def _load_calibration_output(path: Path | storage.StorePath) -> Calibration:
    """The ``calibration.parquet`` of an up-to-date calibration session, checked (at a URL: read
    through the store).

    Raises:
        CalibrationError, OutputError: it is unreadable or holds no calibration.
    """
    if not storage.is_url(path):
        return Calibration.load_file(storage.local_path(path))
    cal = Calibration.from_table(pio.read_table(path), str(path))
    cal.check(str(path))
    return cal


def _noise_in_store(folder: storage.StorePath) -> NoiseModel | None:
    """The noise model in ``folder/allan.parquet``'s metadata, in a store (as
    :func:`imulog.pipeline.noise_session.load_noise_model` reads a local one); ``None`` when it is
    not there or not readable."""
    from imulog.pipeline import noise as nz
    from imulog.pipeline.noise_session import ALLAN_FILE

    meta = pio.read_metadata(folder / ALLAN_FILE)
    try:
        doc = json.loads(meta[nz.KEY_NOISE]) if meta else None
        return NoiseModel.from_dict(doc, str(folder / ALLAN_FILE)) if doc is not None else None
    except (ValueError, ImulogError):
        return None


def _outputs(
    out: Path | storage.StorePath, report: RunReport, where: dict[str, tuple[str, str]]
) -> list[Path | storage.StorePath]:
    """Every file a run left: each session's outputs, the summary and each drive's fleet part."""
    kinds = {DRIVE: cols.DRIVE_OUTPUTS, CALIBRATION_KIND: cols.CALIBRATION_OUTPUTS}
    outputs: list[Path | storage.StorePath] = [
        out / r.drive_id / spec.file_name
        for r in report.results
        for spec in kinds.get(r.kind, ())  # a file that failed to be read left none
    ]
    outputs.append(report.summary_path)
    outputs += [
        fleet.part_path(out, *where.get(r.drive_id, ("", "")), r.drive_id)
        for r in report.results
        if r.kind == DRIVE
    ]
    return outputs
