"""The processing parameters: the static detector's settings, the integration method and the
mounting alignment. Plain data with no numeric imports, so the command line and the record of the
last run (:mod:`imulog.pipeline.last_run`) use them without loading numpy or pyarrow."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

#: Integration methods (:mod:`imulog.pipeline.integrate`).
PAPER = "paper"
ZUPT = "zupt"
METHODS = (PAPER, ZUPT)

#: ``Params.align`` values: no alignment, levelling only, the full mounting alignment.
ALIGN_NONE, ALIGN_LEVEL, ALIGN_MOUNT = "none", "level", "mount"
ALIGN_CHOICES = (ALIGN_NONE, ALIGN_LEVEL, ALIGN_MOUNT)


@dataclass(frozen=True)
class StaticParams:
    """Static-interval detector settings (:mod:`imulog.pipeline.static`). ``window_s``:
    moving-variance window (s); ``factor``: threshold over the noise floor; ``quantile``: which low
    quantile of the moving variance is the noise floor; ``min_duration_s``: shortest interval kept
    (s; 3 s keeps a short real stop, e.g. the last one of the VehSense trip, and makes no false
    stop on the simulated drives); ``max_rest_speed``: a speed reference reading above this (m/s,
    or above its resolution if that is coarser) rules rest out; ``reference_gap_s``: a reading
    speaks for the samples within this many seconds of it."""

    window_s: float = 2.0
    factor: float = 2.0
    quantile: float = 0.05
    min_duration_s: float = 3.0
    max_rest_speed: float = 0.5
    reference_gap_s: float = 3.0

    def __post_init__(self) -> None:
        if (self.window_s <= 0 or self.factor <= 1 or not 0 < self.quantile < 1
                or not self.max_rest_speed >= 0 or not self.reference_gap_s >= 0):  # fmt: skip
            raise ValueError(f"invalid static-detector parameters: {self}")


@dataclass(frozen=True)
class Params:
    """Processing parameters (all of them go into the outputs' provenance).

    ``method``: ``zupt`` or ``paper``; ``align``: ``none``, ``level`` (level the sensor with the
    gravity of the first static interval; the default, and the paper's set-up of a sensor fixed
    along the car) or ``mount`` (the full sensor-to-vehicle rotation of
    :mod:`imulog.pipeline.alignment`, for a sensor turned in the car); ``True`` / ``False`` are
    taken as ``level`` / ``none``; ``use_matrix``: apply the full 3x3 calibration instead of
    per-axis bias and SF (a multi-position calibration always uses its matrix);
    ``use_events``: let ``phase`` events restrict where a drive may be static; ``static``: the
    static-interval detector's settings.
    """

    method: str = ZUPT
    align: str = ALIGN_LEVEL
    use_matrix: bool = False
    use_events: bool = True
    static: StaticParams = field(default_factory=StaticParams)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if isinstance(self.align, bool):  # the former --align/--no-align flag
            object.__setattr__(self, "align", ALIGN_LEVEL if self.align else ALIGN_NONE)
        if self.align not in ALIGN_CHOICES:
            raise ValueError(f"align must be one of {ALIGN_CHOICES}, got {self.align!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
