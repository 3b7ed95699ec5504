"""Files we write open in Foxglove's reader and in rerun; files others write open in ours."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
from collections import Counter

import numpy as np
import pytest
from conftest import SAMPLES, T0_NS, conformance, make_session
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer

from imulog.schemas import SessionFileError, mcap_records, read_session, topics, write_session
from imulog.schemas.definitions import schema_text


def test_written_session_and_samples_pass_foxglove_conformance(tmp_path):
    path = tmp_path / "all_topics.mcap"
    write_session(path, make_session(n=1200))
    files = [path, *sorted(SAMPLES.glob("*.mcap"))]
    result = conformance(files)
    assert result.returncode == 0, result.stdout + result.stderr
    reports = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    assert len(reports) == len(files) and all(r["ok"] for r in reports)
    first = reports[0]
    assert first["profile"] == "ros2" and first["metadata"] == ["imulog.session"]
    assert first["topics"][topics.IMU] == {"type": topics.IMU_TYPE, "messages": 1200}
    assert set(first["topics"]) == set(topics.TOPIC_TYPES) - {topics.OBD_SPEED}


def test_rerun_reads_accelerometer_scalars_of_a_sample(tmp_path):
    rerun = shutil.which("rerun")
    if rerun is None:
        pytest.skip("the rerun CLI (rerun-sdk) is not on PATH")
    from rerun.chunk import RrdReader

    mcap_path, rrd_path = SAMPLES / "drive_40kmh.mcap", tmp_path / "s.rrd"
    session = read_session(mcap_path)
    subprocess.run(
        [rerun, "mcap", "convert", str(mcap_path), "-o", str(rrd_path)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    names, rows = None, []
    for chunk in RrdReader(rrd_path).stream():
        if str(chunk.entity_path) != topics.IMU:
            continue
        batch = chunk.to_record_batch()
        if "SeriesLines:names" in batch.schema.names:
            names = batch.column("SeriesLines:names")[0].as_py()
        if "Scalars:scalars" in batch.schema.names:
            stamps = batch.column("ros2_timestamp").cast("int64").to_pylist()
            values = batch.column("Scalars:scalars").to_pylist()
            rows.extend(zip(stamps, values, strict=True))
    assert names is not None
    acc = [names.index(f"accelerometer/{a}") for a in "xyz"]
    rows.sort()
    assert [s for s, _ in rows] == session.imu.stamp_ns.tolist()
    np.testing.assert_array_equal(
        [[v[i] for i in acc] for _, v in rows], session.imu.specific_force
    )


#: How a third party may lay out a file: mcap's own writer options.
LAYOUTS = {
    "default": {},
    "small chunks": {"chunk_size": 2000},
    "no message indexes": {"chunk_size": 2000, "index_types": IndexType.ALL & ~IndexType.MESSAGE},
    "no chunks": {"use_chunking": False},
    "lz4 chunks": {"chunk_size": 2000, "compression": CompressionType.LZ4},
}


def write_third_party(path, layout: str, n: int) -> None:
    """``n`` frames of every topic of the design, written by plain mcap_ros2.writer (its own
    encoder) with the mcap writer options of ``LAYOUTS[layout]``."""
    with open(path, "wb") as f:
        w = Writer(io.BytesIO())
        w._writer = McapWriter(f, **LAYOUTS[layout])  # the same writer, with these options
        w._writer.start(profile="ros2", library="test")
        schemas = {
            t: w.register_msgdef(t, schema_text(t)) for t in set(topics.TOPIC_TYPES.values())
        }
        w._writer.add_metadata("imulog.session", {"kind": "calibration", "latitude_deg": "45.0"})
        for i in range(n):
            stamp = T0_NS + i * 16_666_667
            header = {
                "stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9},
                "frame_id": "imu_link",
            }
            imu = {
                "header": header,
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                "orientation_covariance": [-1.0] + [0.0] * 8,
                "angular_velocity": {"x": 0.01, "y": -0.02, "z": 0.03 * i},
                "angular_velocity_covariance": [0.0] * 9,
                "linear_acceleration": {"x": 0.1 * i, "y": 0.2, "z": 9.8},
                "linear_acceleration_covariance": [0.0] * 9,
            }
            w.write_message(
                topics.IMU, schemas[topics.IMU_TYPE], imu, log_time=stamp + 1000, publish_time=stamp
            )  # noqa: E501
            mag = {
                "header": header,
                "magnetic_field": {"x": 2e-5, "y": 0.0, "z": -4e-5 - i * 1e-9},
                "magnetic_field_covariance": [0.0] * 9,
            }
            w.write_message(topics.MAG, schemas[topics.MAG_TYPE], mag, log_time=stamp + 1000)
            if i % 30 == 0:
                plain = {"stamp": header["stamp"], "frame_id": ""}
                w.write_message(
                    topics.OBD_SPEED,
                    schemas[topics.SPEED_TYPE],
                    {"header": plain, "speed": i / 10, "resolution": 1 / 3.6, "source": "elm327"},
                    log_time=stamp,
                )
                w.write_message(
                    topics.EVENTS,
                    schemas[topics.EVENT_TYPE],
                    {"header": plain, "kind": "position", "label": "x_up", "text": f"rep={i}"},
                    log_time=stamp,
                )
                w.write_message(
                    topics.ODOMETER,
                    schemas[topics.DISTANCE_TYPE],
                    {
                        "header": plain,
                        "distance": 1000.0 + i,
                        "resolution": 100.0,
                        "source": "elm327",
                    },
                    log_time=stamp,
                )
                w.write_message(
                    topics.RAW_BYTES,
                    schemas[topics.RAW_BYTES_TYPE],
                    {"header": plain, "port": "/dev/ttyUSB0", "data": bytes([i, 1, 2])},
                    log_time=stamp,
                )
        w.finish()


@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_file_written_by_mcap_ros2_with_the_design_topics_loads(tmp_path, layout):
    """A third party (plain mcap_ros2.writer, its own encoder) writing our topics and types."""
    path = tmp_path / "third_party.mcap"
    n = 120
    write_third_party(path, layout, n)
    with open(path, "rb") as f:
        kinds = Counter(type(r).__name__ for r in StreamReader(f, emit_chunks=True).records)
    assert (kinds["Chunk"] > 1) == (layout in ("small chunks", "no message indexes", "lz4 chunks"))
    assert (kinds["MessageIndex"] > 0) == (layout != "no message indexes" and kinds["Chunk"] > 0)
    s = read_session(path, raw_bytes=True)
    assert s.metadata.kind == "calibration" and s.metadata.latitude_deg == 45.0
    np.testing.assert_array_equal(s.imu.specific_force[:, 0], 0.1 * np.arange(n))
    np.testing.assert_array_equal(s.imu.log_ns - s.imu.stamp_ns, 1000)
    np.testing.assert_array_equal(s.mag.magnetic_field[:, 2], -4e-5 - np.arange(n) * 1e-9)
    np.testing.assert_array_equal(s.speed[topics.OBD_SPEED].speed, [0.0, 3.0, 6.0, 9.0])
    np.testing.assert_array_equal(
        s.distance[topics.ODOMETER].distance, [1000.0, 1030.0, 1060.0, 1090.0]
    )
    assert list(s.events.text) == ["rep=0", "rep=30", "rep=60", "rep=90"]
    assert s.raw_bytes.data == [bytes([i, 1, 2]) for i in (0, 30, 60, 90)]


@pytest.mark.parametrize("mode", ["unpacking-thread", "one-thread", "head-only"])
def test_lz4_chunks_without_the_lz4_package_are_one_clear_error(tmp_path, monkeypatch, mode):
    """lz4 is optional: without it, a file with lz4 chunks is one SessionFileError that names
    the file and the package (not a traceback, nor a file whose chunks all read as corrupt),
    whichever thread unpacks the chunks."""
    path = tmp_path / "lz4.mcap"
    write_third_party(path, "lz4 chunks", 120)
    monkeypatch.setitem(mcap_records.DECOMPRESSORS, "lz4", None)  # as if lz4 were not installed
    with pytest.raises(SessionFileError) as err:
        read_session(path, threads=mode == "unpacking-thread", head_only=mode == "head-only")
    assert str(err.value) == (
        f"{path}: has lz4-compressed chunks, and the lz4 package is not installed (pip install lz4)"
    )
