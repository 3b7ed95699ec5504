"""comma2k19 RAV4 segment (shared/realdata): import with the [forward, right, down] axis map,
held against the README's row counts, CAN distance and the acc_x vs dv/dt fit."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPO, SHARED

from imulog.pipeline import columns as cols
from imulog.pipeline.drive import process_drive
from imulog.pipeline.params import Params
from imulog.recorder.offline.csv_session import import_csv
from imulog.schemas import topics

DATA = SHARED / "realdata" / "comma2k19_rav4_seg40"
MAPPING = REPO / "mappings" / "comma2k19_rav4_seg40.toml"
pytestmark = pytest.mark.skipif(
    not DATA.is_dir(),
    reason=f"{DATA} not found: the shared real recordings are not beside the repository",
)


@pytest.fixture(scope="module")
def session():
    return import_csv(MAPPING, DATA)


def test_import(session) -> None:
    assert len(session.imu) == 6256
    assert session.metadata.rate_hz == pytest.approx(104.4, abs=0.1)
    assert len(session.speed[topics.OBD_SPEED]) == 4974
    assert len(session.speed[topics.GPS_SPEED]) == 579
    can = session.speed[topics.OBD_SPEED]
    assert np.trapezoid(can.speed, can.stamp_ns / 1e9) == pytest.approx(1004, abs=3)
    assert session.metadata.started_at.startswith("2018-08-02T16:14:48")  # 08:34:47 PDT + 40 min
    assert "comma.ai" in session.metadata.notes


def test_axes_are_vehicle_frame(session) -> None:
    f = session.imu.specific_force
    assert f[:, 2].mean() == pytest.approx(9.66, abs=0.02)  # README: mean acc_z -9.66 (z down)
    # README: fitted over the segment, acc_x = 0.80 dv/dt - 0.62 m/s^2 (x stays forward)
    can = session.speed[topics.OBD_SPEED]
    t = (session.imu.stamp_ns - session.imu.stamp_ns[0]) / 1e9
    tc = (can.stamp_ns - session.imu.stamp_ns[0]) / 1e9
    v = np.interp(t, tc, can.speed)
    dv = np.gradient(v, t)
    k = int(round(1.0 * session.metadata.rate_hz))
    smooth = np.convolve(dv, np.ones(k) / k, mode="same")
    ax = np.convolve(f[:, 0], np.ones(k) / k, mode="same")
    slope, intercept = np.polyfit(smooth[k:-k], ax[k:-k], 1)
    assert slope == pytest.approx(0.80, abs=0.08)
    assert intercept == pytest.approx(-0.62, abs=0.08)


def test_process_finds_no_rest_and_starts_from_can_speed(session) -> None:
    """README: no stationary period (7.97-19.84 m/s); it rises from 8 m/s. The detector alone
    calls part of the cruise rest; the CAN speed rules it out, and the integration starts from
    the CAN speed at the first sample (zupt: exactly that speed; ins takes it as a prior within
    the reading's resolution, tests/test_ins_realdata.py)."""
    out = process_drive(session, None, Params(method="zupt"))
    s = out.summary
    assert s[cols.STATIC_COUNT] == 0
    assert any("not taken as rest" in n for n in out.notes)
    assert s[cols.INITIAL_SPEED_SOURCE] == topics.OBD_SPEED
    assert 7.97 - 0.01 <= s[cols.INITIAL_SPEED] <= 8.1
    v = out.tables[cols.INTEGRATED.name][cols.VELOCITY].to_numpy()
    assert v[0] == s[cols.INITIAL_SPEED]
