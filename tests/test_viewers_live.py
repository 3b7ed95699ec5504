"""The live view: frames fed as a recorder would (small batches) reach the recording whole, the
recorder's call only queues them, and once the bias is found at rest the running velocity follows
the simulated truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from imulog.recorder.simulation import DriveOptions, simulate_drive
from imulog.schemas import topics
from imulog.schemas.units import KMH_PER_MPS
from imulog.viewers import entities as ent
from imulog.viewers.live import LiveView
from imulog.viewers.spawn import Target
from tests.test_viewers_rrd import read_rrd, series

#: Frames per call: 100 ms at 60 Hz, as a driver hands them over.
BATCH = 6
#: What the running estimate may be off the truth (km/h): scale factor (0.4 %) and bias drift.
VELOCITY_TOLERANCE_KMH = 0.5


@pytest.fixture(scope="module")
def drive():
    opts = DriveOptions(speed_kmh=30.0, distance_m=200.0, static_s=10.0, end_static_s=5.0, seed=3)
    return simulate_drive(opts)


def feed(live: LiveView, session) -> None:
    """Feed every frame, reference and event, as a recorder would."""
    imu = session.imu
    for i in range(0, len(imu), BATCH):
        live.add_frames(
            imu.stamp_ns[i : i + BATCH],
            imu.specific_force[i : i + BATCH],
            imu.angular_rate[i : i + BATCH],
        )
    for topic, readings in session.speed.items():
        live.add_speed(topic, readings.stamp_ns, readings.speed)
    ev = session.events
    for stamp, kind, label, text in zip(ev.stamp_ns, ev.kind, ev.label, ev.text, strict=True):
        live.add_event(int(stamp), str(kind), str(label), str(text))


def test_live_view_streams_frames_and_a_running_velocity(drive, tmp_path: Path) -> None:
    rrd = tmp_path / "live.rrd"
    live = LiveView("live test", Target.save(rrd), period_s=0.01, auto_bias_s=5.0)
    feed(live, drive.session)
    live.close()
    imu = drive.session.imu
    found = read_rrd(rrd)
    t, force = series(found[ent.RAW_ACCELERATION])
    np.testing.assert_array_equal(t, imu.stamp_ns - imu.stamp_ns[0])
    np.testing.assert_array_equal(force, imu.specific_force)
    _, rate = series(found[ent.ANGULAR_RATE])
    np.testing.assert_array_equal(rate, imu.angular_rate)
    _, kmh = series(found[ent.reference(ent.VELOCITY, topics.SPEEDOMETER)])
    np.testing.assert_allclose(kmh, drive.session.speed[topics.SPEEDOMETER].speed * KMH_PER_MPS)
    _, text = series(found[ent.EVENTS], "TextLog:text")
    assert any(line.startswith("note bias: from 5 s at rest") for line in text)
    # the running estimate starts at the end of the first 5 s at rest and follows the truth
    t, velocity = series(found[ent.VELOCITY_ESTIMATE])
    assert t[0] == pytest.approx(5e9, abs=0.05e9)
    truth_t = drive.truth["stamp_ns"].to_numpy() - imu.stamp_ns[0]
    truth = np.interp(t, truth_t, drive.truth["velocity"].to_numpy()) * KMH_PER_MPS
    assert np.max(np.abs(velocity - truth)) < VELOCITY_TOLERANCE_KMH
    assert live.bias is not None
    assert RrdReader(rrd).blueprints(), "no blueprint stored"


def test_the_recorders_call_only_queues(drive, tmp_path: Path) -> None:
    """What keeps ``add_frames`` cheap for the recording loop, whatever the machine's speed: it
    sends nothing to rerun and integrates nothing in the caller's thread; the sending thread (or
    ``flush``) does. A view whose thread never comes round (period of an hour) has sent nothing
    after every frame was added, and everything after one flush."""
    imu = drive.session.imu
    with LiveView("queue", Target.save(tmp_path / "q.rrd"), period_s=3600.0) as live:
        feed(live, drive.session)
        assert live.frames_sent == 0 and live.bias is None
        live.flush()
        assert live.frames_sent == len(imu) and live.bias is not None


def test_live_view_with_a_given_bias(drive, tmp_path: Path) -> None:
    """No automatic bias: nothing is integrated until ``set_bias``; then from 0 at that frame."""
    rrd = tmp_path / "given.rrd"
    imu = drive.session.imu
    with LiveView("given", Target.save(rrd), period_s=0.01, auto_bias_s=None) as live:
        live.add_frames(imu.stamp_ns[:300], imu.specific_force[:300], imu.angular_rate[:300])
        live.flush()
        live.set_bias(imu.specific_force[:300].mean(axis=0))
        for i in range(300, len(imu), BATCH):
            live.add_frames(
                imu.stamp_ns[i : i + BATCH],
                imu.specific_force[i : i + BATCH],
                imu.angular_rate[i : i + BATCH],
            )
    found = read_rrd(rrd)
    t, velocity = series(found[ent.VELOCITY_ESTIMATE])
    assert t[0] == imu.stamp_ns[300] - imu.stamp_ns[0] and velocity[0] == 0.0
    truth_t = drive.truth["stamp_ns"].to_numpy() - imu.stamp_ns[0]
    truth = np.interp(t, truth_t, drive.truth["velocity"].to_numpy()) * KMH_PER_MPS
    assert np.max(np.abs(velocity - truth)) < VELOCITY_TOLERANCE_KMH
