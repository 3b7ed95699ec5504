"""Issue 13, item 5: annotations applied where they were typed. A speedometer reading typed 2.4 s
into a recording of a car that stands still counts from its own stamp, and one reading that
disagrees with a static IMU does not veto the stop on its own; a reference that streams still
does. The truth: a simulated session at rest for two minutes (the car never moves)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from imulog.pipeline import names as cols
from imulog.pipeline.drive import process_drive
from imulog.pipeline.params import Params, StaticParams
from imulog.pipeline.static import reference_rest_mask
from imulog.recorder.simulation.static_session import StaticOptions, simulate_static
from imulog.schemas import topics
from imulog.schemas.session import Events, SpeedReadings

RATE = 60.0


@pytest.fixture(scope="module")
def parked():
    """Two minutes at rest, no phase marks (a plain recording), one speedometer reading of
    50 km/h typed 2.4 s in."""
    s = simulate_static(StaticOptions(static_s=120.0, rate_hz=RATE)).session
    t0 = int(s.imu.stamp_ns[0])
    typed = SpeedReadings([t0 + 2_400_000_000], [50 / 3.6], [1 / 3.6], ["operator"])
    return replace(
        s,
        speed={topics.SPEEDOMETER: typed},
        events=Events.empty(),
        metadata=replace(s.metadata, kind="drive"),
    )


@pytest.mark.parametrize("method", ["zupt", "paper"])
def test_a_reading_typed_at_rest_does_not_move_a_parked_car(parked, method):
    """The car never moved: the distance stays under 1 m (it was 38 m with zupt, 1668 m with
    paper, integrated from the typed 50 km/h at t = 0), the drive starts at rest and no note
    says the speedometer ruled rest out."""
    out = process_drive(parked, None, Params(method=method), "parked")
    assert abs(out.summary[cols.DISTANCE]) < 1.0
    assert not any("not taken as rest" in n or "does not start at rest" in n for n in out.notes)
    assert not any("integration starts from" in n for n in out.notes)


def _stamps(seconds: float) -> np.ndarray:
    return (1_700_000_000_000_000_000 + np.arange(int(seconds * RATE)) * 1e9 / RATE).astype(
        np.int64
    )


def test_a_reading_counts_from_its_own_stamp():
    """Two readings of 30 km/h at 2.4 s and 2.8 s: the samples before 2.8 s (before the second
    says it too) may be rest, those from 2.8 s until 3 s after the first may not."""
    t = _stamps(10.0)
    t0 = int(t[0])
    marks = np.array([t0 + 2_400_000_000, t0 + 2_800_000_000])
    rest = reference_rest_mask(t, marks, [30 / 3.6, 30 / 3.6], 1 / 3.6, StaticParams())
    since = (t - t0) / 1e9
    assert rest[since < 2.8].all()
    assert not rest[(since >= 2.8) & (since <= 5.4)].any()
    assert rest[since > 5.8].all()


def test_a_streaming_reference_still_vetoes_rest():
    """OBD at 2.5 Hz reading 10 m/s from 20 s to 40 s (a smooth cruise the IMU may take for
    rest): ruled out from its second reading on; rest allowed where it reads 0."""
    t = _stamps(60.0)
    t0 = int(t[0])
    obd_t = t0 + (np.arange(0, 60, 0.4) * 1e9).astype(np.int64)
    since_obd = (obd_t - t0) / 1e9
    obd_v = np.where((since_obd >= 20) & (since_obd < 40), 10.0, 0.0)
    rest = reference_rest_mask(t, obd_t, obd_v, 1 / 3.6, StaticParams())
    since = (t - t0) / 1e9
    assert not rest[(since >= 20.4) & (since <= 39.6)].any()
    assert rest[since < 19.9].all() and rest[since > 43.5].all()
