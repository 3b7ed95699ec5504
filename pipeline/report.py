"""What a run of the batch runner did: one :class:`FileResult` per session file, gathered in a
:class:`RunReport`. Plain data (no numpy, no pyarrow): the command line prints it, and the record
of the last run (:mod:`imulog.pipeline.freshness`) stores it as JSON."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from imulog.pipeline import names

if TYPE_CHECKING:
    from imulog.pipeline.storage import StorePath

#: Session kinds (the ``kind`` of the session metadata; a session that does not say is a drive).
DRIVE = "drive"
CALIBRATION_KIND = "calibration"
#: Result status of one file.
DONE, SKIPPED, FAILED = "done", "skipped", "failed"


@dataclass
class FileResult:
    """What happened to one file: ``status`` done / skipped / failed, with the reason when failed,
    the summary row of a drive (column -> value), and notes."""

    path: str
    drive_id: str
    kind: str
    status: str
    reason: str = ""
    summary: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)


@dataclass
class RunReport:
    """Everything a run did: one result per session file, and where the summary table is."""

    results: list[FileResult]
    summary_path: Path | StorePath  # a StorePath when the outputs are at a URL
    notes: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[FileResult]:
        return [r for r in self.results if r.status == FAILED]

    @property
    def drives(self) -> list[FileResult]:
        return [r for r in self.results if r.kind == DRIVE and r.status != FAILED]

    @property
    def summary_rows(self) -> list[dict[str, Any]]:
        """The rows of ``summary.parquet``: one per drive done or up to date, by drive id."""
        rows = (r.summary for r in self.results if r.kind == DRIVE and r.summary is not None)
        return sorted(rows, key=lambda s: s[names.DRIVE_ID])


def jsonable(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with non-finite floats as ``None`` (JSON has no NaN)."""
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()
    }
