"""``imulog process DIR -o OUT``: every drive below DIR to calibrated velocity and distance."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import math
import multiprocessing
import multiprocessing.forkserver
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import click

from imulog.cli.common import EXIT_PARTIAL, check_output_folder, reports_errors
from imulog.pipeline import freshness, storage
from imulog.pipeline import names as cols  # the column names alone: no pyarrow
from imulog.pipeline.params import ALIGN_CHOICES, ALIGN_LEVEL, INS, METHODS, Params
from imulog.pipeline.report import (
    CALIBRATION_KIND,
    FAILED,
    SKIPPED,
    FileResult,
    RunReport,
    jsonable,
)
from imulog.schemas.errors import InputError, one_line
from imulog.schemas.units import mps_to_kmh

#: What a worker process needs; the fork server imports it once and forks the workers from it.
WORKER_MODULE = "imulog.pipeline.runner"
_PHASES = {"inspect": "reading", "calibrate": "calibrating", "process": "processing"}


class _Progress:
    """One status line on stderr, rewritten in place; nothing at all when stderr is not a tty."""

    def __init__(self) -> None:
        self.enabled = sys.stderr.isatty()
        self.width = 0

    def __call__(self, phase: str, done: int, total: int, result: FileResult | None) -> None:
        if not self.enabled:
            return
        name = result.drive_id if result is not None else ""
        line = f"{_PHASES.get(phase, phase)} {done}/{total} {name}"[:78]
        click.echo("\r" + line.ljust(self.width), nl=False, err=True)
        self.width = len(line)

    def close(self) -> None:
        if self.enabled and self.width:
            click.echo("\r" + " " * self.width + "\r", nl=False, err=True)


def _known(value: object) -> bool:
    """Not None and not NaN: a summary value computed from JSON (None) or from the drive (NaN)."""
    return value is not None and not (isinstance(value, float) and not math.isfinite(value))


def _num(value: object, fmt: str) -> str:
    return format(value, fmt) if _known(value) else "-"


def _shown_path(path: str, folder: Path | str | None) -> str:
    """``path`` relative to ``folder`` when it is inside it, else as it is."""
    if folder is None or path in ("", cols.IN_RUN):
        return path
    if isinstance(folder, str):  # a URL
        prefix = folder.rstrip("/") + "/"
        return path[len(prefix) :] if path.startswith(prefix) else path
    try:
        return Path(path).resolve().relative_to(folder.resolve()).as_posix()
    except ValueError:
        return path


def summary_lines(report: RunReport, folder: Path | str | None = None) -> list[str]:
    """The summary as a text table: one line per drive; a calibration inside the input
    ``folder`` is shown by its path relative to it, any other as it was given."""
    header = (
        "drive",
        "calibration",
        "method",
        "distance m",
        "odometer m",
        "error m",
        "error %",
        "rmse spd m/s",
        "max km/h",
        "quality",
        "",
    )
    rows = [header]
    by_id = {r.drive_id: r for r in report.results}
    for row in report.summary_rows:
        res = by_id.get(row.get(cols.DRIVE_ID))
        cal = _shown_path(row.get(cols.CALIBRATION_SOURCE) or "", folder)
        odo = _num(row.get(cols.ODOMETER_DELTA), ".0f")
        resolution = _num(row.get(cols.ODOMETER_RESOLUTION), ".0f")
        odo_text = odo if odo == "-" else f"{odo} ±{resolution}"
        best = cols.best_speed_rmse(row)
        rmse = best[1] if best else None
        max_speed = row.get(cols.MAX_SPEED)
        rows.append(
            (
                row.get(cols.DRIVE_ID),
                cal,
                row.get(cols.METHOD),
                _num(row.get(cols.DISTANCE), ".1f")
                + (f" ±{row[cols.DISTANCE_STD]:.1f}" if _known(row.get(cols.DISTANCE_STD)) else ""),
                odo_text,
                _num(row.get(cols.DISTANCE_ERROR), "+.1f"),
                _num(row.get(cols.DISTANCE_ERROR_PERCENT), "+.2f"),
                _num(rmse, ".2f"),
                _num(mps_to_kmh(max_speed) if _known(max_speed) else None, ".1f"),
                row.get(cols.QUALITY) or "-",  # "-": an output written before the column existed
                "(up to date)" if res is not None and res.status == SKIPPED else "",
            )
        )
    widths = [max(len(str(r[i])) for r in rows) for i in range(len(header))]
    return [
        "  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows
    ]


def quality_lines(report: RunReport) -> list[str]:
    """``quality: DRIVE: doubtful: why`` for each drive whose ``quality`` is not ``ok`` (a row
    written before the column existed has none and is not listed)."""
    out = []
    for row in report.summary_rows:
        flag = row.get(cols.QUALITY)
        if flag and flag != "ok":
            why = row.get(cols.QUALITY_REASON) or ""
            out.append(f"quality: {row.get(cols.DRIVE_ID)}: {flag}" + (f": {why}" if why else ""))
    return out


def report_json(report: RunReport) -> dict[str, object]:
    """What ``imulog process --json`` prints: the summary file, each drive's summary row with
    its status and notes, each calibration session, the failed files with why, the run's notes
    (NaN as ``null``; SI units, as in ``summary.parquet``)."""
    by_id = {r.drive_id: r for r in report.results}
    drives = []
    for row in report.summary_rows:
        res = by_id.get(row.get(cols.DRIVE_ID))
        drives.append(
            {
                **jsonable(row),
                "status": res.status if res is not None else None,
                "notes": list(dict.fromkeys(res.notes)) if res is not None else [],
            }
        )
    return {
        "summary": str(report.summary_path),
        "drives": drives,
        "calibrations": [
            {"file": r.path, "id": r.drive_id, "status": r.status, "notes": r.notes}
            for r in report.results
            if r.kind == CALIBRATION_KIND and r.status != FAILED
        ],
        "failed": [{"file": r.path, "reason": r.reason} for r in report.failed],
        "notes": report.notes,
    }


class _Location(click.ParamType):
    """A local path (a :class:`Path`, checked as ``click.Path`` checks it) or the URL of a store
    (``s3://bucket/prefix``, ``gs://``, ``file://``: a ``str``, used through fsspec)."""

    name = "path or URL"

    def __init__(self, exists: bool = False) -> None:
        self.local = click.Path(exists=exists, path_type=Path)

    def convert(
        self, value: object, param: click.Parameter | None, ctx: click.Context | None
    ) -> Path | str:
        if isinstance(value, str) and storage.is_url(value):
            return value
        return self.local.convert(value, param, ctx)


def _check_locations(folder: Path | str, output: Path | str) -> None:
    """OUTPUT may be inside FOLDER, but neither FOLDER itself nor a folder that holds it.

    Raises:
        InputError: it is.
    """
    if isinstance(folder, Path) and isinstance(output, Path):
        check_output_folder(folder, output)
    elif isinstance(folder, str) and isinstance(output, str):
        inside, out = folder.rstrip("/"), output.rstrip("/")
        if out == inside or inside.startswith(out + "/"):
            what = "the input folder" if out == inside else f"a folder that holds {folder}"
            raise InputError(f"-o {output}", f"is {what}: give a separate output folder")


@click.command("process")
@click.argument("folder", type=_Location(exists=True))
@click.option(
    "-o",
    "--output",
    type=_Location(),
    default=Path("results"),
    show_default=True,
    help="Output folder, or the URL of one in an object store (s3://bucket/prefix, gs://, "
    "file://; credentials from the store's usual environment, never on the command line).",
)
@click.option(
    "--calibration",
    "calibration_file",
    type=_Location(),
    metavar="PATH",
    help="Calibration for every drive: an MCAP calibration session, or the file "
    "'imulog calibrate -o' wrote (.json or .parquet). Default: pair each drive with "
    "the latest calibration session in FOLDER recorded before it.",
)
@click.option(
    "--noise",
    "noise_file",
    type=_Location(),
    metavar="PATH",
    help="Noise model for every drive (the JSON 'imulog noise -o' wrote), for --method ins. "
    "Default: the one measured on the static holds of each drive's calibration session.",
)
@click.option(
    "--method",
    type=click.Choice(METHODS),
    default=INS,
    show_default=True,
    help="paper: plain integration (the paper's eq. 6); zupt: zero velocity at stops, "
    "drift between stops removed (a level road and a sensor along the car); ins: strapdown "
    "smoother with zero-velocity, non-holonomic and road-pitch updates, mount and biases "
    "estimated (real roads, a phone in a holder; --align does not apply), a standard deviation "
    "with every estimate.",
)
@click.option(
    "--align",
    type=click.Choice(ALIGN_CHOICES),
    default=ALIGN_LEVEL,
    show_default=True,
    help="Mounting alignment for paper and zupt. level: level the sensor with the gravity seen "
    "in the first stop "
    "(a sensor fixed along the car, as in the paper); mount: also find the forward direction "
    "from the driving accelerations (vs a speed reference when there is one), for a sensor "
    "turned in the car, e.g. a phone; none: use the sensor axes as they are.",
)
@click.option(
    "--matrix/--per-axis",
    "use_matrix",
    default=False,
    show_default=True,
    help="Apply the full 3x3 calibration matrix instead of per-axis bias and SF.",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Parallel jobs (default: all cores).",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Run the jobs on a Dask cluster: tcp://HOST:PORT (a running scheduler; its workers "
    "need imulog, and FOLDER and OUTPUT at URLs they reach) or local:N (N worker processes on "
    "this machine, started and stopped here). Needs pip install 'imulog[fleet]'.",
)
@click.option("--force", is_flag=True, help="Redo drives whose outputs are up to date.")
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print the run as one JSON object (each drive's summary row in SI units, its status "
    "and notes; calibration sessions; failed files) instead of the table.",
)
@reports_errors
def process(
    folder: Path | str,
    output: Path | str,
    calibration_file: Path | None,
    noise_file: Path | None,
    method: str,
    align: str,
    use_matrix: bool,
    jobs: int | None,
    force: bool,
    scheduler: str | None,
    as_json: bool = False,
) -> None:
    """Process every session (*.mcap) below FOLDER into Parquet under OUTPUT.

    Writes OUTPUT/<drive>/{calibration,static_intervals,corrected,integrated,comparison}.parquet,
    OUTPUT/<calibration session>/{calibration_repetitions,static_intervals,calibration}.parquet,
    OUTPUT/summary.parquet and OUTPUT/fleet/ (columns: docs/outputs.md, docs/fleet.md), and
    prints the summary. FOLDER and OUTPUT may be URLs (s3://, gs://, file://).
    """
    if scheduler is not None and jobs is not None:
        raise InputError(
            "-j", "give -j N (processes here) or --scheduler (a Dask cluster), not both"
        )
    if isinstance(folder, Path) and folder.is_file() and folder.suffix != ".mcap":
        raise InputError(
            str(folder),
            "is a file, not a folder of sessions (or an .mcap "
            "session): give the folder that holds the .mcap files",
        )
    _check_locations(folder, output)
    for option, value in (("--calibration", calibration_file), ("--noise", noise_file)):
        if isinstance(value, str):  # a URL
            raise InputError(
                f"{option} {value}",
                "give a local file (the command reads it and sends it to the workers)",
            )
    params = Params(method=method, align=align, use_matrix=use_matrix)
    key = freshness.run_key(folder, output, params, calibration_file, noise_file)
    # nothing changed since the last run: its record answers, before numpy or pyarrow is loaded
    report = None if force else freshness.unchanged_run(folder, output, key)
    if report is None:
        report = _run(
            folder,
            output,
            params,
            calibration_file,
            jobs or os.cpu_count() or 1,
            force,
            noise_file,
            scheduler,
        )
    if as_json:
        click.echo(json.dumps(report_json(report)))
        for res in report.failed:
            click.echo(f"imulog: error: {one_line(res.reason)}", err=True)
        if report.failed:
            sys.exit(EXIT_PARTIAL)
        return
    _report(report, output, folder)


def worker_pool(jobs: int) -> cf.ProcessPoolExecutor:
    """``jobs`` worker processes forked from a fork server that imports the pipeline once. Called
    before this process imports the pipeline, so that both import it at the same time; one worker
    per core (the jobs then read without the reader's unpacking thread: it would only compete)."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([WORKER_MODULE])
    multiprocessing.forkserver.ensure_running()
    return cf.ProcessPoolExecutor(
        max_workers=jobs, mp_context=ctx, initializer=_start_worker, initargs=(os.getpid(),)
    )


def _start_worker(parent_pid: int) -> None:
    """Each worker process ends when the ``imulog process`` that started it is gone (even killed
    with SIGKILL: nothing can then tell the pool to stop)."""
    from imulog.cli.common import exit_with_parent

    exit_with_parent(parent_pid)


def _run(
    folder: Path | str,
    output: Path | str,
    params: Params,
    calibration_file: Path | None,
    jobs: int,
    force: bool,
    noise_file: Path | None = None,
    scheduler: str | None = None,
) -> RunReport:
    """The run itself, with ``jobs`` worker processes (none for one job), or on the Dask cluster
    at ``scheduler``; the jobs read with the reader's unpacking thread only when they run here
    (in a pool or a cluster every core already has a job)."""
    with _executor(jobs, scheduler) as executor:
        from imulog.pipeline.runner import process_folder

        progress = _Progress()
        try:
            return process_folder(
                folder,
                output,
                params,
                calibration=calibration_file,
                executor=executor,
                force=force,
                progress=progress,
                noise=noise_file,
                reader_threads=executor is None,
            )
        finally:
            progress.close()


@contextlib.contextmanager
def _executor(jobs: int, scheduler: str | None) -> Iterator[cf.Executor | None]:
    """Where the jobs run: the Dask cluster at ``scheduler``, else ``jobs`` worker processes
    (started before the pipeline is imported here: :func:`worker_pool`), else this process
    (``None``); closed when the block ends."""
    if scheduler is not None:
        from imulog.pipeline.cluster import dask_executor

        with dask_executor(scheduler) as cluster:
            yield cluster
        return
    pool = worker_pool(jobs) if jobs > 1 else None
    try:
        yield pool
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)


def _report(report: RunReport, output: Path | str, folder: Path | str) -> None:
    drives = report.drives
    if drives:
        shown = folder if isinstance(folder, str) else folder if folder.is_dir() else folder.parent
        for line in summary_lines(report, shown):
            click.echo(one_line(line))
    for res in report.results:
        if res.status != FAILED:
            for note in dict.fromkeys(res.notes):
                click.echo(one_line(f"note: {res.drive_id}: {note}"))
    for line in quality_lines(report):
        click.echo(one_line(line))
    for note in report.notes:
        click.echo(one_line(f"note: {note}"))
    done = sum(r.status != FAILED and r.status != SKIPPED for r in drives)
    skipped = sum(r.status == SKIPPED for r in drives)
    cals = sum(r.kind == CALIBRATION_KIND and r.status != FAILED for r in report.results)
    click.echo(
        f"{len(drives)} drive(s) in {report.summary_path} ({done} processed, {skipped} up "
        f"to date), {cals} calibration session(s), {len(report.failed)} failed"
    )
    for res in report.failed:
        click.echo(f"imulog: error: {one_line(res.reason)}", err=True)
    if report.failed:
        sys.exit(EXIT_PARTIAL)
