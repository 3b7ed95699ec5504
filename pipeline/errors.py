"""Errors the pipeline raises. All derive from :class:`imulog.schemas.errors.ImulogError`."""

from __future__ import annotations

from pathlib import Path

from imulog.schemas.errors import ImulogError


class PipelineError(ImulogError):
    """A session that cannot be processed: names the session (file or id) and what is wrong."""

    def __init__(self, where: str | Path, reason: str) -> None:
        self.where = str(where)
        self.reason = reason
        super().__init__(f"{self.where}: {reason}")

    def __reduce__(self) -> tuple:  # picklable, so it can come back from a worker process
        return (type(self), (self.where, self.reason))


class CalibrationError(PipelineError):
    """A calibration session or file that gives no usable estimate (too few holds, missing axis)."""


class CalibrationSkippedError(CalibrationError):
    """A calibration session that no method in ``imulog process`` can estimate by itself (too few
    positions and poses): the run leaves it out with this note instead of failing on it."""


class OutputError(PipelineError):
    """An output that cannot be written or an existing output that cannot be read."""


class JobError(ImulogError):
    """An ``ImulogError`` raised in a worker, carried back as its one-line message (any error
    type pickles this way, whatever its constructor takes)."""
