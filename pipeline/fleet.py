"""The fleet dataset: the summary row of every drive processed into one output folder, by any run,
partitioned by vehicle and sensor, for queries across runs (DuckDB, Polars, pyarrow.dataset;
docs/fleet.md).

``OUT/summary.parquet`` is the summary of one run (the drives of its input folder). In addition,
each drive has its row in ``OUT/fleet/vehicle=<v>/sensor=<s>/part-<drive>.parquet``: the
summary's columns (docs/outputs.md), the drive's current result. The job that processes a drive
writes its part right after the drive's other outputs (so a drive processed again, with other
parameters or a new imulog version, replaces its row); at the end of a run the runner writes the
part of any drive of the run that lacks one (a folder made before the dataset existed, a worker
that died between the drive's outputs and its part) and removes a drive's part from a partition it
no longer belongs to (its session's vehicle or sensor was corrected). Drives that other runs
processed into the same ``OUT`` (other input folders: each day's uploads, say) keep their parts:
the dataset is the fleet's, the summary the run's.

The partition values are the session metadata's ``vehicle`` and ``sensor``, percent-encoded as
Hive, DuckDB, Polars and pyarrow read them (a space is ``%20``, a slash ``%2F``); an empty one is
``__HIVE_DEFAULT_PARTITION__``, read back as null. They are in the path only, not in the files.
Floats that are not numbers are nulls, as in a summary read back from a run's record. Each part is
written atomically (a temporary name, then a rename or a copy: a query never reads half a part),
locally or in a store (:mod:`imulog.pipeline.storage`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any
from urllib.parse import quote

from imulog.pipeline import parquet_io as pio
from imulog.pipeline import storage
from imulog.pipeline.report import DRIVE, FAILED, FileResult, jsonable

FOLDER = "fleet"
#: The partition keys (in the path only).
VEHICLE = "vehicle"
SENSOR = "sensor"
#: What Hive, DuckDB, Polars and pyarrow read as a null partition value.
NULL_PARTITION = "__HIVE_DEFAULT_PARTITION__"
#: Longest file name of a part made from the drive id (longer ids are hashed).
_MAX_NAME = 200

Location = Path | storage.StorePath


def partition_value(value: str) -> str:
    """``value`` as a Hive partition directory value: percent-encoded (UTF-8), everything but
    letters, digits and ``-_.~``; empty as :data:`NULL_PARTITION`."""
    return quote(value, safe="") if value else NULL_PARTITION


def part_name(drive_id: str) -> str:
    """The file name of a drive's part: ``part-<drive id, percent-encoded>.parquet`` (a SHA-256
    prefix of the id when that is too long for a file name)."""
    name = f"part-{quote(drive_id, safe='')}.parquet"
    if len(name) > _MAX_NAME:
        name = f"part-{hashlib.sha256(drive_id.encode()).hexdigest()[:32]}.parquet"
    return name


def partition(out: Location, vehicle: str, sensor: str) -> Location:
    """The folder of one vehicle and sensor: ``OUT/fleet/vehicle=<v>/sensor=<s>``."""
    return (
        out
        / FOLDER
        / f"{VEHICLE}={partition_value(vehicle)}"
        / f"{SENSOR}={partition_value(sensor)}"
    )


def part_path(out: Location, vehicle: str, sensor: str, drive_id: str) -> Location:
    """Where a drive's part is."""
    return partition(out, vehicle, sensor) / part_name(drive_id)


def write_part(
    out: Location,
    vehicle: str,
    sensor: str,
    summary: Mapping[str, Any],
    metadata: Mapping[str, str] | None = None,
) -> Location:
    """Write a drive's part (its summary row) atomically; return its path.

    Raises:
        OutputError: it cannot be written.
    """
    from imulog.pipeline import names
    from imulog.pipeline.drive import summary_table

    path = part_path(out, vehicle, sensor, summary[names.DRIVE_ID])
    pio.write_table(path, summary_table([jsonable(dict(summary))]), metadata)
    return path


def _existing(out: Location) -> dict[str, list[Location]]:
    """Every part now in ``OUT/fleet``, by file name (one listing)."""
    folder = out / FOLDER
    if isinstance(folder, storage.StorePath):
        files = storage.list_files(folder)
    else:
        files = [str(p.relative_to(folder)) for p in Path(folder).glob("*/*/part-*.parquet")]
    parts: dict[str, list[Location]] = {}
    for rel in files:
        pieces = rel.split("/")
        if len(pieces) == 3 and pieces[2].startswith("part-") and pieces[2].endswith(".parquet"):
            parts.setdefault(pieces[2], []).append(folder / pieces[0] / pieces[1] / pieces[2])
    return parts


def complete(
    out: Location,
    results: Iterable[FileResult],
    where: Mapping[str, tuple[str, str]],
    metadata: Mapping[str, str] | None = None,
    each: Callable[[Callable[..., Any], list[tuple]], list[Any]] | None = None,
) -> None:
    """After a run: every drive of ``results`` that is done or up to date has its part, in the
    partition of its ``where[drive_id] = (vehicle, sensor)``, and only there. ``each`` runs the
    writes (``each(fn, [args, ...])``: threads, for a store); default one after another.

    Raises:
        OutputError: a part cannot be written.
    """
    parts = _existing(out)
    missing, stale = [], []
    for res in results:
        if res.kind != DRIVE or res.status == FAILED or res.summary is None:
            continue
        vehicle, sensor = where.get(res.drive_id, ("", ""))
        wanted = part_path(out, vehicle, sensor, res.drive_id)
        have = parts.get(part_name(res.drive_id), [])
        if wanted not in have:
            missing.append((out, vehicle, sensor, res.summary, metadata))
        stale += [p for p in have if p != wanted]
    run = each or (lambda fn, calls: [fn(*args) for args in calls])
    run(write_part, missing)
    for path in stale:
        _remove(path)


def remove_stale_temporaries(out: Path) -> None:
    """Delete the temporaries that a killed run left in the partitions of a local ``OUT/fleet``
    (a store's are swept with the rest of ``OUT`` when a run starts)."""
    for folder in Path(out, FOLDER).glob("*/*/"):
        pio.remove_stale_temporaries(folder)


def _remove(path: Location) -> None:
    if isinstance(path, storage.StorePath):
        storage.remove(path)
    else:
        Path(path).unlink(missing_ok=True)
