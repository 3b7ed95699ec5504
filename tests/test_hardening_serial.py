"""What an 8-bit checksum lets through, caught by plausibility (issue 14, item 10): frames whose
checksum is valid but whose values no device sends, streamed by the emulator through a real
pseudo-terminal, are rejected and counted; every genuine sample still arrives."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.fuzz import _through_pty
from imulog.recorder import drivers
from imulog.recorder.simulation.emulator import imu_frames
from tests.recorder_support import synthetic_session

N = 240


def _with_damage(protocol: str) -> tuple[list[tuple[int, bytes]], int]:
    """The frames of a synthetic session with, every 40 frames, one more frame that passes its
    checksum but holds what the device cannot send; returns them and how many were added."""
    frames = imu_frames(synthetic_session(n=N), protocol)
    out: list[tuple[int, bytes]] = []
    added = 0
    for i, (t, data) in enumerate(frames):
        out.append((t, data))
        if i % 40 != 20:
            continue
        if protocol == "witmotion":  # a jump to 16 g, beyond what one sample can change
            bad = drivers.encode_witmotion((156.0, -156.0, 156.0), (0.1, 0.1, 0.1), (0, 0, 0))
        elif protocol == "vectornav":  # 80 rad/s: beyond the VN-100's 2000 deg/s
            bad = drivers.encode_vectornav_ymr(
                (0, 0, 0), (0, 0, 0), (0.1, 0.2, 9.8), (80.0, 0.0, 0.0)
            )
        elif i % 80 == 20:  # $IMU: 9.65e6 m/s^2, beyond any MEMS full scale
            bad = drivers.encode_imucsv(i, (t + 1) // 1000, (9.65e6, 0.0, 0.0), (0, 0, 0))
        else:  # $IMU: a counter that jumps 50,000 ahead while t_us moves one sample
            bad = drivers.encode_imucsv(i + 50_000, (t + 1) // 1000, (0.1, 0.2, 9.8), (0, 0, 0))
        out.append((t + 1, bad))
        added += 1
    return out, added


@pytest.mark.parametrize("protocol", ["witmotion", "vectornav", "imucsv"])
def test_checksum_valid_but_implausible_frames_are_rejected_and_counted(protocol):
    frames, added = _with_damage(protocol)
    parser = drivers.make_parser(protocol)
    got = _through_pty(frames, parser)
    assert parser.stats.implausible == added
    if protocol == "witmotion":  # only the acceleration frame of the added run is implausible
        got = [s for s in got if s.specific_force is not None]
    session = synthetic_session(n=N)
    assert len(got) == N  # every genuine sample, none of the damaged ones
    sf = np.array([s.specific_force for s in got])
    np.testing.assert_allclose(sf, session.imu.specific_force, atol=0.003)
    assert np.abs(np.array([s.angular_rate for s in got])).max() < 35
    if protocol == "imucsv":
        assert parser.stats.dropped_samples == 0  # the jumping counter is no drop
        assert [s.seq for s in got] == list(range(N))
