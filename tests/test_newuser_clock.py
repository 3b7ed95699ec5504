"""Issue 13, item 6: ``--clock device``. A stream without device time warns once and says the
host clock is used; with a device clock (an 8x emulation runs it 8 times faster than the host),
events typed while recording are stamped on the samples' clock. Real pseudo-terminals for the
device and for the keyboard."""

from __future__ import annotations

import io
import os

import numpy as np
from recorder_support import (
    ThreadedRecording,
    emulator_for,
    synthetic_session,
    wait_until,
)

from imulog.recorder.recording import RecordConfig, Recorder
from imulog.recorder.status import Console
from imulog.schemas.reader import read_session


class _Lines(io.StringIO):
    def lines(self) -> list[str]:
        return self.getvalue().splitlines()


def _record(config: RecordConfig, console: Console, until) -> Recorder:
    rec = ThreadedRecording(config)
    rec.recorder.console = console
    with rec:
        until(rec.recorder)
        rec.stop()
    assert rec.error is None, rec.error
    return rec.recorder


def test_device_clock_without_device_time_warns_once_naming_the_host_clock(tmp_path):
    """WitMotion without 0x50 time frames, --clock device: one warning, at the start, that the
    host clock is used; the file's stamps follow the host (the 4x stream spans a quarter of its
    session time)."""
    session = synthetic_session(n=60 * 8, seed=4)
    emu = emulator_for("witmotion", session, rate=4.0)
    stream = _Lines()
    config = RecordConfig(
        output=tmp_path / "w.mcap",
        device=emu.address,
        protocol="witmotion",
        device_clock=True,
        fsync=False,
    )
    try:
        recorder = _record(
            config,
            Console(stream=stream),
            lambda r: wait_until(emu.done.is_set, 30, "the whole stream"),
        )
    finally:
        emu.stop()
    said = [line for line in stream.lines() if "--clock device" in line]
    assert len(said) == 1, stream.getvalue()
    assert said[0].startswith("! --clock device: witmotion") and "host clock" in said[0]
    assert recorder.sink.clock_used == "host"
    got = read_session(tmp_path / "w.mcap")
    assert got.duration_s < 0.5 * session.duration_s  # host time: 8 s of session in about 2 s


def test_events_typed_with_the_device_clock_are_on_the_samples_clock(tmp_path):
    """imucsv (t_us) at 8x with --clock device: the stamps keep the device's spacing, 8 times the
    host's. A phase key typed while recording is stamped between the samples that came before
    and after it, not at the host time (which falls seconds before them)."""
    session = synthetic_session(n=60 * 120, seed=6)  # 120 s of session: 15 s at 8x
    emu = emulator_for("imucsv", session, rate=8.0)
    master, slave = os.openpty()
    config = RecordConfig(
        output=tmp_path / "d.mcap",
        device=emu.address,
        protocol="imucsv",
        device_clock=True,
        keyboard_fd=slave,
        fsync=False,
    )
    marks: list[tuple[int, int]] = []  # frames written before and after each key
    stream = _Lines()

    def type_keys(recorder: Recorder) -> None:
        wait_until(lambda: recorder.sink.frames > 60 * 16, 30, "two seconds of recording")
        for key, said in ((b"s", "phase static"), (b"c", "phase cruise")):
            before = recorder.sink.frames
            os.write(master, key)
            wait_until(lambda t=said: t in stream.getvalue(), 10, f"the recorder to take {said}")
            wait_until(lambda n=before: recorder.sink.frames >= n + 120, 10, "frames after the key")
            marks.append((before, recorder.sink.frames))

    try:
        _record(config, Console(stream=stream), type_keys)
    finally:
        emu.stop()
        os.close(master)
        os.close(slave)
    got = read_session(tmp_path / "d.mcap")
    steps = np.diff(got.imu.stamp_ns)
    # the device's 60 Hz spacing (t_us, whole microseconds), not the host's (8 times less)
    assert 16_666_000 <= np.median(steps) <= 16_667_000
    assert list(got.events.label) == ["static", "cruise"]
    for stamp, (before, after) in zip(got.events.stamp_ns.tolist(), marks, strict=True):
        assert got.imu.stamp_ns[before - 1] <= stamp <= got.imu.stamp_ns[after - 1] + steps.max()
    assert any("--clock device: stamps are the device's time" in line for line in stream.lines())
