"""``imulog noise`` end to end (issue 15): the command's outputs and errors, the Allan plot read
back from its ``.rrd`` with rerun's own reader, the noise model on its way through ``imulog
process`` to each drive, and the two shared real recordings' static records."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from conftest import REPO, SHARED
from rerun.chunk import RrdReader

from imulog.cli.main import cli
from imulog.pipeline import columns as cols
from imulog.pipeline import noise as nz
from imulog.pipeline import noise_session as ns
from imulog.pipeline import parquet_io as pio
from imulog.pipeline import runner
from imulog.pipeline.noise_model import NoiseModel
from imulog.recorder.simulation import (
    CalibrationOptions,
    DriveOptions,
    simulate_calibration,
    simulate_drive,
)
from imulog.recorder.simulation.static_session import StaticOptions, simulate_static, with_sensor
from imulog.schemas.writer import write_session
from imulog.viewers import allan as va

#: A 20-minute static session at 100 Hz: white noise of the simulator's default densities.
ACC_N, GYRO_N = 2.6e-3, 3.873e-4


@pytest.fixture(scope="module")
def static_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    opts = with_sensor(
        StaticOptions(static_s=1200.0, seed=4), noise_density=ACC_N, gyro_noise_density=GYRO_N
    )
    path = tmp_path_factory.mktemp("noise") / "bench.mcap"
    write_session(path, simulate_static(opts).session)
    return path


def _run(*args: str) -> object:
    return CliRunner().invoke(cli, list(args))


def test_noise_writes_the_table_the_json_and_the_allan_table(static_file, tmp_path) -> None:
    out, model = tmp_path / "out", tmp_path / "model.json"
    result = _run("noise", str(static_file), "--out-dir", str(out), "-o", str(model))
    assert result.exit_code == 0, result.output
    text = result.output
    assert "whole session" in text and "120000 samples at 100 Hz" in text
    for unit in ("m/s/sqrt(h)", "deg/sqrt(h)", "deg/h", "ug", "rad/s/sqrt(s)"):
        assert unit in text
    assert "accelerometer_noise_density" in text and "gyroscope_random_walk" in text
    table = pq.read_table(out / "bench" / "allan.parquet")
    assert table.column_names == cols.ALLAN.names
    for column in cols.ALLAN.columns:  # documented units and descriptions in the file
        assert table.schema.field(column.name).metadata[b"unit"].decode() == column.unit
    assert sorted(set(table[cols.AXIS].to_pylist())) == sorted(nz.AXES)
    meta = pio.read_metadata(out / "bench" / "allan.parquet")
    assert len(meta[pio.KEY_INPUT_SHA256]) == 64 and meta[pio.KEY_PARAMETERS]
    doc = json.loads(model.read_text())
    assert doc == json.loads((out / "bench" / "noise.json").read_text())
    # Kalibr's keys at the top, in SI; the simulated densities within 5 % (the -1/2 fit of a
    # 20-minute record has 10^3-10^5 degrees of freedom: well under 1 %)
    assert doc["accelerometer_noise_density"] == pytest.approx(ACC_N, rel=0.05)
    assert doc["gyroscope_noise_density"] == pytest.approx(GYRO_N, rel=0.05)
    assert doc["update_rate"] == pytest.approx(100.0) and doc["rostopic"] == "/imu/data_raw"
    assert NoiseModel.load(model).accelerometer_noise_density == doc["accelerometer_noise_density"]
    # shown again from the allan.parquet, without the session
    again = _run("noise", str(out / "bench" / "allan.parquet"))
    assert again.exit_code == 0, again.output
    assert again.output.splitlines()[:10] == text.splitlines()[:10]


def test_the_longest_static_interval_of_a_drive_is_named(tmp_path) -> None:
    sim = simulate_drive(
        DriveOptions(
            speed_kmh=30.0, distance_m=200.0, static_s=40.0, end_static_s=15.0, rate_hz=100.0
        )
    )
    path = tmp_path / "drive.mcap"
    write_session(path, sim.session)
    result = _run("noise", str(path), "--out-dir", str(tmp_path / "out"))
    assert result.exit_code == 0, result.output
    first = result.output.splitlines()[0]
    assert "longest static interval, 0.0-" in first  # the initial 40 s rest
    doc = json.loads((tmp_path / "out" / "drive" / "noise.json").read_text())
    assert 35.0 < doc["record"]["duration_s"] <= 40.0
    assert "rate random walk not seen" in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.mcap"], "does not exist"),
        (["{s}", "-o", "{t}/model.txt"], "must end in .json"),
        (["{s}", "--start", "10", "--end", "5"], "--end (5) must be after --start (10)"),
        (["{s}", "--start", "5000"], "holds 0 IMU sample(s)"),
        (["{s}", "--all-intervals", "--start", "1"], "exclude each other"),
        (["{s}", "--save", "{t}/plot.png"], "plot.png: a recording is saved as .rrd"),
    ],
)
def test_errors_are_one_line(static_file, tmp_path, args: list[str], message: str) -> None:
    argv = [a.format(s=static_file, t=tmp_path) for a in args]
    result = _run("noise", *argv, "--out-dir", str(tmp_path / "out"))
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("imulog: error:"), result.output
    assert message in lines[0]
    assert "Traceback" not in result.output


def test_an_existing_model_file_is_kept_without_force(static_file, tmp_path) -> None:
    model = tmp_path / "model.json"
    model.write_text("{}")
    result = _run("noise", str(static_file), "--out-dir", str(tmp_path / "out"), "-o", str(model))
    assert result.exit_code == 2 and "exists; give --force" in result.output
    assert model.read_text() == "{}"


def _read_rrd(path: Path) -> dict[str, list[pa.RecordBatch]]:
    found: dict[str, list[pa.RecordBatch]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        found[chunk.entity_path].append(chunk.to_record_batch())
    return found


def test_allan_plot_read_back_from_the_rrd(static_file, tmp_path) -> None:
    """``--save``: every axis's deviation, interval and fitted white-noise line are in the file,
    as log10 values on the log10-tau timeline, equal to what allan.parquet holds."""
    rrd = tmp_path / "allan.rrd"
    result = _run("noise", str(static_file), "--out-dir", str(tmp_path / "out"), "--save", str(rrd))
    assert result.exit_code == 0, result.output
    found = _read_rrd(rrd)
    table = pq.read_table(tmp_path / "out" / "bench" / "allan.parquet")
    axis = np.array(table[cols.AXIS].to_pylist())
    for sensor, (names, _unit, _title) in va.SENSORS.items():
        for name, part in zip(names, "xyz", strict=True):
            sel = axis == name
            tau = table[cols.TAU].to_numpy()[sel]
            for column in va.SERIES:
                batches = found[va.entity(sensor, part, column)]
                assert batches, (sensor, part, column)
                index = np.concatenate([b.column(va.TAU_TIMELINE).to_numpy() for b in batches])
                values = np.array(
                    [v[0] for b in batches for v in b.column("Scalars:scalars").to_pylist()]
                )
                np.testing.assert_array_equal(index, np.rint(1000 * np.log10(tau)))
                np.testing.assert_allclose(
                    values, np.log10(table[column].to_numpy()[sel]), rtol=1e-12
                )
            white = found[va.entity(sensor, part, "white")]
            assert white, (sensor, part)
    assert found[va.TERMS_DOC]


def test_process_gives_each_drive_its_calibration_noise_model(tmp_path, monkeypatch) -> None:
    """A calibration session's holds give the noise model; it reaches ``process_drive`` as
    ``noise`` and the drive's provenance, and ``--noise`` replaces it (the drive is redone)."""
    folder = tmp_path / "sessions"
    cal = simulate_calibration(CalibrationOptions(repetitions=1, hold_s=30.0, rate_hz=100.0))
    drive = simulate_drive(
        DriveOptions(
            speed_kmh=30.0, distance_m=150.0, static_s=10.0, end_static_s=5.0, rate_hz=100.0
        )
    )
    folder.mkdir()
    write_session(folder / "cal.mcap", cal.session)
    write_session(folder / "drive.mcap", drive.session)
    seen: list[NoiseModel | None] = []
    real = runner.process_drive

    def spy(*args: object, noise: NoiseModel | None = None, **kwargs: object) -> object:
        seen.append(noise)
        return real(*args, noise=noise, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(runner, "process_drive", spy)
    out = tmp_path / "out"
    report = runner.process_folder(folder, out)
    assert not report.failed
    assert (out / "cal" / "allan.parquet").is_file() and (out / "cal" / "noise.json").is_file()
    model = seen[-1]
    assert model is not None and model.source.endswith("cal.mcap (calibration holds)")
    # six 30 s holds pooled: the simulator's default white noise within 5 %
    assert model.accelerometer_noise_density == pytest.approx(0.02 / math.sqrt(60), rel=0.05)
    assert model.gyroscope_noise_density == pytest.approx(0.003 / math.sqrt(60), rel=0.05)
    params = json.loads(pio.read_metadata(out / "drive" / "comparison.parquet")[pio.KEY_PARAMETERS])
    assert params["noise"]["gyroscope_noise_density"] == model.gyroscope_noise_density
    # unchanged: nothing redone; another noise model: the drive is redone with it
    assert runner.process_folder(folder, out).results[-1].status == "skipped"
    given = tmp_path / "given.json"
    given.write_text(NoiseModel(gyroscope_noise_density=1e-3, source="datasheet").to_json())
    redone = runner.process_folder(folder, out, noise=given)
    assert [r.status for r in redone.drives] == ["done"]
    assert seen[-1].gyroscope_noise_density == 1e-3
    assert not (out / ".imulog-last-run.json").exists()  # the record does not know --noise
    params = json.loads(pio.read_metadata(out / "drive" / "comparison.parquet")[pio.KEY_PARAMETERS])
    assert params["noise"]["gyroscope_noise_density"] == 1e-3


# ---- the shared real recordings ------------------------------------------------------------------
IMU_TK = SHARED / "realdata" / "imu_tk_xsens_multiposition"
VEHSENSE = SHARED / "realdata" / "vehsense_phone_obd_2018-08-04"


@pytest.mark.skipif(not IMU_TK.is_dir(), reason=f"{IMU_TK} not found")
def test_imu_tk_initial_rest() -> None:
    """The IMU-TK Xsens recording's first ~51 s at rest. Its README gives the raw noise there:
    accelerometer std about 3.3 counts, gyro about 27 counts per sample. For white noise the
    -1/2 line at the sample interval is that std, so N / sqrt(dt) in counts must match it: within
    10 % (the README rounds to two figures, and the curve's slopes are -0.4 to -0.6, not
    exactly -1/2). Fifty seconds show nothing beyond white noise: no random walk, and the notes
    say the record is too short."""
    from imulog.recorder.offline.csv_session import import_csv

    session = import_csv(REPO / "mappings" / "imu_tk_xsens_multiposition.toml", IMU_TK)
    run = ns.characterise_session(session, "imu_tk")
    assert run.record["kind"] == ns.LONGEST
    assert run.record["start_s"] == pytest.approx(0.0, abs=0.1)
    assert 45.0 < run.record["duration_s"] < 52.0
    acc_count, gyro_count = 0.00025 * 9.80665, 0.000159795  # the mapping's nominal scales
    dt = 1.0 / run.record["rate_hz"]
    for name in nz.AXES:
        white = run.result.terms[name].white.value
        counts = white / math.sqrt(dt) / (acc_count if name in nz.ACCEL_AXES else gyro_count)
        assert counts == pytest.approx(3.3 if name in nz.ACCEL_AXES else 27.0, rel=0.10), name
        assert math.isnan(run.result.terms[name].random_walk.value)
    assert any("rate random walk not seen" in n and "record 50" in n for n in run.notes)


@pytest.mark.skipif(not VEHSENSE.is_dir(), reason=f"{VEHSENSE} not found")
def test_vehsense_longest_stop() -> None:
    """The VehSense trip: the detector's longest static interval lies in the README's longest
    stop (315.8-378.1 s, engine running); a minute or less of a phone in an idling car shows no
    random walk, and the notes say so."""
    from imulog.recorder.offline.csv_session import import_csv

    session = import_csv(REPO / "mappings" / "vehsense_phone_obd_2018-08-04.toml", VEHSENSE)
    run = ns.characterise_session(session, "vehsense")
    assert run.record["kind"] == ns.LONGEST
    assert run.record["start_s"] >= 315.0 and run.record["end_s"] <= 378.5
    assert run.record["duration_s"] > 30.0
    given = ns.characterise_session(session, "vehsense", start_s=315.8, end_s=378.1)
    assert given.record["kind"] == ns.GIVEN and given.record["duration_s"] == pytest.approx(
        62.3, abs=0.1
    )
    for r in (run, given):
        assert all(math.isnan(r.result.terms[a].random_walk.value) for a in nz.AXES)
        assert all(math.isfinite(r.result.terms[a].white.value) for a in nz.AXES)
        assert any("rate random walk not seen" in n for n in r.notes)


def test_a_non_finite_sample_is_one_line_naming_the_file(tmp_path) -> None:
    sim = simulate_static(StaticOptions(static_s=60.0, seed=1))
    sim.session.imu.angular_rate[100, 1] = np.nan
    path = tmp_path / "nan.mcap"
    write_session(path, sim.session)
    result = _run("noise", str(path), "--start", "0", "--out-dir", str(tmp_path / "out"))
    assert result.exit_code == 2, result.output
    assert result.output.strip().startswith(f"imulog: error: {path}:")
    assert "not finite" in result.output and len(result.output.strip().splitlines()) == 1
