"""Issue 13, item 2: gap reports that can be trusted. A gap is a missing sample, not host jitter;
``imulog info``, ``imulog reparse`` and the recorder's own summary count the same gaps on the
same file. The truth is what the test leaves out of the stream: frames removed before the
emulator sends them (a real pseudo-terminal, the recorder on the other end) or samples never
delivered to the stamper."""

from __future__ import annotations

import numpy as np
import pytest
from recorder_support import (
    ThreadedRecording,
    synthetic_session,
    wait_stable,
    wait_until,
)

from imulog.recorder.drivers.base import ImuSample
from imulog.recorder.offline.reparse import reparse_session
from imulog.recorder.recording import RecordConfig
from imulog.recorder.simulation.emulator import Emulator, imu_frames
from imulog.recorder.stamping import Stamper
from imulog.schemas.reader import read_session
from imulog.schemas.summary import describe, imu_gaps

T0 = 1_700_000_000_000_000_000


def host_stamped(
    rate_hz: float, n: int, drops: list[tuple[int, int]], latency_ms: float, seed: int
) -> np.ndarray:
    """The stamps the recorder's :class:`Stamper` gives a device without a clock sending ``n``
    samples at ``rate_hz`` less the ``(start, count)`` runs in ``drops``, read by a host whose
    reads return an exponential ``latency_ms`` (mean / 3) after the bytes came, one read in a
    hundred stalling for up to 5 periods more (ns)."""
    rng = np.random.default_rng(seed)
    period = 1e9 / rate_hz
    keep = np.ones(n, dtype=bool)
    for start, count in drops:
        keep[start : start + count] = False
    arrive = np.arange(n)[keep] * period
    stamper = Stamper(None)
    out: list[int] = []
    i, now = 0, 0.0
    while i < len(arrive):
        now = max(now, arrive[i]) + rng.exponential(latency_ms * 1e6 / 3)
        if rng.random() < 0.01:
            now += rng.uniform(0, 5 * period)
        j = int(np.searchsorted(arrive, now, side="right"))
        batch = [ImuSample(T0 + int(now), (0.0, 0.0, 9.8), None, None) for _ in range(i, j)]
        out.extend(stamper.stamp_batch(batch))
        i = j
    return np.array(out, dtype=np.int64)


@pytest.mark.parametrize(
    ("rate_hz", "latency_ms"), [(60.0, 2.0), (100.0, 5.0), (200.0, 5.0), (480.0, 8.0)]
)
def test_host_jitter_is_not_a_gap(rate_hz, latency_ms):
    """Two minutes of host-stamped samples, reads late by up to several periods (480 Hz: an 8x
    emulation): no gap."""
    stamps = host_stamped(rate_hz, int(rate_hz * 120), [], latency_ms, seed=2)
    assert imu_gaps(stamps) == []


@pytest.mark.parametrize(
    ("rate_hz", "latency_ms"), [(60.0, 2.0), (100.0, 5.0), (200.0, 5.0), (480.0, 8.0)]
)
def test_missing_samples_are_counted_through_the_jitter(rate_hz, latency_ms):
    """Runs of 1 to 5 missing samples, each more than 2 s from the others and the ends: one gap
    each, with exactly the samples left out."""
    n = int(rate_hz * 120)
    drops = [(int(rate_hz * s), c) for s, c in [(5, 1), (20, 3), (41, 5), (70, 2), (100, 4)]]
    stamps = host_stamped(rate_hz, n, drops, latency_ms, seed=3)
    gaps = imu_gaps(stamps)
    assert [g["missing"] for g in gaps] == [c for _, c in drops]
    at = np.array([g["at_s"] for g in gaps])
    np.testing.assert_allclose(at, [s / rate_hz for s, _ in drops], atol=0.05)


def test_device_clock_stamps_give_exact_gaps():
    """Stamps on the device's own grid (a clock, or a sequence count): each step of k + 1
    periods misses k samples, placed at the sample before it."""
    t = T0 + np.round(np.arange(6000) * 1e9 / 100.0).astype(np.int64)
    keep = np.ones(len(t), dtype=bool)
    keep[[1000, 3000, 3001, 5000, 5001, 5002]] = False
    gaps = imu_gaps(t[keep])
    assert [(round(g["at_s"], 2), g["missing"]) for g in gaps] == [
        (9.99, 1),
        (29.99, 2),
        (49.99, 3),
    ]


def _record_witmotion(tmp_path, name: str, removed: list[int]):
    """A 40 s synthetic session streamed as WitMotion (no time frames: host stamps) at 8x
    through a pty, less the frames at ``removed``, recorded until the stream ends."""
    session = synthetic_session(n=60 * 40, seed=11)
    frames = imu_frames(session, "witmotion")
    frames = [f for i, f in enumerate(frames) if i not in set(removed)]
    emu = Emulator(frames, transport="pty", rate=8.0)
    emu.start_serving()
    out = tmp_path / f"{name}.mcap"
    config = RecordConfig(output=out, device=emu.address, protocol="witmotion", fsync=False)
    try:
        with ThreadedRecording(config) as rec:
            wait_until(emu.done.is_set, 60, "the emulator to send every frame")
            wait_stable(
                lambda: rec.recorder.sink.frames, 10, "the recorder to write the last frames"
            )
            rec.stop()
    finally:
        emu.stop()
    assert rec.error is None, rec.error
    return out, rec.result


@pytest.mark.parametrize(
    "removed",
    [[], [600, 1300, 1301, 1302, 1900, 1901]],
    ids=["clean", "six-frames-missing"],
)
def test_recorder_info_and_reparse_count_the_same_gaps(tmp_path, removed):
    """An 8x WitMotion recording (host stamps 2 ms apart, jitter of several periods): the
    recorder's summary, ``imulog info`` and ``imulog reparse`` of the file all count the frames
    the emulator left out, in the same gaps; none in a clean stream."""
    out, result = _record_witmotion(tmp_path, "wit", removed)
    expected = (3, 6) if removed else (0, 0)
    session = read_session(out, raw_bytes=True)
    assert len(session.imu) == 60 * 40 - len(removed)
    assert result.snapshot.imu_gaps == expected
    gaps_text = f"imu gaps {expected[0]} ({expected[1]} frames missing)"
    assert gaps_text in result.summary()
    info = describe(session)["imu_gaps"]
    assert (len(info), sum(g["missing"] for g in info)) == expected
    if removed:
        assert [g["missing"] for g in info] == [1, 3, 2]
    _, reparsed = reparse_session(session, "witmotion")
    assert reparsed.imu_gaps == expected
    assert reparsed.input_gaps == expected
    assert gaps_text in reparsed.describe()
