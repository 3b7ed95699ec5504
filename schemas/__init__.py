"""imulog.schemas: the session file format.

One session is one MCAP file (profile ``ros2``, ``cdr`` messages, ``ros2msg`` schemas, zstd chunks,
full indexes). Inside imulog everything is SI: m/s^2, rad/s, m/s, m, T; times are int64 ns since the
Unix epoch (UTC). ``header.stamp`` is the sample time, ``publish_time`` equals it and ``log_time`` is
the host receive time.
"""

from imulog.schemas.earth import gravity
from imulog.schemas.errors import ImulogError, SessionFileError
from imulog.schemas.reader import read_session
from imulog.schemas.session import (
    DistanceReadings,
    Events,
    ImuFrames,
    MagFrames,
    RawByteBlocks,
    ReadLoss,
    Session,
    SessionMetadata,
    SpeedReadings,
)
from imulog.schemas.writer import SessionWriter, write_session

__all__ = [
    "DistanceReadings",
    "Events",
    "ImuFrames",
    "ImulogError",
    "MagFrames",
    "RawByteBlocks",
    "ReadLoss",
    "Session",
    "SessionFileError",
    "SessionMetadata",
    "SessionWriter",
    "SpeedReadings",
    "gravity",
    "read_session",
    "write_session",
]
