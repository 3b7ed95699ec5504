"""The layouts of imulog's recordings (rerun blueprints) and the styling of every series.

Names and colours live here, as blueprint overrides, not in the logged data: the estimate is
always blue and drawn as a line, its +-2 sigma band (when the method gives one) as two thin
lighter blue lines; each reference has its own colour and is drawn as points, the same in every
view. One function builds each blueprint: :func:`drive_blueprint`,
:func:`folder_blueprint`, :func:`live_blueprint`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import rerun as rr
import rerun.blueprint as rrb

from imulog.schemas import topics
from imulog.schemas.events import ACCELERATE_PHASE, BRAKE_PHASE, CRUISE_PHASE, STATIC_PHASE
from imulog.viewers import entities as ent

Rgb = tuple[int, int, int]

ESTIMATE_COLOR: Rgb = (31, 119, 180)
#: The +-2 sigma band around the estimate: a lighter blue, thinner than the estimate.
BAND_COLOR: Rgb = (140, 190, 235)
BAND_WIDTH = 1.0
#: Legend names of the band's two series (upper, lower).
BAND_NAMES = ("±2σ", "±2σ")
REFERENCE_COLORS: dict[str, Rgb] = {
    topics.SPEEDOMETER: (255, 127, 14),
    topics.OBD_SPEED: (44, 160, 44),
    topics.GPS_SPEED: (148, 103, 189),
    topics.ODOMETER: (214, 39, 40),
}
OTHER_REFERENCE_COLOR: Rgb = (140, 86, 75)
AXIS_COLORS: tuple[Rgb, Rgb, Rgb] = ((228, 26, 28), (77, 175, 74), (55, 126, 184))
#: Event marks: the drive phases get fixed colours, anything else the next of ``MARK_CYCLE``.
MARK_COLORS: dict[str, Rgb] = {
    STATIC_PHASE: (170, 170, 170),
    ACCELERATE_PHASE: (188, 189, 34),
    CRUISE_PHASE: (23, 190, 207),
    BRAKE_PHASE: (227, 119, 194),
}
MARK_CYCLE: tuple[Rgb, ...] = (
    (255, 187, 120),
    (152, 223, 138),
    (255, 152, 150),
    (197, 176, 213),
    (196, 156, 148),
    (219, 219, 141),
)
#: One colour per drive in a folder's view (cycled).
DRIVE_COLORS: tuple[Rgb, ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)

ESTIMATE_WIDTH = 2.0
REFERENCE_MARKER_SIZE = 5.0
#: The odometer readings: squares big enough to see beside the curve, and their +- resolution
#: as a stroke of that width in the odometer's colour.
ODOMETER_MARKER_SIZE = 10.0
ODOMETER_RANGE_WIDTH = 3.0
#: Room above the highest value of a plot (a share of its span), where the legend sits.
LEGEND_HEADROOM = 0.45
#: A reference with more readings than this (OBD at 10-80 Hz, GPS at 1-10 Hz on a long drive) is
#: drawn as a thin line in its colour: points that dense would hide the estimate.
DENSE_READINGS = 300
MARK_MARKER_SIZE = 7.0


@dataclass(frozen=True)
class DriveLayout:
    """What a drive's recording holds: the speed and distance reference topics present (and those
    with more than ``DENSE_READINGS`` readings), the event
    marks (one series per kind of event), whether the raw acceleration is there, how long
    the drive is (s; ``None``: unknown), whether the velocity and the distance have a +-2 sigma
    band and the road pitch is estimated (``ins``), and whether there is a segments table.
    ``window_s``: the span (s since the first sample, start and end) the plots open on instead
    of the whole drive (e.g. for a screenshot of a detail; the user can still zoom out)."""

    speed_topics: Sequence[str] = ()
    dense_topics: Sequence[str] = ()
    distance_topics: Sequence[str] = ()
    marks: Sequence[str] = ()
    raw: bool = True
    duration_s: float | None = None
    velocity_band: bool = False
    distance_band: bool = False
    road_pitch: bool = False
    segments: bool = False
    window_s: tuple[float, float] | None = None
    #: The span of the values (low, high) of the velocity (km/h) and distance (m) plots, the
    #: band and the references included; ``None``: unknown (the viewer fits the data).
    velocity_range: tuple[float, float] | None = None
    distance_range: tuple[float, float] | None = None
    #: Whether the odometer readings have their +- resolution strokes (``ent.ODOMETER_RANGE``).
    odometer_range: bool = False


def reference_color(topic: str) -> Rgb:
    return REFERENCE_COLORS.get(topic, OTHER_REFERENCE_COLOR)


def mark_colors(marks: Sequence[str]) -> dict[str, Rgb]:
    """A colour per event mark: the phases their own, the others in turn from ``MARK_CYCLE``."""
    others = [m for m in marks if m not in MARK_COLORS]
    cycled = {m: MARK_CYCLE[i % len(MARK_CYCLE)] for i, m in enumerate(others)}
    return {m: MARK_COLORS.get(m) or cycled[m] for m in marks}


def _line(
    color: Rgb, name: str | list[str], width: float = ESTIMATE_WIDTH, aggregation: str | None = None
) -> rrb.Visualizer:
    """A line; ``aggregation`` ``"off"``: every point drawn even when zoomed out (rerun averages
    the points of one pixel column by default, which would fold a vertical stroke to a dot)."""
    return rr.SeriesLines(
        colors=color, names=name, widths=width, aggregation_policy=aggregation
    ).visualizer()


def _points(
    color: Rgb, name: str, marker: str = "circle", size: float = REFERENCE_MARKER_SIZE
) -> rrb.Visualizer:
    return rr.SeriesPoints(colors=color, names=name, markers=marker, marker_sizes=size).visualizer()


def _whole_drive(
    duration_s: float | None, window_s: tuple[float, float] | None = None
) -> rrb.TimeAxis:
    """The time axis of every plot: the whole recording with a 2 % margin (so the first and last
    readings are not cut by the frame), the same for the stacked plots so they line up. (rerun
    0.41 opens plots linked with ``LinkAxis.LinkToGlobal`` on a window of about a minute around
    the time cursor and takes no range for them from the blueprint; a user can still link them
    in each view's properties, "Time axis".) ``window_s``: that span (s) instead, no margin."""
    if window_s is not None:
        whole = rr.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seconds=window_s[0]),
            end=rrb.TimeRangeBoundary.absolute(seconds=window_s[1]),
        )
    elif duration_s is None or not duration_s > 0:
        whole = rr.TimeRange(
            start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
        )
    else:
        margin = 0.02 * duration_s
        whole = rr.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seconds=-margin),
            end=rrb.TimeRangeBoundary.absolute(seconds=duration_s + margin),
        )
    return rrb.TimeAxis(view_range=whole)


#: The live plots show this much of the newest data (s).
LIVE_WINDOW_S = 60.0


def _last_minute(from_start: bool = False) -> rrb.TimeAxis:
    """The time axis of the live plots: the minute before the newest sample; ``from_start``:
    from the first sample to the newest (the first minute, which a window of a minute before
    the newest would show mostly empty)."""
    start = (
        rrb.TimeRangeBoundary.absolute(seconds=0.0)
        if from_start
        else rrb.TimeRangeBoundary.cursor_relative(seconds=-LIVE_WINDOW_S)
    )
    return rrb.TimeAxis(
        view_range=rr.TimeRange(start=start, end=rrb.TimeRangeBoundary.cursor_relative())
    )


def _with_headroom(span: tuple[float, float] | None) -> rrb.ScalarAxis | None:
    """A value axis from ``span``'s low (or 0, whichever is lower) to its high plus
    :data:`LEGEND_HEADROOM` of the span: the legend in the top corner then covers no curve."""
    if span is None or not all(map(_finite, span)):
        return None
    low, high = min(span[0], 0.0), max(span[1], 0.0)
    room = (high - low) or 1.0
    return rrb.ScalarAxis(range=(low - 0.05 * room, high + LEGEND_HEADROOM * room))


def _finite(value: float) -> bool:
    return value == value and abs(value) != float("inf")


def _reference(topic: str, dense: bool = False) -> rrb.Visualizer:
    """A speed reference: points in its colour, or a thin line when its readings are dense."""
    if dense:
        return _line(reference_color(topic), ent.reference_name(topic), 1.5)
    return _points(reference_color(topic), ent.reference_name(topic))


def _band() -> rrb.Visualizer:
    """The +-2 sigma band: the two series of one entity, thin lines in the band's colour."""
    return rr.SeriesLines(
        colors=[BAND_COLOR, BAND_COLOR], names=list(BAND_NAMES), widths=BAND_WIDTH
    ).visualizer()


def _mark_overrides(plot: str, marks: Sequence[str]) -> dict[str, rrb.Visualizer]:
    colors = mark_colors(marks)
    return {
        ent.event_marks(plot, m): _points(colors[m], m, "down", MARK_MARKER_SIZE) for m in marks
    }


def _panels() -> list[rrb.BlueprintPart]:
    """Side panels folded away; the time cursor follows the newest data, so a whole recording is
    in view as soon as it is loaded."""
    return [
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=ent.TIME, play_state="following"),
    ]


def drive_blueprint(layout: DriveLayout) -> rrb.Blueprint:
    """One drive: raw acceleration, corrected forward acceleration, velocity against each speed
    reference and distance against the odometer (each with its +-2 sigma band when there is
    one), and the estimated road pitch when there is one, stacked on one time axis; the summary,
    the segments, the calibration and the event log beside them."""
    plots: list[rrb.View] = []
    if layout.raw:
        plots.append(
            rrb.TimeSeriesView(
                origin=ent.RAW_ACCELERATION,
                name="Raw specific force, sensor frame (m/s²)",
                axis_x=_whole_drive(layout.duration_s, layout.window_s),
                overrides={
                    ent.RAW_ACCELERATION: rr.SeriesLines(
                        colors=list(AXIS_COLORS),
                        names=["raw x", "raw y", "raw z"],
                        widths=1.0,
                    ).visualizer()
                },
            )
        )
    axis = _whole_drive(layout.duration_s, layout.window_s)
    plots.append(
        rrb.TimeSeriesView(
            origin=ent.FORWARD,
            name="Forward acceleration, corrected (m/s²)",
            axis_x=axis,
            overrides={
                ent.FORWARD_CORRECTED: _line(ESTIMATE_COLOR, "corrected x", 1.0),
                **_mark_overrides(ent.FORWARD, layout.marks),
            },
        )
    )
    plots.append(
        rrb.TimeSeriesView(
            origin=ent.VELOCITY,
            name="Velocity (km/h)",
            axis_x=axis,
            axis_y=_with_headroom(layout.velocity_range),
            plot_legend=rrb.Corner2D.LeftTop,
            overrides={
                ent.VELOCITY_ESTIMATE: _line(ESTIMATE_COLOR, "estimate"),
                **({ent.VELOCITY_BAND: _band()} if layout.velocity_band else {}),
                **{
                    ent.reference(ent.VELOCITY, t): _reference(t, t in layout.dense_topics)
                    for t in layout.speed_topics
                },
            },
        )
    )
    odometer = reference_color(topics.ODOMETER)
    plots.append(
        rrb.TimeSeriesView(
            origin=ent.DISTANCE,
            name="Distance (m)",
            axis_x=axis,
            axis_y=_with_headroom(layout.distance_range),
            plot_legend=rrb.Corner2D.LeftTop,
            overrides={
                ent.DISTANCE_ESTIMATE: _line(ESTIMATE_COLOR, "estimate"),
                **({ent.DISTANCE_BAND: _band()} if layout.distance_band else {}),
                **{
                    ent.reference(ent.DISTANCE, t): _points(
                        reference_color(t), ent.reference_name(t), "square", ODOMETER_MARKER_SIZE
                    )
                    for t in layout.distance_topics
                },
                **(
                    {
                        ent.ODOMETER_RANGE: _line(
                            odometer, "odometer ± resolution", ODOMETER_RANGE_WIDTH, "off"
                        )
                    }
                    if layout.odometer_range
                    else {}
                ),
            },
        )
    )
    if layout.road_pitch:
        plots.append(
            rrb.TimeSeriesView(
                origin=ent.ROAD_PITCH,
                name="Road pitch, estimated (deg)",
                axis_x=_whole_drive(layout.duration_s, layout.window_s),
                plot_legend=rrb.PlotLegend(visible=False),  # one curve, named by the title
                overrides={ent.ROAD_PITCH_ESTIMATE: _line(ESTIMATE_COLOR, "road pitch", 1.5)},
            )
        )
    # the forward plot tall enough for its legend of the marks
    shares = ([2, 3] if layout.raw else [3]) + [3, 3] + ([2] if layout.road_pitch else [])
    summary = rrb.TextDocumentView(origin=ent.SUMMARY, name="Summary")
    calibration = rrb.TextDocumentView(origin=ent.CALIBRATION, name="Calibration applied")
    events = rrb.TextDocumentView(origin=ent.EVENTS_TABLE, name="Events")
    lower: list[rrb.View] = [events, calibration]
    if layout.segments:
        lower.insert(1, rrb.TextDocumentView(origin=ent.SEGMENTS, name="Segments (between stops)"))
    # the summary with all its notes, and the events, in view; segments and calibration a tab away
    texts = rrb.Vertical(summary, rrb.Tabs(*lower, active_tab=0), row_shares=[3, 1])
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*plots, row_shares=shares), texts, column_shares=[11, 9]),
        *_panels(),
    )


def folder_blueprint(
    drive_ids: Sequence[str],
    duration_s: float | None = None,
    segment_drives: Sequence[str] = (),
    segments: bool = False,
    flags: Mapping[str, str] | None = None,
    spans: Sequence[tuple[float, float] | None] = (None, None),
) -> rrb.Blueprint:
    """Every drive of a results folder: velocity and distance overlaid (one colour per drive, the
    same in every plot, time since each drive's start) above the summary table. ``duration_s``:
    the longest drive (s). ``segment_drives``: the drives whose segment errors over sigma are
    plotted (points at each segment's middle, beside the other two plots); ``segments``: whether
    there is a table of segment errors (beside the summary). ``flags``: drive id -> its quality
    flag when it is not ``ok``: its legend entries say it (``drive (doubtful)``). ``spans``: the
    (low, high) of the velocities (km/h) and distances (m) drawn: the value axes get room above
    them for the legends (top left), which then cover no curve."""
    colors = {d: DRIVE_COLORS[i % len(DRIVE_COLORS)] for i, d in enumerate(drive_ids)}
    flags = flags or {}
    names = {d: f"{d} ({flags[d]})" if d in flags else d for d in drive_ids}

    def plot(origin: str, name: str, span: tuple[float, float] | None) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(
            origin=origin,
            name=name,
            axis_x=_whole_drive(duration_s),
            axis_y=_with_headroom(span),
            plot_legend=rrb.Corner2D.LeftTop,
            overrides={ent.drive(origin, d): _line(colors[d], names[d]) for d in drive_ids},
        )

    plots: list[rrb.View] = [
        plot(ent.VELOCITY, "Velocity (km/h)", spans[0]),
        plot(ent.DISTANCE, "Distance (m)", spans[1]),
    ]
    if segment_drives:
        plots.append(
            rrb.TimeSeriesView(
                origin=ent.SEGMENT_ERRORS,
                name="Segment error / σ, against the best reference",
                axis_x=_whole_drive(duration_s),
                overrides={
                    ent.drive(ent.SEGMENT_ERRORS, d): _points(colors[d], names[d], "diamond", 8.0)
                    for d in segment_drives
                    if d in colors
                },
            )
        )
    summary = rrb.TextDocumentView(origin=ent.SUMMARY, name="Summary")
    texts: rrb.Container | rrb.View = summary
    if segments:
        texts = rrb.Horizontal(
            summary,
            rrb.TextDocumentView(origin=ent.SEGMENTS, name="Segment errors"),
            column_shares=[8, 5],  # both tables whole
        )
    return rrb.Blueprint(
        rrb.Vertical(rrb.Horizontal(*plots), texts, row_shares=[3, 2]),
        *_panels(),
    )


def live_blueprint(
    speed_topics: Sequence[str] = topics.SPEED_TOPICS,
    *,
    first_minute: bool = True,
    velocity_note: str = "",
) -> rrb.Blueprint:
    """A recording in progress: raw specific force, angular rate and the running velocity
    estimate (with any speed reference typed or read meanwhile), the events beside them. The
    plots show the newest minute; ``first_minute``: from the first sample on (until the recording
    is a minute long). ``velocity_note``: said in the velocity plot's title (why it is empty, or
    where its bias came from)."""
    axis = _last_minute(from_start=first_minute)
    velocity = "Velocity, running estimate (km/h)" + (f": {velocity_note}" if velocity_note else "")
    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            origin=ent.RAW_ACCELERATION,
            name="Raw specific force (m/s²)",
            axis_x=axis,
            overrides={
                ent.RAW_ACCELERATION: rr.SeriesLines(
                    colors=list(AXIS_COLORS), names=["x", "y", "z"], widths=1.0
                ).visualizer()
            },
        ),
        rrb.TimeSeriesView(
            origin=ent.ANGULAR_RATE,
            name="Angular rate (rad/s)",
            axis_x=axis,
            overrides={
                ent.ANGULAR_RATE: rr.SeriesLines(
                    colors=list(AXIS_COLORS), names=["x", "y", "z"], widths=1.0
                ).visualizer()
            },
        ),
        rrb.TimeSeriesView(
            origin=ent.VELOCITY,
            name=velocity,
            axis_x=axis,
            overrides={
                ent.VELOCITY_ESTIMATE: _line(ESTIMATE_COLOR, "estimate"),
                **{ent.reference(ent.VELOCITY, t): _reference(t) for t in speed_topics},
            },
        ),
    )
    events = rrb.TextDocumentView(origin=ent.EVENTS_TABLE, name="Events")
    return rrb.Blueprint(
        rrb.Horizontal(plots, events, column_shares=[3, 1]),
        *_panels(),
    )
