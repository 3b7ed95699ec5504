"""The ``ins`` method on the shared real recordings, held against their READMEs' references.

- VehSense (a phone tilted 41 deg in a holder, 5 stops): each drive between two stops against the
  distance integrated from the car's OBD-II speed, with the default options (the mount is
  estimated: no ``--align mount``). The reference itself is only so good: whole km/h at about
  2.5 Hz, and on the short drives the phone's GPS disagrees with it by +2.4 / +2.0 / -4.6 %
  (README); 2.5 % is the bound here, within that disagreement. ``zupt`` with the full mounting
  alignment is off by 4-13 % on the same drives.
- comma2k19 (a highway minute without a stop): against the car's CAN speed. Without a stop only
  the non-holonomic constraint bounds the speed's drift, so the final speed error is held to the
  method's own 2-sigma, and the note that says so.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPO, SAMPLES, SHARED

from imulog.pipeline import columns as cols
from imulog.pipeline.drive import process_drive
from imulog.pipeline.params import INS, InsParams, Params
from imulog.recorder.offline.csv_session import import_csv
from imulog.schemas import read_session, topics

VEHSENSE = SHARED / "realdata" / "vehsense_phone_obd_2018-08-04"
MAPPING = REPO / "mappings" / "vehsense_phone_obd_2018-08-04.toml"
COMMA = SAMPLES / "real" / "comma2k19_rav4_seg40.mcap"
#: README "Segments": the drives between stops (t_s), the long one first.
DRIVES = [(5.7, 302.6), (378.1, 433.2), (459.2, 500.3), (531.1, 573.4)]


@pytest.fixture(scope="module")
def vehsense():
    if not VEHSENSE.is_dir():
        pytest.skip(
            f"{VEHSENSE} not found: the shared real recordings are not beside the repository"
        )
    session = import_csv(MAPPING, VEHSENSE)
    return session, {
        m: process_drive(session, None, Params(method=m, align="mount")) for m in (INS, "zupt")
    }


def _obd_distance(session, ta: float, tb: float) -> float:
    obd = session.speed[topics.OBD_SPEED]
    t = (obd.stamp_ns - session.imu.stamp_ns[0]) / 1e9
    inside = (t > ta) & (t < tb)
    tt = np.concatenate(([ta], t[inside], [tb]))
    return float(np.trapezoid(np.interp(tt, t, obd.speed), tt))


def _estimate_over(out, session, ta: float, tb: float) -> float:
    integ = out.tables[cols.INTEGRATED.name]
    t, d = integ[cols.TIME_S].to_numpy(), integ[cols.DISTANCE].to_numpy()
    return float(np.interp(tb, t, d) - np.interp(ta, t, d))


def test_vehsense_each_drive_against_obd(vehsense) -> None:
    """From the middle of the stop before to the middle of the stop after (the README's drive
    ends are where the stops end and begin), ``ins`` within 2.5 % of the OBD distance and closer
    to it than ``zupt --align mount`` on every drive."""
    session, out = vehsense
    assert out[INS].summary[cols.ALIGN_METHOD] == "ins"
    assert out[INS].summary[cols.REFUSED_STOPS] == 0
    for (a, b), (prev_end, next_start) in zip(
        DRIVES, [(0.0, 310.0), (350.0, 445.0), (446.0, 515.0), (516.0, 577.0)], strict=True
    ):
        ta, tb = max(a - 2.0, prev_end), min(b + 2.0, next_start)
        obd = _obd_distance(session, ta, tb)
        ins_error = _estimate_over(out[INS], session, ta, tb) / obd - 1.0
        zupt_error = _estimate_over(out["zupt"], session, ta, tb) / obd - 1.0
        assert abs(ins_error) < 0.025, (a, b, ins_error)
        assert abs(ins_error) < abs(zupt_error), (a, b, ins_error, zupt_error)


def test_vehsense_speed_rmse_against_obd(vehsense) -> None:
    """The whole trip's speed against the OBD readings: within 0.35 m/s RMS (the whole-km/h
    reading alone is 0.08 m/s RMS, its latency and 2.5 Hz rate more), where ``zupt`` is over
    2 m/s."""
    _, out = vehsense
    assert out[INS].summary[cols.RMSE_COLUMNS[1][1]] < 0.35
    assert out["zupt"].summary[cols.RMSE_COLUMNS[1][1]] > 2.0


def test_vehsense_segments_table(vehsense) -> None:
    """One row per drive between the stops the filter accepted (and the creep at 312-316 s), each
    with the OBD distance over the same span; the estimate's standard deviation is given."""
    session, out = vehsense
    segs = out[INS].tables[cols.SEGMENTS.name]
    assert segs.num_rows >= 4
    std = segs[cols.DISTANCE_STD].to_numpy(zero_copy_only=False)
    assert np.all(np.isfinite(std)) and np.all(std > 0)
    obd = segs["obd_distance"].to_numpy(zero_copy_only=False)
    long = int(np.argmax(segs[cols.DURATION_S].to_numpy()))
    assert obd[long] == pytest.approx(4540, rel=0.01)  # README: 4.54 km from 5.7 to 302.6 s


@pytest.fixture(scope="module")
def comma():
    session = read_session(COMMA)
    return session, {
        road: process_drive(session, None, Params(method=INS, ins=InsParams(road_state=road)))
        for road in (True, False)
    }


def test_comma2k19_without_a_stop(comma) -> None:
    session, out = comma
    can = session.speed[topics.OBD_SPEED]
    integ = out[True].tables[cols.INTEGRATED.name]
    v, sd = integ[cols.VELOCITY].to_numpy(), integ[cols.VELOCITY_STD].to_numpy()
    final_error = v[-1] - can.speed[-1]
    assert abs(final_error) < 2.0 * sd[-1]  # honest: within its own 2 sigma
    assert abs(final_error) < 1.5  # the aim
    assert out[True].summary[cols.DISTANCE] == pytest.approx(1004, rel=0.1)  # README: CAN 1004 m
    assert any("no stop" in note and "cannot be trusted far" in note for note in out[True].notes)
    # the road-pitch state does not make the stop-less drive worse
    rmse = {road: out[road].summary[cols.RMSE_COLUMNS[1][1]] for road in out}
    assert rmse[True] <= rmse[False] + 0.05
    assert rmse[True] < 1.5  # zupt: 24.5 m/s on this minute
