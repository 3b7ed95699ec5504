"""One speed-reference preference (topics.SPEED_PREFERENCE): every place that picks one reference
of a session or of a summary row picks the same one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from imulog.cli.process import summary_lines
from imulog.pipeline import names as cols
from imulog.pipeline.drive import speed_reference
from imulog.pipeline.report import DONE, DRIVE, FileResult, RunReport
from imulog.recorder.simulation.emulator import speed_track
from imulog.schemas import topics
from imulog.schemas.session import ImuFrames, Session, SessionMetadata, SpeedReadings
from imulog.viewers.folder import _first_rmse

#: What each reference reads, constant, so that the choice shows in the value.
SPEEDS = {topics.SPEEDOMETER: 10.0, topics.OBD_SPEED: 11.0, topics.GPS_SPEED: 12.0}
RMSE = {topics.SPEEDOMETER: 1.5, topics.OBD_SPEED: 0.25, topics.GPS_SPEED: 0.75}


def _session(present: tuple[str, ...]) -> Session:
    stamp = np.arange(3, dtype=np.int64) * 1_000_000_000
    imu = ImuFrames(stamp, np.zeros((3, 3)), np.zeros((3, 3)))
    speed = {t: SpeedReadings(stamp, np.full(3, SPEEDS[t]), 0.1, "test") for t in present}
    return Session(SessionMetadata(), imu, speed=speed)


def _row(present: tuple[str, ...]) -> dict[str, object]:
    names = dict(cols.RMSE_COLUMNS)
    return {cols.DRIVE_ID: "d", **{names[t]: RMSE[t] for t in present}}


@pytest.mark.parametrize(
    ("present", "best"),
    [
        ((topics.SPEEDOMETER, topics.OBD_SPEED, topics.GPS_SPEED), topics.OBD_SPEED),
        ((topics.SPEEDOMETER, topics.GPS_SPEED), topics.SPEEDOMETER),
        ((topics.GPS_SPEED,), topics.GPS_SPEED),
    ],
)
def test_every_choice_of_a_speed_reference_is_the_same(present, best) -> None:
    assert topics.preferred_speed_topic(present) == best
    session = _session(present)
    assert speed_reference(session) == best
    assert speed_track(session)[1][0] == SPEEDS[best]
    report = RunReport(
        [FileResult("d.mcap", "d", DRIVE, DONE, summary=_row(present))], Path("summary.parquet")
    )
    _, line = summary_lines(report)
    assert f"  {RMSE[best]:.2f}  " in line
    assert _first_rmse(_row(present)).startswith(f"{RMSE[best]:.2f} (")


def test_without_a_speed_reference_nothing_is_chosen() -> None:
    session = _session(())
    assert topics.preferred_speed_topic(()) is None and speed_reference(session) is None
    assert list(speed_track(session)[1]) == [0.0, 0.0]
    assert _first_rmse(_row(())) == "-"
