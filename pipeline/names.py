"""The name of every column the pipeline writes, and the values some columns take: plain strings,
so code that only needs names (the command line, the record of the last run) does not load pyarrow.
Their types, units and meanings are in :mod:`imulog.pipeline.columns`, which re-exports all of
these; stages refer to them as ``cols.NAME``."""

import math
from collections.abc import Mapping

from imulog.schemas.topics import SPEED_PREFERENCE

# ---- the per-sample and per-interval tables ------------------------------------------------------
STAMP_NS = "stamp_ns"
TIME_S = "time_s"
START_INDEX = "start_index"
END_INDEX = "end_index"
START_NS = "start_ns"
END_NS = "end_ns"
DURATION_S = "duration_s"
SAMPLES = "samples"
POSITION = "position"
REPETITION = "repetition"
MEAN = ("mean_x", "mean_y", "mean_z")
STD = ("std_x", "std_y", "std_z")

AXIS = "axis"
BIAS = "bias"
SCALE_FACTOR = "scale_factor"
BIAS_DEVIATION = "bias_deviation"
SCALE_FACTOR_DEVIATION = "scale_factor_deviation"
REPETITIONS = "repetitions"
MATRIX = ("matrix_x", "matrix_y", "matrix_z")
MATRIX_BIAS = "matrix_bias"
RESIDUAL = "residual"
GRAVITY = "gravity"
IN_RUN_BIAS = "in_run_bias"
SOURCE = "source"
METHOD = "method"
UP_MEAN = "up_mean"
DOWN_MEAN = "down_mean"
UP_SAMPLES = "up_samples"
DOWN_SAMPLES = "down_samples"

ACC = ("acc_x", "acc_y", "acc_z")
RATE = ("rate_x", "rate_y", "rate_z")
STATIC = "static"

ACCELERATION = "acceleration"
VELOCITY = "velocity"
DISTANCE = "distance"
ZERO_VELOCITY = "zero_velocity"
VELOCITY_UNCORRECTED = "velocity_uncorrected"
VELOCITY_STD = "velocity_std"
DISTANCE_STD = "distance_std"
ROAD_PITCH = "road_pitch_deg"

# ---- the segments table --------------------------------------------------------------------------
SEGMENT = "segment"
START_S = "start_s"
ODOMETER_ERROR = "odometer_error"
#: Speed references with their own columns in the segments table: (topic, column prefix).
SEGMENT_REFERENCES = (
    ("/vehicle/speedometer", "speedometer"),
    ("/vehicle/obd_speed", "obd"),
    ("/gps/speed", "gps"),
)

TOPIC = "topic"
QUANTITY = "quantity"
REFERENCE = "reference"
RESOLUTION = "resolution"
ESTIMATE = "estimate"
ERROR = "error"

#: Values of the ``quantity`` column of the comparison table.
SPEED_QUANTITY = "speed"
DISTANCE_QUANTITY = "distance"
AXES = ("x", "y", "z")

# ---- the summary ---------------------------------------------------------------------------------
#: Reference topics with their own RMSE column in the summary: (topic, column name).
RMSE_COLUMNS = (
    ("/vehicle/speedometer", "rmse_speedometer"),
    ("/vehicle/obd_speed", "rmse_obd_speed"),
    ("/gps/speed", "rmse_gps_speed"),
)


def best_speed_rmse(row: Mapping[str, object]) -> tuple[str, float] | None:
    """(topic, velocity RMSE in m/s) of a summary ``row`` against the best speed reference the
    drive has (the first of :data:`imulog.schemas.topics.SPEED_PREFERENCE` with a finite RMSE);
    ``None`` when it has none. What ``imulog process`` prints and the folder view shows."""
    columns = dict(RMSE_COLUMNS)
    for topic in SPEED_PREFERENCE:
        value = row.get(columns[topic])
        if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
            return topic, float(value)
    return None


DRIVE_ID = "drive_id"
SOURCE_FILE = "source_file"
SOURCE_SHA256 = "source_sha256"
STARTED_AT = "started_at"
RATE_HZ = "rate_hz"
CALIBRATION_SOURCE = "calibration"
CORRECTION = "correction"
ALIGNED = "aligned"
ALIGN_ROLL = "align_roll_deg"
ALIGN_PITCH = "align_pitch_deg"
ALIGN_YAW = "align_yaw_deg"
ALIGN_TILT = "align_tilt_deg"
ALIGN_METHOD = "align_method"
INITIAL_SPEED = "initial_speed"
INITIAL_SPEED_SOURCE = "initial_speed_source"
BIAS_XYZ = ("bias_x", "bias_y", "bias_z")
SF_XYZ = ("scale_factor_x", "scale_factor_y", "scale_factor_z")
IN_RUN_XYZ = ("in_run_bias_x", "in_run_bias_y", "in_run_bias_z")
INS_ACC_BIAS_XYZ = ("ins_acc_bias_x", "ins_acc_bias_y", "ins_acc_bias_z")
INS_GYRO_BIAS_XYZ = ("ins_gyro_bias_x", "ins_gyro_bias_y", "ins_gyro_bias_z")
NOISE_MODEL = "noise_model"
REFUSED_STOPS = "refused_stops"
SEGMENT_COUNT = "segments"
STATIC_COUNT = "static_intervals"
STATIC_S = "static_s"
ODOMETER_DELTA = "odometer_delta"
ODOMETER_RESOLUTION = "odometer_resolution"
DISTANCE_OVER_ODOMETER = "distance_over_odometer"
DISTANCE_ERROR = "distance_error"
DISTANCE_ERROR_PERCENT = "distance_error_percent"
MAX_SPEED = "max_speed"
QUALITY = "quality"
QUALITY_REASON = "quality_reason"
NOTES = "notes"
VERSION = "imulog_version"

#: Value of the summary's ``calibration`` column for a drive without calibration (in-run bias only).
IN_RUN = "in-run"
#: ... and for a drive of which nothing was removed (no calibration and no rest).
NO_CALIBRATION = "none"

# ---- the Allan deviation (allan.parquet: imulog noise, and each calibration session) ------------
TAU = "tau"
UNIT = "unit"
SIGMA = "sigma"
SIGMA_LO = "sigma_lo"
SIGMA_HI = "sigma_hi"
TERMS = "n"
EDF = "edf"
NOISE_ALPHA = "noise_alpha"
