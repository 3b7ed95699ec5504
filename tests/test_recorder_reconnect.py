"""Unplugging mid-recording: the port vanishes (pty closed and its path gone, or the TCP peer gone),
comes back, and the recorder carries on in the same file with the gap marked in /events."""

from __future__ import annotations

import numpy as np
import pytest
from recorder_support import (
    ThreadedRecording,
    emulator_for,
    synthetic_session,
    wait_stable,
    wait_until,
)

from imulog.recorder.drivers import PROTOCOLS
from imulog.recorder.recording import RecordConfig
from imulog.schemas.reader import read_session


@pytest.mark.parametrize("protocol", ("imucsv", "motionnode"))
def test_disconnect_and_reconnect(tmp_path, protocol):
    session = synthetic_session(n=900)  # 15 s at 60 Hz: 1.5 s at 10x
    link = tmp_path / "ttyIMU" if PROTOCOLS[protocol].transport == "serial" else None
    emu = emulator_for(
        protocol, session, rate=10.0, link=link, disconnect_after_s=4.0, reconnect_after_s=0.6
    )
    out = tmp_path / "gap.mcap"
    try:
        with ThreadedRecording(
            RecordConfig(output=out, device=emu.address, protocol=protocol)
        ) as rec:
            wait_until(lambda: emu.disconnects == 1, 10, "the emulator to unplug")
            wait_until(emu.done.is_set, 15, "the emulator to finish after the reconnect")
            wait_until(lambda: len(rec.recorder.sink.gaps) == 1, 5, "the gap to be recorded")
            wait_stable(lambda: rec.recorder.sink.frames, 5, "the last frames")
            rec.stop()
    finally:
        emu.stop()
    assert rec.error is None, rec.error
    got = read_session(out)
    assert got.loss is None
    ev = got.events
    gaps = np.flatnonzero(ev.kind == "gap")
    assert len(gaps) == 1
    i = gaps[0]
    assert ev.label[i] == "disconnect"
    assert emu.address in ev.text[i] and "gap=" in ev.text[i]
    gap_s = float(ev.text[i].split("gap=")[1].split()[0])
    # the gap is from the port's loss (the event's stamp) to its data again (its log time), and
    # at least the 0.6 s the emulator stays unplugged (real time: a loaded machine only adds)
    assert gap_s == pytest.approx((ev.log_ns[i] - ev.stamp_ns[i]) / 1e9, abs=5e-4)
    assert gap_s >= 0.6
    # What was recorded is what was sent, in order; frames due while unplugged never came.
    sent = np.array(emu.sent)
    assert sent[-1] == len(session.imu) - 1 and len(sent) < len(session.imu)
    sf = session.imu.specific_force
    tol = 1e-5 * 20
    j = 0
    recorded = []
    for row in got.imu.specific_force:
        while j < len(sf) and np.max(np.abs(sf[j] - row)) > tol:
            j += 1
        assert j < len(sf), "a recorded frame that was never sent"
        recorded.append(j)
        j += 1
    recorded = np.array(recorded)
    assert set(recorded) <= set(sent)
    # Everything sent after the reconnection was recorded.
    first_after_gap = sent[np.flatnonzero(np.diff(sent) > 1)[0] + 1]
    assert set(sent[sent >= first_after_gap]) <= set(recorded)
    # The gap event sits between the last frame before and the first after.
    before = got.imu.stamp_ns[recorded < first_after_gap]
    after_gap = got.imu.stamp_ns[recorded >= first_after_gap]
    assert before[-1] <= ev.stamp_ns[i] <= after_gap[0]
    log_before = got.imu.log_ns[recorded < first_after_gap]
    log_after = got.imu.log_ns[recorded >= first_after_gap]
    assert log_before[-1] <= ev.stamp_ns[i] and ev.log_ns[i] <= log_after[0]
