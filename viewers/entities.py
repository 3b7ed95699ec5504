"""Entity paths and timelines of imulog's rerun recordings, defined once.

A drive's recording (:mod:`imulog.viewers.drive`)::

    /raw_acceleration                    raw specific force x/y/z, sensor frame (m/s^2)
    /forward_acceleration/corrected      corrected forward acceleration, vehicle x (m/s^2)
    /forward_acceleration/events/<mark>  the events, as marks on that curve
    /velocity/estimate                   estimated velocity (km/h)
    /velocity/estimate/band              estimate +2 sigma and -2 sigma, two series (km/h; ins)
    /velocity/<reference>                each speed reference (speedometer, obd_speed, gps_speed)
    /velocity/events/<mark>
    /distance/estimate                   estimated distance (m)
    /distance/estimate/band              estimate +2 sigma and -2 sigma, two series (m; ins)
    /distance/odometer                   the odometer readings (m), the first one on the curve
    /distance/events/<mark>
    /road_pitch/estimate                 estimated road pitch, nose up positive (deg; ins)
    /events                              the events, as a text log
    /calibration, /summary, /segments    text documents (markdown), static

The bands and the road pitch are there only when the drive's ``integrated`` table has them
(``--method ins``); ``/segments`` only when the drive has a ``segments`` table.

A folder's recording (:mod:`imulog.viewers.folder`)::

    /velocity/<drive>, /distance/<drive> each drive's estimate (km/h, m)
    /segment_errors/<drive>              each segment's error against the best reference over
                                         its sigma (dimensionless), at the segment's middle
    /summary, /segments                  text documents (markdown), static: the drives, and
                                         every segment's error against its sigma

The live view (:mod:`imulog.viewers.live`): ``/raw_acceleration``, ``/angular_rate``,
``/velocity/estimate``, ``/velocity/<reference>``, ``/events``.

Timelines: ``time``, a duration since the drive's first IMU sample, and ``sensor_time``, the
sample stamps (UTC); both from int64 nanoseconds.
"""

from __future__ import annotations

import rerun as rr

from imulog.schemas import topics

#: Duration since the first IMU sample of the drive.
TIME = "time"
#: The sensor's stamps (``header.stamp``), UTC.
SENSOR_TIME = "sensor_time"

RAW_ACCELERATION = "/raw_acceleration"
ANGULAR_RATE = "/angular_rate"
FORWARD = "/forward_acceleration"
FORWARD_CORRECTED = f"{FORWARD}/corrected"
VELOCITY = "/velocity"
VELOCITY_ESTIMATE = f"{VELOCITY}/estimate"
DISTANCE = "/distance"
DISTANCE_ESTIMATE = f"{DISTANCE}/estimate"
#: The +-2 sigma band of the estimate: one entity of two series (estimate + 2 sigma, - 2 sigma),
#: below the estimate (so the legend lists it right after the estimate).
VELOCITY_BAND = f"{VELOCITY_ESTIMATE}/band"
DISTANCE_BAND = f"{DISTANCE_ESTIMATE}/band"
ROAD_PITCH = "/road_pitch"
ROAD_PITCH_ESTIMATE = f"{ROAD_PITCH}/estimate"
EVENTS = "/events"
#: The events as a table (time from the start, kind, label, text), beside a drive's plots.
EVENTS_TABLE = "/events_table"
#: The odometer readings' +- resolution: a vertical stroke at each reading, one entity.
ODOMETER_RANGE = f"{DISTANCE}/odometer_resolution"
CALIBRATION = "/calibration"
SUMMARY = "/summary"
#: The segments table (a drive), or every drive's segment errors (a folder).
SEGMENTS = "/segments"
#: A folder's plot of each segment's error over its sigma, one entity per drive below it.
SEGMENT_ERRORS = "/segment_errors"

#: The plots that carry the event marks (one, so the phases are listed in one legend).
MARKED_PLOTS = (FORWARD,)

#: Reference topic -> (entity path part, name shown in the legend).
REFERENCES = {
    topics.SPEEDOMETER: ("speedometer", "speedometer"),
    topics.OBD_SPEED: ("obd_speed", "OBD speed"),
    topics.GPS_SPEED: ("gps_speed", "GPS speed"),
    topics.ODOMETER: ("odometer", "odometer"),
}


def reference_name(topic: str) -> str:
    """The legend name of a reference topic (a third party's topic: the topic itself)."""
    return REFERENCES[topic][1] if topic in REFERENCES else topic


def reference(plot: str, topic: str) -> str:
    """Entity of the reference ``topic`` in ``plot`` (``VELOCITY`` or ``DISTANCE``)."""
    part = REFERENCES[topic][0] if topic in REFERENCES else rr.escape_entity_path_part(topic)
    return f"{plot}/{part}"


def event_marks(plot: str, mark: str) -> str:
    """Entity of the marks of one kind of event (``mark``, e.g. ``accelerate``) in ``plot``."""
    return f"{plot}/events/{rr.escape_entity_path_part(mark)}"


def drive(plot: str, drive_id: str) -> str:
    """Entity of one drive in a folder's ``plot`` (the drive id may contain ``/``)."""
    return f"{plot}/{rr.escape_entity_path_part(drive_id)}"
