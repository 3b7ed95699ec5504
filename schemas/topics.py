"""Topic names and the ROS 2 type each topic carries (DESIGN.md, "The file format")."""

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

#: Speed reference topics, in the order they are reported.
SPEED_TOPICS = (SPEEDOMETER, OBD_SPEED, GPS_SPEED)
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

#: frame_id of IMU and magnetometer messages.
IMU_FRAME_ID = "imu_link"
METADATA_NAME = "imulog.session"
