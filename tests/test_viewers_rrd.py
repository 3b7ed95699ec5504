"""The rerun recordings of a drive and of a results folder, saved as .rrd and read back with
rerun's own reader (``rerun.chunk.RrdReader``): every entity is there, the velocity, distance and
references equal what the pipeline wrote, and the blueprint is stored in the file."""

from __future__ import annotations

import json
import socket
import urllib.request
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from rerun.chunk import RrdReader

from imulog.cli.main import cli
from imulog.pipeline import columns as cols
from imulog.pipeline import parquet_io as pio
from imulog.pipeline.runner import process_folder
from imulog.recorder.simulation import DriveOptions, simulate_drive
from imulog.schemas import topics
from imulog.schemas.reader import read_session
from imulog.schemas.session import SpeedReadings
from imulog.schemas.units import KMH_PER_MPS
from imulog.schemas.writer import write_session
from imulog.viewers import entities as ent
from imulog.viewers.spawn import Target
from imulog.viewers.view import view

#: Two short drives, the first below a sub-folder (so its id has a "/").
DRIVES = {"city/drive_30": (30.0, 200.0, 0), "drive_50": (50.0, 300.0, 1)}


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Simulated drives with every speed reference (speedometer from the simulator; OBD and GPS
    sampled from the truth), processed by the pipeline into ``OUT``."""
    root = tmp_path_factory.mktemp("viewers")
    for drive_id, (kmh, metres, seed) in DRIVES.items():
        opts = DriveOptions(
            speed_kmh=kmh,
            distance_m=metres,
            static_s=10.0,
            end_static_s=5.0,
            seed=seed,
            started_at=f"2010-05-11T1{seed}:00:00Z",
        )
        sim = simulate_drive(opts, name=Path(drive_id).name)
        stamp = sim.truth["stamp_ns"].to_numpy()[::60]
        v = sim.truth["velocity"].to_numpy()[::60]
        sim.session.speed[topics.GPS_SPEED] = SpeedReadings(stamp, v, 0.1, "nmea")
        sim.session.speed[topics.OBD_SPEED] = SpeedReadings(
            stamp[::2], np.round(v[::2] * 3.6) / 3.6, 1 / 3.6, "obd"
        )
        path = root / "sessions" / f"{drive_id}.mcap"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_session(path, sim.session)
    report = process_folder(root / "sessions", root / "out")
    assert not report.failed, report.failed
    return root / "out"


def read_rrd(path: Path) -> dict[str, list[pa.RecordBatch]]:
    """Entity path -> the record batches of its chunks, from the file's recording store."""
    found: dict[str, list[pa.RecordBatch]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        found[chunk.entity_path].append(chunk.to_record_batch())
    return found


def series(
    batches: list[pa.RecordBatch], component: str = "Scalars:scalars", timeline: str = ent.TIME
) -> tuple[np.ndarray, np.ndarray]:
    """(time as int64 ns, values (n,) or (n, k)) of an entity, ordered by time."""
    times = np.concatenate([b.column(timeline).cast(pa.int64()).to_numpy() for b in batches])
    rows = [row for b in batches for row in b.column(component).to_pylist()]
    values = np.array(rows, dtype=object if component.startswith("Text") else np.float64)
    order = np.argsort(times, kind="stable")
    values = values[order]
    if values.ndim == 2 and values.shape[1] == 1:
        values = values[:, 0]
    return times[order], values


def blueprint_names(path: Path) -> tuple[set[str], set[str]]:
    """(view names, entity paths with a visualizer override) of the blueprint stored in ``path``."""
    reader = RrdReader(path)
    stores = reader.blueprints()
    assert stores, f"{path}: no blueprint stored"
    names, overridden = set(), set()
    for chunk in reader.stream(store=stores[0]):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            names |= {
                n
                for row in batch.column("ViewBlueprint:display_name").to_pylist()
                for n in row or []
            }
        if "/ViewContents/overrides/" in chunk.entity_path:
            overridden.add("/" + chunk.entity_path.split("/overrides/")[1].split("/visualizers")[0])
    return names, overridden


@pytest.fixture(scope="module")
def drive_rrd(results: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    rrd = tmp_path_factory.mktemp("rrd") / "drive.rrd"
    view(results / "drive_50", Target.save(rrd))
    return rrd


def test_drive_recording_has_every_entity(drive_rrd: Path) -> None:
    found = read_rrd(drive_rrd)
    expected = {
        ent.RAW_ACCELERATION,
        ent.FORWARD_CORRECTED,
        ent.VELOCITY_ESTIMATE,
        ent.DISTANCE_ESTIMATE,
        ent.EVENTS,
        ent.CALIBRATION,
        ent.SUMMARY,
        ent.reference(ent.DISTANCE, topics.ODOMETER),
        *(ent.reference(ent.VELOCITY, t) for t in topics.SPEED_TOPICS),
        *(
            ent.event_marks(plot, m)
            for plot in ent.MARKED_PLOTS
            for m in ("static", "accelerate", "cruise", "brake")
        ),
    }
    assert expected <= set(found), expected - set(found)


def test_drive_velocity_and_distance_equal_the_parquet_outputs(
    results: Path, drive_rrd: Path
) -> None:
    found = read_rrd(drive_rrd)
    integrated = pq.read_table(results / "drive_50" / cols.INTEGRATED.file_name)
    stamp = integrated[cols.STAMP_NS].to_numpy()
    t, velocity = series(found[ent.VELOCITY_ESTIMATE])
    np.testing.assert_array_equal(t, stamp - stamp[0])
    np.testing.assert_array_equal(velocity, integrated[cols.VELOCITY].to_numpy() * KMH_PER_MPS)
    t, distance = series(found[ent.DISTANCE_ESTIMATE])
    np.testing.assert_array_equal(t, stamp - stamp[0])
    np.testing.assert_array_equal(distance, integrated[cols.DISTANCE].to_numpy())
    sensor, _ = series(found[ent.DISTANCE_ESTIMATE], timeline=ent.SENSOR_TIME)
    np.testing.assert_array_equal(sensor, stamp)
    corrected = pq.read_table(results / "drive_50" / cols.CORRECTED.file_name)
    _, forward = series(found[ent.FORWARD_CORRECTED])
    np.testing.assert_array_equal(forward, corrected[cols.ACC[0]].to_numpy())


def test_drive_references_equal_the_comparison(results: Path, drive_rrd: Path) -> None:
    found = read_rrd(drive_rrd)
    comparison = pq.read_table(results / "drive_50" / cols.COMPARISON.file_name).to_pylist()
    start = pq.read_table(results / "drive_50" / cols.INTEGRATED.file_name)[cols.STAMP_NS][
        0
    ].as_py()
    for topic in topics.SPEED_TOPICS:
        rows = [r for r in comparison if r[cols.TOPIC] == topic]
        assert rows, f"the pipeline compared no {topic}"
        t, kmh = series(found[ent.reference(ent.VELOCITY, topic)])
        np.testing.assert_array_equal(t, [r[cols.STAMP_NS] - start for r in rows])
        np.testing.assert_allclose(kmh, [r[cols.REFERENCE] * KMH_PER_MPS for r in rows], rtol=1e-12)
    odometer = [r for r in comparison if r[cols.TOPIC] == topics.ODOMETER]
    _, metres = series(found[ent.reference(ent.DISTANCE, topics.ODOMETER)])
    # the readings keep their spacing, and the first one sits on the estimated distance
    np.testing.assert_allclose(np.diff(metres), np.diff([r[cols.REFERENCE] for r in odometer]))
    t_est, distance = series(found[ent.DISTANCE_ESTIMATE])
    first = odometer[0][cols.STAMP_NS] - start
    assert metres[0] == pytest.approx(np.interp(first, t_est, distance), abs=1e-9)


def test_drive_raw_acceleration_and_events_come_from_the_session(
    results: Path, drive_rrd: Path
) -> None:
    found = read_rrd(drive_rrd)
    meta = pq.read_schema(results / "drive_50" / cols.COMPARISON.file_name).metadata
    session = read_session(json.loads(meta[pio.KEY_SUMMARY.encode()])[cols.SOURCE_FILE])
    _, raw = series(found[ent.RAW_ACCELERATION])
    np.testing.assert_array_equal(raw, session.imu.specific_force)
    t, text = series(found[ent.EVENTS], "TextLog:text")
    assert len(text) == len(session.events)
    np.testing.assert_array_equal(t, session.events.stamp_ns - session.imu.stamp_ns[0])
    assert list(text) == [f"phase {label}" for label in session.events.label]


def test_drive_text_panels(drive_rrd: Path) -> None:
    found = read_rrd(drive_rrd)
    summary = found[ent.SUMMARY][0].column("TextDocument:text").to_pylist()[0][0]
    calibration = found[ent.CALIBRATION][0].column("TextDocument:text").to_pylist()[0][0]
    assert "| distance, estimate |" in summary and "velocity RMSE vs GPS speed" in summary
    assert calibration.count("\n| x |") == 1 and "| z |" in calibration
    assert found[ent.SUMMARY][0].column("TextDocument:media_type").to_pylist()[0] == [
        "text/markdown"
    ]


def test_drive_blueprint_is_stored(drive_rrd: Path) -> None:
    names, overridden = blueprint_names(drive_rrd)
    assert {
        "Velocity (km/h)",
        "Distance (m)",
        "Forward acceleration, corrected (m/s²)",
        "Summary",
        "Calibration applied",
        "Events",
    } <= names
    assert {
        ent.VELOCITY_ESTIMATE,
        ent.DISTANCE_ESTIMATE,
        *(ent.reference(ent.VELOCITY, t) for t in topics.SPEED_TOPICS),
        ent.reference(ent.DISTANCE, topics.ODOMETER),
    } <= overridden


def test_folder_recording(results: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "folder.rrd"
    result = CliRunner().invoke(cli, ["view", str(results), "--save", str(rrd)])
    assert result.exit_code == 0, result.output
    assert f"wrote {rrd}" in result.output
    found = read_rrd(rrd)
    summary = found[ent.SUMMARY][0].column("TextDocument:text").to_pylist()[0][0]
    for drive_id in DRIVES:
        integrated = pq.read_table(results / drive_id / cols.INTEGRATED.file_name)
        stamp = integrated[cols.STAMP_NS].to_numpy()
        t, kmh = series(found[ent.drive(ent.VELOCITY, drive_id)])
        np.testing.assert_array_equal(t, stamp - stamp[0])
        np.testing.assert_array_equal(kmh, integrated[cols.VELOCITY].to_numpy() * KMH_PER_MPS)
        _, metres = series(found[ent.drive(ent.DISTANCE, drive_id)])
        np.testing.assert_array_equal(metres, integrated[cols.DISTANCE].to_numpy())
        assert f"| {drive_id} |" in summary
    names, overridden = blueprint_names(rrd)
    assert {"Velocity (km/h)", "Distance (m)", "Summary"} <= names
    assert {ent.drive(ent.VELOCITY, d) for d in DRIVES} <= overridden


def test_raw_session_is_processed_like_the_batch(results: Path, tmp_path: Path) -> None:
    """A raw .mcap is processed in memory with the default method: the same velocity as
    ``process`` wrote for it (no calibration session in the folder, so in-run bias both times)."""
    source = results.parent / "sessions" / "drive_50.mcap"
    rrd = tmp_path / "raw.rrd"
    result = CliRunner().invoke(cli, ["view", str(source), "--save", str(rrd)])
    assert result.exit_code == 0, result.output
    found = read_rrd(rrd)
    integrated = pq.read_table(results / "drive_50" / cols.INTEGRATED.file_name)
    _, kmh = series(found[ent.VELOCITY_ESTIMATE])
    np.testing.assert_array_equal(kmh, integrated[cols.VELOCITY].to_numpy() * KMH_PER_MPS)
    assert ent.RAW_ACCELERATION in found and ent.EVENTS in found


def test_nested_drive_folder_and_missing_session(results: Path, tmp_path: Path) -> None:
    """A drive id with a "/" finds its summary; without its session the view still opens and
    says what it cannot show."""
    rrd = tmp_path / "nested.rrd"
    view(results / "city" / "drive_30", Target.save(rrd))
    found = read_rrd(rrd)
    assert ent.RAW_ACCELERATION in found
    summary = found[ent.SUMMARY][0].column("TextDocument:text").to_pylist()[0][0]
    assert "| drive | city/drive_30 |" in summary
    moved = tmp_path / "moved"
    moved.mkdir()
    gone = "/nonexistent/drive_50.mcap"
    for spec in cols.DRIVE_TABLES:
        table = pq.read_table(results / "drive_50" / spec.file_name)
        meta = {k.decode(): v.decode() for k, v in table.schema.metadata.items()}
        meta[pio.KEY_INPUT_FILE] = gone
        if pio.KEY_SUMMARY in meta:
            meta[pio.KEY_SUMMARY] = json.dumps(
                {**json.loads(meta[pio.KEY_SUMMARY]), cols.SOURCE_FILE: gone}
            )
        pq.write_table(table.replace_schema_metadata(meta), moved / spec.file_name)
    rrd = tmp_path / "moved.rrd"
    view(moved, Target.save(rrd))
    found = read_rrd(rrd)
    assert ent.VELOCITY_ESTIMATE in found and ent.RAW_ACCELERATION not in found
    summary = found[ent.SUMMARY][0].column("TextDocument:text").to_pylist()[0][0]
    assert "not found: raw acceleration and events not shown" in summary


def test_serve_web(results: Path) -> None:
    """``--serve-web``: the address is announced, the web viewer answers there, and the data
    server listens while serving (``serve`` stands in for waiting for Ctrl-C)."""
    web_port, grpc_port = free_port(), free_port()
    announced: list[str] = []
    seen: dict[str, object] = {}

    def serve() -> None:
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=5) as reply:
            seen["status"] = reply.status
        with socket.create_connection(("127.0.0.1", grpc_port), timeout=5):
            seen["grpc"] = True

    target = Target.serve_web(web_port=web_port, grpc_port=grpc_port)
    view(results / "drive_50", target, announce=announced.append, serve=serve)
    assert seen == {"status": 200, "grpc": True}
    assert (
        announced
        and f"http://localhost:{web_port}/?url=rerun%2Bhttp://127.0.0.1:{grpc_port}/proxy"
        in announced[0]
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
