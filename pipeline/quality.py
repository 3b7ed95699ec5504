"""How far a drive's estimate can be trusted: ``ok``, ``doubtful`` or ``unusable``, and why.

The flag looks at what bounds the estimate's drift and at what the estimate itself says:

- **unusable**: the estimated speed runs negative (more than 1 m/s, and beyond 3 sigma where the
  method gives one): the drift is larger than the motion; or ``paper``/``zupt`` on a drive with no
  stop and no calibration (nothing bounds the drift); or ``ins`` with a distance uncertain by
  more than 20 %;
- **doubtful**: no stop (no zero-velocity update: ``ins`` is bounded by its non-holonomic
  constraint only); ``paper``/``zupt`` without a calibration (the bias from the drive's own rest,
  the scale factor not corrected); ``ins`` with a distance uncertain by more than 2 %; or a
  reference that disagrees more than both allow: the odometer by more than 3 sigma of the
  estimate and the readings' resolution together, a speed reference by an RMS over 1.5 m/s and
  over 3 times the estimate's mean sigma with the reference's rounding.

The references judge the estimate here; they never enter it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imulog.schemas.units import mps_to_kmh

OK, DOUBTFUL, UNUSABLE = "ok", "doubtful", "unusable"
_RANK = {OK: 0, DOUBTFUL: 1, UNUSABLE: 2}

#: The estimated speed may dip below zero by this much (m/s) before it says the drift won.
NEGATIVE_SPEED = 1.0
#: Relative distance uncertainty (1 sigma) over which an estimate is doubtful / unusable.
DOUBTFUL_DISTANCE_STD, UNUSABLE_DISTANCE_STD = 0.02, 0.20
#: A speed reference disagreeing by more than this RMS (m/s) can make an estimate doubtful.
SPEED_RMSE_DOUBTFUL = 1.5


@dataclass
class Quality:
    """The flag and its reasons (worst first)."""

    flag: str = OK
    reasons: list[str] = field(default_factory=list)

    def add(self, flag: str, reason: str) -> None:
        if _RANK[flag] > _RANK[self.flag]:
            self.flag = flag
            self.reasons.insert(0, reason)
        else:
            self.reasons.append(reason)

    @property
    def reason(self) -> str:
        return "; ".join(self.reasons)


def _finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)


def drive_quality(
    *,
    uses_uncertainty: bool,
    stops: int,
    calibrated: bool,
    velocity: np.ndarray,
    velocity_std: np.ndarray,
    distance: float,
    distance_std: float,
    odometer_error: float = math.nan,
    odometer_resolution: float = math.nan,
    speed_rmse: dict[str, float] | None = None,
    speed_resolution: dict[str, float] | None = None,
) -> Quality:
    """The :class:`Quality` of one drive (see the module docstring).

    ``uses_uncertainty``: the method gives standard deviations (``ins``); ``stops``: the stops
    its zero-velocity update used; ``calibrated``: a calibration was applied; ``velocity`` and
    ``velocity_std`` (n,) m/s; ``distance`` and ``distance_std`` m at the end; the odometer's
    error (estimate - delta, m) and resolution (m) where two readings bound the drive; each speed
    reference's RMS difference and resolution (m/s), by topic.
    """
    q = Quality()
    v = np.asarray(velocity, dtype=np.float64)
    sd = np.nan_to_num(np.asarray(velocity_std, dtype=np.float64), nan=0.0)
    if len(v):
        allowed = np.maximum(NEGATIVE_SPEED, 3.0 * sd if uses_uncertainty else 0.0)
        below = v < -allowed
        if below.any():
            q.add(
                UNUSABLE,
                f"negative speed (down to {mps_to_kmh(v.min()):.0f} km/h): the drift is "
                f"larger than the motion",
            )
    if stops == 0:
        if uses_uncertainty:
            q.add(DOUBTFUL, "no stop: only the non-holonomic constraint bounds the drift")
        elif not calibrated:
            q.add(UNUSABLE, "no stop and no calibration: nothing bounds the drift")
        else:
            q.add(DOUBTFUL, "no stop: no zero-velocity update bounds the drift")
    if not calibrated and not uses_uncertainty and stops:
        q.add(
            DOUBTFUL,
            "no calibration: the bias from the drive's own rest only, the scale "
            "factor not corrected",
        )
    if uses_uncertainty and _finite(distance_std) and abs(distance) > 0:
        relative = distance_std / abs(distance)
        if relative > UNUSABLE_DISTANCE_STD:
            q.add(UNUSABLE, f"the distance is uncertain by {100 * relative:.0f} % (1 sigma)")
        elif relative > DOUBTFUL_DISTANCE_STD:
            q.add(DOUBTFUL, f"the distance is uncertain by {100 * relative:.1f} % (1 sigma)")
    if _finite(odometer_error) and _finite(odometer_resolution):
        sigma = math.hypot(
            distance_std if _finite(distance_std) else 0.0, odometer_resolution / math.sqrt(6.0)
        )
        if abs(odometer_error) > 3.0 * sigma:
            q.add(
                DOUBTFUL,
                f"the odometer disagrees by {odometer_error:+.0f} m, more than both "
                f"allow (3 sigma: {3 * sigma:.0f} m)",
            )
    mean_sd = float(np.mean(sd)) if len(sd) else 0.0
    for topic, rmse in (speed_rmse or {}).items():
        res = (speed_resolution or {}).get(topic, 0.0) or 0.0
        allowed = max(SPEED_RMSE_DOUBTFUL, 3.0 * (mean_sd + res / math.sqrt(12.0)))
        if _finite(rmse) and rmse > allowed:
            q.add(DOUBTFUL, f"{topic} disagrees by {rmse:.1f} m/s RMS, more than both allow")
    return q
