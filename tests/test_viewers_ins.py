"""The viewer's ``ins`` additions (issue 12, item 6), saved as .rrd and read back with rerun's own
reader (``rerun.chunk.RrdReader``): the +-2 sigma bands of velocity and distance and the road
pitch equal what ``integrated.parquet`` holds, the segments document has one row per row of
``segments.parquet`` with its values, a zupt drive and an older output folder (no standard
deviations, no segments table) open without any of it, and the folder view shows each
segment's error over its sigma against the best reference.

The drives are the simulator's named road cases (known truth is not what is tested here: the
viewer must show what the pipeline wrote, so every expected value comes from the Parquet
outputs)."""

from __future__ import annotations

import math
import shutil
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
from imulog.pipeline.params import Params
from imulog.pipeline.runner import process_folder
from imulog.recorder.simulation import road_case, simulate_drive
from imulog.schemas.units import KMH_PER_MPS
from imulog.schemas.writer import write_session
from imulog.viewers import entities as ent
from imulog.viewers.errors import ViewerError
from imulog.viewers.spawn import Target
from imulog.viewers.view import view

#: Drive id -> (road case, seed): hills has one stop (two segments) and every reference.
DRIVES = {"hills": ("hills", 1), "grade": ("grade_1", 2)}
#: The segments table's columns per reference: (name in the document, distance, its std, error).
REFERENCE_COLUMNS = {
    "OBD": ("obd_distance", "obd_distance_std", "obd_error", "obd_error_percent"),
    "speedometer": (
        "speedometer_distance",
        "speedometer_distance_std",
        "speedometer_error",
        "speedometer_error_percent",
    ),
    "GPS": ("gps_distance", "gps_distance_std", "gps_error", "gps_error_percent"),
    "odometer": (cols.ODOMETER_DELTA, None, cols.ODOMETER_ERROR, None),
}


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ins_sessions")
    for drive_id, (case, seed) in DRIVES.items():
        write_session(
            root / f"{drive_id}.mcap",
            simulate_drive(road_case(case, seed=seed), name=drive_id).session,
        )
    return root


@pytest.fixture(scope="module")
def ins_out(sessions: Path) -> Path:
    out = sessions.parent / "out_ins"
    report = process_folder(sessions, out, Params(method="ins"))
    assert not report.failed, report.failed
    return out


@pytest.fixture(scope="module")
def zupt_out(sessions: Path) -> Path:
    out = sessions.parent / "out_zupt"
    report = process_folder(sessions, out, Params(method="zupt"))
    assert not report.failed, report.failed
    return out


@pytest.fixture(scope="module")
def ins_rrd(ins_out: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    rrd = tmp_path_factory.mktemp("ins_rrd") / "hills.rrd"
    view(ins_out / "hills", Target.save(rrd))
    return rrd


# ---- reading the .rrd back ------------------------------------------------------------------
def read_rrd(path: Path) -> dict[str, list[pa.RecordBatch]]:
    """Entity path -> the record batches of its chunks, from the file's recording store."""
    found: dict[str, list[pa.RecordBatch]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        found[chunk.entity_path].append(chunk.to_record_batch())
    return found


def series(batches: list[pa.RecordBatch]) -> tuple[np.ndarray, np.ndarray]:
    """(``time`` as int64 ns, scalars (n,) or (n, k)) of an entity, ordered by time."""
    times = np.concatenate([b.column(ent.TIME).cast(pa.int64()).to_numpy() for b in batches])
    values = np.array(
        [r for b in batches for r in b.column("Scalars:scalars").to_pylist()], dtype=np.float64
    )
    order = np.argsort(times, kind="stable")
    values = values[order]
    return times[order], values[:, 0] if values.shape[1] == 1 else values


def document(found: dict[str, list[pa.RecordBatch]], entity: str) -> str:
    return str(found[entity][0].column("TextDocument:text").to_pylist()[0][0])


def overrides(path: Path) -> dict[str, dict[str, list]]:
    """Entity path -> its visualizer override's components (e.g. ``SeriesLines:names``), and the
    view names under the key ``"views"``, from the blueprint stored in ``path``."""
    reader = RrdReader(path)
    found: dict[str, dict[str, list]] = {"views": {"names": []}}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            found["views"]["names"] += [
                n
                for row in batch.column("ViewBlueprint:display_name").to_pylist()
                for n in row or []
            ]
        if "/ViewContents/overrides/" in chunk.entity_path:
            entity = "/" + chunk.entity_path.split("/overrides/")[1].split("/visualizers")[0]
            found.setdefault(entity, {}).update(
                {
                    name: batch.column(name).to_pylist()[0]
                    for name in batch.schema.names
                    if ":" in name
                }
            )
    return found


def markdown_rows(text: str, title: str) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the first markdown table after the heading ``title``."""
    lines = text.split(title, 1)[1].splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("|"))
    table = []
    for line in lines[first:]:
        if not line.startswith("|"):
            break
        table.append([cell.strip() for cell in line.strip().strip("|").split(" | ")])
    return table[0], table[2:]


def number(cell: str) -> float:
    """A table cell's number (``-`` is NaN)."""
    return math.nan if cell.strip() == "-" else float(cell.split()[0].rstrip(","))


def pm(cell: str) -> tuple[float, float]:
    """``value ± sigma`` -> (value, sigma); a cell without ``±``: (value, NaN)."""
    if "±" not in cell:
        return number(cell), math.nan
    value, sigma = cell.split("±")
    return float(value), float(sigma)


def close(cell_value: float, value: float | None, digits: int) -> bool:
    """Whether a cell printed with ``digits`` decimals shows ``value``."""
    if value is None or not math.isfinite(value):
        return not math.isfinite(cell_value)
    return abs(cell_value - value) <= 0.5 * 10.0**-digits + 1e-9


# ---- the drive view -------------------------------------------------------------------------
def test_ins_drive_bands_equal_estimate_plus_minus_two_sigma(ins_out: Path, ins_rrd: Path) -> None:
    found = read_rrd(ins_rrd)
    integrated = pq.read_table(ins_out / "hills" / cols.INTEGRATED.file_name)
    stamp = integrated[cols.STAMP_NS].to_numpy()
    for band, value, std, scale in (
        (ent.VELOCITY_BAND, cols.VELOCITY, cols.VELOCITY_STD, KMH_PER_MPS),
        (ent.DISTANCE_BAND, cols.DISTANCE, cols.DISTANCE_STD, 1.0),
    ):
        sigma = integrated[std].to_numpy(zero_copy_only=False)
        ok = np.isfinite(sigma)
        assert ok.mean() > 0.99, f"{std}: the ins drive has no standard deviation"
        t, values = series(found[band])
        assert values.shape == (ok.sum(), 2)
        np.testing.assert_array_equal(t, stamp[ok] - stamp[0])
        centre = integrated[value].to_numpy()[ok]
        np.testing.assert_allclose(values[:, 0], (centre + 2 * sigma[ok]) * scale, rtol=1e-12)
        np.testing.assert_allclose(values[:, 1], (centre - 2 * sigma[ok]) * scale, rtol=1e-12)
        assert (values[:, 0] >= values[:, 1]).all()


def test_ins_drive_road_pitch(ins_out: Path, ins_rrd: Path) -> None:
    found = read_rrd(ins_rrd)
    integrated = pq.read_table(ins_out / "hills" / cols.INTEGRATED.file_name)
    stamp = integrated[cols.STAMP_NS].to_numpy()
    t, pitch = series(found[ent.ROAD_PITCH_ESTIMATE])
    np.testing.assert_array_equal(t, stamp - stamp[0])
    np.testing.assert_array_equal(pitch, integrated[cols.ROAD_PITCH].to_numpy())
    # the hills case climbs and descends by 3 deg: the view is in degrees, not radians
    assert 1.5 < np.max(np.abs(pitch)) < 6.0


def test_ins_drive_blueprint_styles_the_bands(ins_rrd: Path) -> None:
    found = overrides(ins_rrd)
    assert {
        "Road pitch, estimated (deg)",
        "Segments (between stops)",
        "Summary",
        "Velocity (km/h)",
        "Distance (m)",
    } <= set(found["views"]["names"])
    estimate = found[ent.VELOCITY_ESTIMATE]
    for band in (ent.VELOCITY_BAND, ent.DISTANCE_BAND):
        style = found[band]
        assert style["SeriesLines:names"] == ["±2σ", "±2σ"]
        # thinner than the estimate, one lighter colour for both lines
        assert max(style["SeriesLines:widths"]) < min(estimate["SeriesLines:widths"])
        assert len(set(style["SeriesLines:colors"])) == 1
        assert style["SeriesLines:colors"][0] != estimate["SeriesLines:colors"][0]
    assert ent.ROAD_PITCH_ESTIMATE in found


def test_ins_drive_segments_document_matches_segments_parquet(ins_out: Path, ins_rrd: Path) -> None:
    text = document(read_rrd(ins_rrd), ent.SEGMENTS)
    segments = pq.read_table(ins_out / "hills" / cols.SEGMENTS.file_name).to_pylist()
    assert len(segments) == 2, "the hills case has one stop: two segments"
    header, rows = markdown_rows(text, "## Segments")
    assert len(rows) == len(segments)
    # every reference the simulated case has, the best (OBD) first, each with its error
    assert header[:4] == ["#", "start (s)", "duration (s)", "estimate (m)"]
    assert header[4::2] == ["OBD (m)", "speedometer (m)", "GPS (m)", "odometer (m)"]
    assert header[5::2] == ["error"] * 4
    for row, seg in zip(rows, segments, strict=True):
        assert int(row[0]) == seg[cols.SEGMENT]
        assert close(number(row[1]), seg[cols.START_S], 1)
        assert close(number(row[2]), seg[cols.DURATION_S], 1)
        value, sigma = pm(row[3])
        assert close(value, seg[cols.DISTANCE], 1) and close(sigma, seg[cols.DISTANCE_STD], 1)
        assert seg[cols.DISTANCE_STD] > 0
        for k, name in enumerate(REFERENCE_COLUMNS):
            distance, std, error, percent = REFERENCE_COLUMNS[name]
            value, sigma = pm(row[4 + 2 * k])
            assert close(value, seg[distance], 1), (name, row)
            # the odometer's sigma: its resolution / sqrt(6) (two readings, each off by up to
            # one step), as docs/viewer.md says
            expected = seg[std] if std else seg[cols.ODOMETER_RESOLUTION] / math.sqrt(6.0)
            assert close(sigma, expected, 1), (name, row)
            metres, _, pct = row[5 + 2 * k].partition(", ")
            assert close(number(metres), seg[error], 1), (name, row)
            expected = seg[percent] if percent else 100 * seg[error] / seg[distance]
            assert close(number(pct), expected, 2), (name, row)


def test_ins_drive_summary_gives_sigma_and_ins_figures(ins_out: Path, ins_rrd: Path) -> None:
    summary = document(read_rrd(ins_rrd), ent.SUMMARY)
    row = pq.read_table(ins_out / cols.SUMMARY.file_name).to_pylist()
    row = next(r for r in row if r[cols.DRIVE_ID] == "hills")
    assert (
        f"| distance, estimate | {row[cols.DISTANCE]:.1f} ± {row[cols.DISTANCE_STD]:.1f} m |"
        in summary
    )
    assert f"| segments (between stops) | {row[cols.SEGMENT_COUNT]} |" in summary
    assert "| accelerometer bias, ins (x, y, z) |" in summary and "| noise model |" in summary


def test_zupt_drive_has_no_band_and_no_pitch(zupt_out: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "zupt.rrd"
    view(zupt_out / "hills", Target.save(rrd))
    found = read_rrd(rrd)
    assert {ent.VELOCITY_BAND, ent.DISTANCE_BAND, ent.ROAD_PITCH_ESTIMATE}.isdisjoint(found)
    assert ent.VELOCITY_ESTIMATE in found and ent.DISTANCE_ESTIMATE in found
    style = overrides(rrd)
    assert {ent.VELOCITY_BAND, ent.DISTANCE_BAND, ent.ROAD_PITCH_ESTIMATE}.isdisjoint(style)
    assert "Road pitch, estimated (deg)" not in style["views"]["names"]
    # the segments table is there (every method writes it), the estimate without a sigma
    _, rows = markdown_rows(document(found, ent.SEGMENTS), "## Segments")
    segments = pq.read_table(zupt_out / "hills" / cols.SEGMENTS.file_name).to_pylist()
    assert len(rows) == len(segments)
    for row, seg in zip(rows, segments, strict=True):
        assert "±" not in row[3] and close(number(row[3]), seg[cols.DISTANCE], 1)
    assert "the method gives no σ" in document(found, ent.SEGMENTS)


def old_folder(source: Path, dest: Path) -> Path:
    """A copy of the drive folder ``source`` as an output folder written before ``ins``:
    ``integrated.parquet`` without the standard deviation and road pitch columns, and no
    ``segments.parquet``."""
    dest.mkdir(parents=True)
    for spec in cols.DRIVE_TABLES:
        shutil.copy(source / spec.file_name, dest / spec.file_name)
    integrated = pq.read_table(dest / cols.INTEGRATED.file_name)
    pq.write_table(
        integrated.drop_columns([cols.VELOCITY_STD, cols.DISTANCE_STD, cols.ROAD_PITCH]),
        dest / cols.INTEGRATED.file_name,
    )
    assert not (dest / cols.SEGMENTS.file_name).exists()
    return dest


def test_old_output_folder_still_opens(ins_out: Path, tmp_path: Path) -> None:
    folder = old_folder(ins_out / "hills", tmp_path / "old" / "hills")
    rrd = tmp_path / "old.rrd"
    view(folder, Target.save(rrd))
    found = read_rrd(rrd)
    assert ent.VELOCITY_ESTIMATE in found and ent.SUMMARY in found
    assert {ent.VELOCITY_BAND, ent.DISTANCE_BAND, ent.ROAD_PITCH_ESTIMATE, ent.SEGMENTS}.isdisjoint(
        found
    )
    names = overrides(rrd)["views"]["names"]
    assert "Segments (between stops)" not in names and "Calibration applied" in names


def test_ins_folder_without_segments_keeps_its_bands(ins_out: Path, tmp_path: Path) -> None:
    folder = tmp_path / "hills"
    shutil.copytree(ins_out / "hills", folder)
    (folder / cols.SEGMENTS.file_name).unlink()
    rrd = tmp_path / "nosegments.rrd"
    view(folder, Target.save(rrd))
    found = read_rrd(rrd)
    assert {ent.VELOCITY_BAND, ent.DISTANCE_BAND, ent.ROAD_PITCH_ESTIMATE} <= set(found)
    assert ent.SEGMENTS not in found


def test_unreadable_segments_table_is_named(ins_out: Path, tmp_path: Path) -> None:
    folder = tmp_path / "hills"
    shutil.copytree(ins_out / "hills", folder)
    (folder / cols.SEGMENTS.file_name).write_bytes(b"not parquet")
    with pytest.raises(ViewerError, match="segments.parquet"):
        view(folder, Target.save(tmp_path / "bad.rrd"))
    assert not (tmp_path / "bad.rrd").exists()


# ---- the folder view ------------------------------------------------------------------------
def best(seg: dict) -> tuple[str, float, float]:
    """(reference name, error m, its combined sigma m) of a segment against the first of OBD,
    speedometer, GPS and odometer it has: sigma = sqrt(distance_std^2 + reference_std^2)."""
    for name, (_, std, error, _) in REFERENCE_COLUMNS.items():
        if seg[error] is not None and math.isfinite(seg[error]):
            ref = seg[std] if std else seg[cols.ODOMETER_RESOLUTION] / math.sqrt(6.0)
            own = seg[cols.DISTANCE_STD] if seg[cols.DISTANCE_STD] is not None else math.nan
            return name, seg[error], math.hypot(own, ref or 0.0)
    raise AssertionError(f"no reference covers segment {seg}")


def test_folder_view_shows_segment_errors_over_sigma(ins_out: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "folder.rrd"
    result = CliRunner().invoke(cli, ["view", str(ins_out), "--save", str(rrd)])
    assert result.exit_code == 0, result.output
    found = read_rrd(rrd)
    header, rows = markdown_rows(document(found, ent.SEGMENTS), "## Segment errors")
    assert header == [
        "drive",
        "#",
        "start (s)",
        "duration (s)",
        "against",
        "error (m)",
        "σ (m)",
        "error / σ",
    ]
    expected_rows, z_all = [], []
    for drive_id in DRIVES:
        segments = pq.read_table(ins_out / drive_id / cols.SEGMENTS.file_name).to_pylist()
        assert segments, drive_id
        start = pq.read_table(ins_out / drive_id / cols.INTEGRATED.file_name)[cols.STAMP_NS][0]
        z = []
        for seg in segments:
            name, error, sigma = best(seg)
            assert name == "OBD", "every road case has OBD speed"
            expected_rows.append((drive_id, seg[cols.SEGMENT], name, error, sigma, error / sigma))
            z.append(error / sigma)
        t, values = series(found[ent.drive(ent.SEGMENT_ERRORS, drive_id)])
        np.testing.assert_allclose(values, z, rtol=1e-12)
        middle = [(s[cols.START_NS] + s[cols.END_NS]) // 2 - start.as_py() for s in segments]
        np.testing.assert_array_equal(t, middle)
        z_all += z
    # one row per segment, the drives in the summary's order
    assert [(r[0], int(r[1])) for r in rows] == sorted(e[:2] for e in expected_rows)
    for row, (_, _, name, error, sigma, z) in zip(rows, sorted(expected_rows), strict=True):
        assert row[4] == name
        assert close(number(row[5]), error, 1) and close(number(row[6]), sigma, 1)
        assert close(number(row[7]), z, 2)
    summary = document(found, ent.SUMMARY)
    one = sum(abs(z) <= 1 for z in z_all)
    two = sum(abs(z) <= 2 for z in z_all)
    assert f"{one} of {len(z_all)} within 1σ of their best reference" in summary
    assert f"{two} within 2σ" in summary
    style = overrides(rrd)
    assert "Segment error / σ, against the best reference" in style["views"]["names"]
    assert {ent.drive(ent.SEGMENT_ERRORS, d) for d in DRIVES} <= set(style)


def test_folder_view_of_zupt_and_old_folders(zupt_out: Path, ins_out: Path, tmp_path: Path) -> None:
    """zupt: the segment errors are tabled without sigma and not plotted; an old folder
    without any segments table opens without the segment panels."""
    rrd = tmp_path / "zupt_folder.rrd"
    view(zupt_out, Target.save(rrd))
    found = read_rrd(rrd)
    assert not any(e.startswith(ent.SEGMENT_ERRORS) for e in found)
    _, rows = markdown_rows(document(found, ent.SEGMENTS), "## Segment errors")
    assert rows and all(r[6] == "-" and r[7] == "-" for r in rows)
    assert "no segment has a standard deviation" in document(found, ent.SUMMARY)
    old = tmp_path / "old"
    for drive_id in DRIVES:
        old_folder(ins_out / drive_id, old / drive_id)
    shutil.copy(ins_out / cols.SUMMARY.file_name, old / cols.SUMMARY.file_name)
    rrd = tmp_path / "old_folder.rrd"
    view(old, Target.save(rrd))
    found = read_rrd(rrd)
    assert ent.SEGMENTS not in found and not any(e.startswith(ent.SEGMENT_ERRORS) for e in found)
    assert "within 1σ" not in document(found, ent.SUMMARY)
    names = overrides(rrd)["views"]["names"]
    assert "Segment errors" not in names and "Summary" in names
