"""A recorded session processes through the pipeline like the simulated one it was streamed from."""

from __future__ import annotations

import json
import subprocess

import pyarrow.parquet as pq
from recorder_support import ThreadedRecording, imulog_command, wait_stable, wait_until

from imulog.recorder.recording import RecordConfig
from imulog.recorder.simulation import simulate, write_simulation
from imulog.recorder.simulation.emulator import build_emulator


def test_recorded_drive_processes_like_the_simulated_one(tmp_path):
    sim = simulate("drive", static_s=10.0, distance_m=150.0, speed_kmh=30.0, end_static_s=5.0)[0]
    (tmp_path / "sim").mkdir()
    (tmp_path / "rec").mkdir()
    write_simulation(sim, tmp_path / "sim" / "drive.mcap")
    emu = build_emulator("imucsv", sim.session, rate=25.0)
    emu.start_serving()
    config = RecordConfig(
        output=tmp_path / "rec" / "drive.mcap",
        device=emu.address,
        protocol="imucsv",
        device_clock=True,
    )
    config.metadata.latitude_deg = sim.session.metadata.latitude_deg
    config.metadata.height_m = sim.session.metadata.height_m
    try:
        with ThreadedRecording(config) as rec:
            wait_until(emu.done.is_set, 20, "the drive to be sent")
            wait_stable(lambda: rec.recorder.sink.frames, 5, "the recorder to drain")
            rec.stop()
    finally:
        emu.stop()
    assert rec.recorder.sink.frames == len(sim.session.imu)
    runs = {}
    for name in ("sim", "rec"):
        runs[name] = subprocess.run(
            imulog_command(
                "process",
                str(tmp_path / name),
                "-o",
                str(tmp_path / f"out_{name}"),
                "-j",
                "1",
                "--method",
                "zupt",
            ),
            capture_output=True,
            text=True,
            timeout=120,
        )
    for name, run in runs.items():
        assert "Traceback" not in run.stderr, f"imulog process ({name}): {run.stderr[-400:]}"
    # Both against the simulated truth, not one against the other. With no calibration session
    # in the folder the zupt drive is corrected by its in-run bias only, so its distance is off by
    # about the uncorrected scale factor of the forward axis, plus noise and the bias's walk
    # over the short drive (0.3 %; the budget of test_no_calibration_falls_back_to_in_run_bias).
    true_distance = sim.truth["distance"].to_numpy()[-1]
    sf_x = abs(json.loads(sim.truth.schema.metadata[b"imulog.truth"])["sensor"]["scale_factor"][0])
    for name in runs:
        distance = pq.read_table(tmp_path / f"out_{name}" / "summary.parquet").column("distance")
        assert len(distance) == 1
        assert abs(distance[0].as_py() / true_distance - 1) < sf_x + 0.003, name
