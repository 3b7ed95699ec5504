"""The quality flag: each rule from constructed inputs, and the drives that need it."""

from __future__ import annotations

import math

import numpy as np
import pyarrow.parquet as pq
from click.testing import CliRunner

from imulog.cli.main import cli
from imulog.pipeline import columns as cols
from imulog.pipeline.quality import DOUBTFUL, OK, UNUSABLE, drive_quality
from tests.conftest import SAMPLES

FLAT = np.full(100, 10.0)


def quality(**changes):
    args = dict(
        uses_uncertainty=False,
        stops=2,
        calibrated=True,
        velocity=FLAT,
        velocity_std=np.full(100, np.nan),
        distance=1000.0,
        distance_std=math.nan,
    )
    return drive_quality(**{**args, **changes})


def test_a_bounded_calibrated_drive_is_ok() -> None:
    q = quality()
    assert q.flag == OK and q.reason == ""


def test_negative_speed_is_unusable_beyond_its_own_uncertainty() -> None:
    dip = FLAT.copy()
    dip[50] = -1.5
    assert quality(velocity=dip).flag == UNUSABLE
    assert "negative speed" in quality(velocity=dip).reason
    # the same dip inside 3 sigma of a method that says how uncertain it is: not by itself
    q = quality(
        velocity=dip, uses_uncertainty=True, velocity_std=np.full(100, 0.6), distance_std=5.0
    )
    assert q.flag == OK
    assert quality(velocity=np.where(FLAT > 0, -0.9, 0.0)).flag != UNUSABLE  # within 1 m/s


def test_stops_and_calibration() -> None:
    assert quality(stops=0, calibrated=False).flag == UNUSABLE
    assert quality(stops=0).flag == DOUBTFUL
    assert quality(calibrated=False).flag == DOUBTFUL
    # ins estimates its biases: no calibration alone is fine, no stop is doubtful
    ins = dict(uses_uncertainty=True, velocity_std=np.full(100, 0.1), distance_std=5.0)
    assert quality(calibrated=False, **ins).flag == OK
    assert quality(stops=0, **ins).flag == DOUBTFUL


def test_own_uncertainty_and_references() -> None:
    ins = dict(uses_uncertainty=True, velocity_std=np.full(100, 0.1))
    assert quality(distance_std=25.0, **ins).flag == DOUBTFUL  # 2.5 %
    assert quality(distance_std=250.0, **ins).flag == UNUSABLE  # 25 %
    # odometer: 100 m steps allow 3 * 100 / sqrt(6) = 122 m with a sure estimate
    assert quality(odometer_error=100.0, odometer_resolution=100.0).flag == OK
    assert quality(odometer_error=130.0, odometer_resolution=100.0).flag == DOUBTFUL
    assert quality(speed_rmse={"/vehicle/obd_speed": 1.4}).flag == OK
    q = quality(
        speed_rmse={"/vehicle/obd_speed": 2.0}, speed_resolution={"/vehicle/obd_speed": 0.28}
    )
    assert q.flag == DOUBTFUL and "/vehicle/obd_speed" in q.reason


def test_the_real_highway_minute_is_flagged(tmp_path) -> None:
    """comma2k19 without a stop or a calibration: zupt's -330 m is `unusable` and its
    calibration `none`; ins's estimate is `doubtful` (no stop); the paper drives are `ok`."""
    rows = {}
    for method in ("zupt", "ins"):
        out = tmp_path / method
        result = CliRunner().invoke(
            cli, ["process", str(SAMPLES), "-o", str(out), "--method", method, "-j", "1"]
        )
        assert result.exit_code == 0, result.output
        rows[method] = {
            r[cols.DRIVE_ID]: r for r in pq.read_table(out / "summary.parquet").to_pylist()
        }
    comma = "real/comma2k19_rav4_seg40"
    assert rows["zupt"][comma][cols.QUALITY] == UNUSABLE
    assert rows["zupt"][comma][cols.CALIBRATION_SOURCE] == cols.NO_CALIBRATION
    assert "negative speed" in rows["zupt"][comma][cols.QUALITY_REASON]
    assert rows["ins"][comma][cols.QUALITY] == DOUBTFUL
    assert "no stop" in rows["ins"][comma][cols.QUALITY_REASON]
    for method in rows:
        for name in ("drive_40kmh", "drive_60kmh", "drive_75kmh"):
            assert rows[method][name][cols.QUALITY] == OK, (method, name)
