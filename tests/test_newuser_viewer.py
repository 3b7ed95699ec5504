"""Issue 13, items 4 (the viewer marks a doubtful drive) and 8 (the viewer looked at by a
person): what the screenshots in docs/images/ showed wrong, checked in the recordings (.rrd read
back with rerun's reader) and the blueprints: the events as a readable table, the odometer's
marks with their +- resolution, the phase marks in one legend, room above the curves for the
legends, the quality flag and the notes in the summary, the live view's first minute."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from test_viewers_rrd import read_rrd, series

from imulog.pipeline import columns
from imulog.pipeline import names as cols
from imulog.pipeline.params import Params
from imulog.pipeline.runner import process_folder
from imulog.recorder.simulation import DriveOptions, simulate_drive
from imulog.schemas.session import Events
from imulog.viewers import entities as ent
from imulog.viewers import folder as folder_view
from imulog.viewers.blueprint import LEGEND_HEADROOM, drive_blueprint, folder_blueprint
from imulog.viewers.drive import DriveData, summary_markdown
from imulog.viewers.live import LiveView
from imulog.viewers.results import load_drive_folder, load_folder
from imulog.viewers.spawn import Target
from imulog.viewers.text import clock, events_markdown
from imulog.viewers.view import view
from tests.conftest import SAMPLES


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    """samples/calibration.mcap, drive_40kmh.mcap and the real comma2k19 minute, processed
    with zupt (the drive: phases and odometer readings; the real minute: quality `unusable`)."""
    root = tmp_path_factory.mktemp("newuser_viewer")
    sessions = root / "sessions"
    (sessions / "real").mkdir(parents=True)
    for name in ("calibration.mcap", "drive_40kmh.mcap"):
        shutil.copy(SAMPLES / name, sessions / name)
    shutil.copy(SAMPLES / "real" / "comma2k19_rav4_seg40.mcap", sessions / "real")
    report = process_folder(sessions, root / "out", Params(method="zupt"))
    assert not report.failed, report.failed
    return root / "out"


def _views(container) -> list:
    """Every view of a blueprint container, depth first."""
    out = []
    for part in getattr(container, "contents", []):
        if hasattr(part, "origin"):
            out.append(part)
        out += _views(part)
    return out


def _view(blueprint, origin: str):
    return next(v for v in _views(blueprint.root_container) if str(v.origin) == origin)


def test_events_are_a_table_with_whole_times_and_texts(results, tmp_path):
    """The drive's events panel is a table (time from the start as m:ss.s, kind, label, text),
    not a text log whose narrow columns cut them ('+6…', '/eve…')."""
    rrd = tmp_path / "drive.rrd"
    view(results / "drive_40kmh", Target.save(rrd))
    found = read_rrd(rrd)
    (batch,) = found[ent.EVENTS_TABLE]  # static: one document
    text = str(batch.column("TextDocument:text").to_pylist()[0][0])
    for row in (
        "| 0:00.0 | phase | static |",
        "| 1:00.0 | phase | accelerate |",
        "| 1:10.0 | phase | cruise |",
    ):
        assert row in text
    data = load_drive_folder(results / "drive_40kmh")
    layout = data.layout()
    events = _view(drive_blueprint(layout), ent.EVENTS_TABLE)
    assert type(events).__name__ == "TextDocumentView"


def test_calibration_event_end_stamps_read_as_times():
    """A calibration hold's text `rep=1 end=<ns>` is shown as a time from the start."""
    start = 1_273_482_000_000_000_000
    ev = Events([start], ["position"], ["x_up"], [f"rep=1 end={start + 59_983_333_333}"])
    assert "| 0:00.0 | position | x_up | rep=1 end=1:00.0 |" in events_markdown(ev, start)
    assert clock(3_725_400_000_000) == "1:02:05.4" and clock(-1_500_000_000) == "-0:01.5"


def test_odometer_readings_have_their_resolution_and_are_not_hidden(results, tmp_path):
    """Each odometer reading: a square on the distance plot and a stroke from reading -
    resolution to reading + resolution at its time; no phase mark on that plot."""
    rrd = tmp_path / "drive.rrd"
    view(results / "drive_40kmh", Target.save(rrd))
    found = read_rrd(rrd)
    t_odo, at = series(found[ent.reference(ent.DISTANCE, "/vehicle/odometer")])
    t_range, stroke = series(found[ent.ODOMETER_RANGE])
    assert len(at) == 2 and len(stroke) == 3 * len(at)
    for k, (t, value) in enumerate(zip(t_odo, at, strict=True)):
        lo, hi, end = stroke[3 * k : 3 * k + 3]
        assert (lo, hi) == pytest.approx((value - 100.0, value + 100.0))  # 100 m resolution
        assert np.isnan(end) and t_range[3 * k] == t_range[3 * k + 1] == t
    assert not [e for e in found if e.startswith(f"{ent.DISTANCE}/events")]
    assert not [e for e in found if e.startswith(f"{ent.VELOCITY}/events")]
    layout = load_drive_folder(results / "drive_40kmh").layout()
    distance = _view(drive_blueprint(layout), ent.DISTANCE)
    assert ent.ODOMETER_RANGE in [str(k) for k in distance.visualizer_overrides]


def test_phase_marks_are_in_one_legend(results):
    """The phase marks are drawn (and listed) on the forward acceleration plot only."""
    layout = load_drive_folder(results / "drive_40kmh").layout()
    assert set(layout.marks) >= {"static", "accelerate", "cruise", "brake"}
    bp = drive_blueprint(layout)
    marked = [
        str(v.origin)
        for v in _views(bp.root_container)
        if any("/events/" in str(k) for k in (getattr(v, "visualizer_overrides", None) or {}))
    ]
    assert marked == [ent.FORWARD]


def test_the_legends_sit_above_the_curves_on_the_real_drive(results):
    """comma2k19: the velocity plot's value axis runs from 0 to the highest value drawn (the
    estimate, its band, OBD and GPS) plus LEGEND_HEADROOM of the span: the legend in its top
    corner covers none of them."""
    data = load_drive_folder(results / "real" / "comma2k19_rav4_seg40")
    layout = data.layout()
    low, high = layout.velocity_range
    comparison = data.table(columns.COMPARISON)
    quantity = comparison[cols.QUANTITY].to_pylist()
    speeds = [
        r
        for r, q in zip(comparison[cols.REFERENCE].to_pylist(), quantity, strict=True)
        if q == "speed" and r is not None
    ]
    assert high >= max(speeds) * 3.6 - 1e-9
    axis = _view(drive_blueprint(layout), ent.VELOCITY).properties["ScalarAxis"]
    top = axis.range.as_arrow_array().to_pylist()[0][1]
    assert top == pytest.approx(high + LEGEND_HEADROOM * (high - min(low, 0.0)))


def test_the_summary_marks_an_unusable_drive_and_shows_every_note(results):
    """The real minute with zupt ends negative: the summary starts with its quality flag and
    reason, and lists every note of the drive; the RMSE is in m/s, as in the printed table."""
    data: DriveData = load_drive_folder(results / "real" / "comma2k19_rav4_seg40")
    text = summary_markdown(data)
    assert data.summary[cols.QUALITY] == "unusable"
    flag_line = text.split("\n\n")[1]
    assert flag_line.startswith("**quality: ⛔ UNUSABLE**: ")
    assert data.summary[cols.QUALITY_REASON] in flag_line
    for note in str(data.summary[cols.NOTES]).split("; "):
        assert f"- {note}" in text
    assert "velocity RMSE vs OBD speed | " in text and " m/s |" in text.split("RMSE vs OBD")[1]


def test_the_folder_view_marks_flagged_drives(results):
    """The folder's summary has a quality column and a line for each flagged drive; its legends
    name the flag beside the drive."""
    data = load_folder(results)
    text = folder_view.summary_markdown(data)
    assert "| quality |" in text.splitlines()[2].replace("| drive | quality |", "| quality |")
    assert "**real/comma2k19_rav4_seg40: ⛔ UNUSABLE**: " in text
    flags = folder_view.quality_flags(data)
    assert flags == {"real/comma2k19_rav4_seg40": "unusable"}
    bp = folder_blueprint(list(data.drives), folder_view.longest_s(data), flags=flags)
    velocity = _view(bp, ent.VELOCITY)
    names = [
        name
        for o in velocity.visualizer_overrides.values()
        for batch in o.overrides
        if str(batch.component_descriptor()).endswith(":names")
        for name in batch.as_arrow_array().to_pylist()
    ]
    assert "real/comma2k19_rav4_seg40 (unusable)" in names and "drive_40kmh" in names


def _window_start(time_series_view) -> tuple[str, float]:
    """(kind, ns) of the start of a time series view's time axis range."""
    arr = time_series_view.properties["TimeAxis"].view_range.as_arrow_array().field("start")
    kind = arr.type.field(arr.type_codes[0].as_py()).name
    return kind, float(arr.to_pylist()[0])


def test_live_view_first_minute_shows_from_the_start_and_says_why_velocity_waits(tmp_path):
    """25 s into a recording the plots span the recording from its first sample (not a minute
    window, mostly empty), the velocity plot's title says it starts after the first 10 s at
    rest, and the events say so at 0:00.0; past a minute the window follows the newest minute."""
    sim = simulate_drive(DriveOptions(seed=1, static_s=30.0, distance_m=300.0))
    imu = sim.session.imu
    rrd = tmp_path / "live.rrd"
    live = LiveView("live", Target.save(rrd), period_s=3600.0)
    first = live._blueprint()
    assert _window_start(_view(first, ent.VELOCITY)) == ("Absolute", 0)
    assert "starts after the first 10 s at rest" in str(_view(first, ent.VELOCITY).name)
    step = 6
    for k in range(0, len(imu), step):
        live.add_frames(
            imu.stamp_ns[k : k + step],
            imu.specific_force[k : k + step],
            imu.angular_rate[k : k + step],
        )
        live.flush()
        if (imu.stamp_ns[k] - imu.stamp_ns[0]) / 1e9 > 61.0:
            break
    assert not live._first_minute  # past a minute: the newest minute from then on
    assert _window_start(_view(live._blueprint(), ent.VELOCITY)) == ("CursorRelative", -60e9)
    live.close()
    found = read_rrd(rrd)
    texts = [t for b in found[ent.EVENTS_TABLE] for t in b.column("TextDocument:text").to_pylist()]
    assert any(
        "| 0:00.0 | note | velocity | starts after the first 10 s at rest" in str(t) for t in texts
    )
