"""Topic names and the ROS 2 type each topic carries (DESIGN.md, "The file format")."""

from collections.abc import Iterable

IMU = "/imu/data_raw"
MAG = "/imu/mag"
SPEEDOMETER = "/vehicle/speedometer"
OBD_SPEED = "/vehicle/obd_speed"
GPS_SPEED = "/gps/speed"
ODOMETER = "/vehicle/odometer"
EVENTS = "/events"
RAW_BYTES = "/imu/raw_bytes"

IMU_TYPE = "sensor_msgs/msg/Imu"
MAG_TYPE = "sensor_msgs/msg/MagneticField"
SPEED_TYPE = "imulog_msgs/msg/SpeedReading"
DISTANCE_TYPE = "imulog_msgs/msg/DistanceReading"
EVENT_TYPE = "imulog_msgs/msg/Event"
RAW_BYTES_TYPE = "imulog_msgs/msg/RawBytes"

#: Speed reference topics, in the order they are reported (tables, columns, plots).
SPEED_TOPICS = (SPEEDOMETER, OBD_SPEED, GPS_SPEED)
#: Speed reference topics, best first: wherever one reference is chosen (a drive's rest, start
#: speed and forward direction; the speed RMSE ``imulog process`` and the folder view show; a
#: segment's error; the speed the emulators replay) it is the first of these a session has. The
#: car's own speed first (OBD-II / CAN: the wheel speed, several readings a second at a known
#: resolution), then the operator's speedometer (read off the dial: whole km/h every few seconds),
#: then GPS (speed over ground, which lags the car by up to a second or more).
SPEED_PREFERENCE = (OBD_SPEED, SPEEDOMETER, GPS_SPEED)
#: Distance reference topics.
DISTANCE_TOPICS = (ODOMETER,)

TOPIC_TYPES = {
    IMU: IMU_TYPE,
    MAG: MAG_TYPE,
    SPEEDOMETER: SPEED_TYPE,
    OBD_SPEED: SPEED_TYPE,
    GPS_SPEED: SPEED_TYPE,
    ODOMETER: DISTANCE_TYPE,
    EVENTS: EVENT_TYPE,
    RAW_BYTES: RAW_BYTES_TYPE,
}


def preferred_speed_topic(present: Iterable[str]) -> str | None:
    """The first topic of :data:`SPEED_PREFERENCE` in ``present`` (the speed topics that have
    readings); ``None`` when none of them is."""
    have = set(present)
    return next((t for t in SPEED_PREFERENCE if t in have), None)


#: frame_id of IMU and magnetometer messages.
IMU_FRAME_ID = "imu_link"
METADATA_NAME = "imulog.session"
