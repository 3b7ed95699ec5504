"""Guided calibration end to end: a simulated six-position session streamed through a pty, the
guide finding each hold by itself and marking it in /events of a ``calibration`` session."""

from __future__ import annotations

import numpy as np
from recorder_support import ThreadedRecording, wait_until

from imulog.recorder.recording import CalibrationOptions, RecordConfig
from imulog.recorder.simulation import simulate
from imulog.recorder.simulation.emulator import build_emulator
from imulog.schemas.reader import read_session


def test_guided_calibration_marks_every_position(tmp_path):
    sim = simulate("calibration", repetitions=1, hold_s=6.0, rotation_s=2.0)[0].session
    emu = build_emulator("imucsv", sim, rate=20.0)
    emu.start_serving()
    out = tmp_path / "cal.mcap"
    try:
        config = RecordConfig(
            output=out,
            device=emu.address,
            protocol="imucsv",
            device_clock=True,
            calibration=CalibrationOptions(repetitions=1, hold_s=3.0),
        )
        with ThreadedRecording(config) as rec:
            wait_until(lambda: not rec.thread.is_alive(), 15, "the guide to finish by itself")
    finally:
        emu.stop()
    assert rec.error is None, rec.error
    assert rec.result.stop_reason == "calibration complete"
    got = read_session(out)
    assert got.metadata.kind == "calibration"
    ev = got.events
    pos = ev.kind == "position"
    labels = list(ev.label[pos])
    assert labels == [
        "x_up",
        "moving",
        "x_down",
        "moving",
        "y_up",
        "moving",
        "y_down",
        "moving",
        "z_up",
        "moving",
        "z_down",
        "moving",
    ]
    assert all(t == "rep=1" for t in ev.text[pos])
    # Each marked hold lies inside the simulator's own hold of that position (session time: the
    # recording keeps every frame, so frame k of the file is frame k of the simulation).
    sim_ev = sim.events
    starts = {
        lab: int(s)
        for lab, s, k in zip(sim_ev.label, sim_ev.stamp_ns, sim_ev.kind, strict=True)
        if k == "position" and lab != "moving"
    }
    ends = {
        lab: int(t.split("end=")[1])
        for lab, t in zip(sim_ev.label, sim_ev.text, strict=True)
        if "end=" in t
    }
    assert len(got.imu) <= len(sim.imu)  # it stops once the last hold is done
    np.testing.assert_allclose(
        got.imu.specific_force, sim.imu.specific_force[: len(got.imu)], rtol=1e-6
    )
    # --clock device: the stamps keep the device's 60 Hz spacing although it ran at 20x.
    np.testing.assert_allclose(np.diff(got.imu.stamp_ns), 1e9 / 60, atol=2000)
    stamps = ev.stamp_ns[pos]
    for k in range(0, 12, 2):
        label = labels[k]
        i0 = np.searchsorted(got.imu.stamp_ns, stamps[k])
        i1 = np.searchsorted(got.imu.stamp_ns, stamps[k + 1])
        t0, t1 = (
            sim.imu.stamp_ns[min(i0, len(sim.imu) - 1)],
            sim.imu.stamp_ns[min(i1, len(sim.imu) - 1)],
        )
        assert starts[label] <= t0 < t1 <= ends[label] + 20_000_000, label
        assert abs((t1 - t0) / 1e9 - 3.0) < 0.1
