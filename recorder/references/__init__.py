"""Reference sources: the car's speed and distance from an ELM327 OBD-II adapter or a GPS.

Like the IMU drivers they are sans-I/O: the recording loop owns the port, feeds the bytes and
writes the :class:`SpeedSample` / :class:`DistanceSample` readings they return (SI units).
"""

from .elm327 import Elm327Client, Elm327Emulator
from .nmea import NmeaSpeedParser, encode_rmc, encode_vtg
from .readings import DistanceSample, ReferenceStats, SpeedSample

__all__ = [
    "DistanceSample",
    "Elm327Client",
    "Elm327Emulator",
    "NmeaSpeedParser",
    "ReferenceStats",
    "SpeedSample",
    "encode_rmc",
    "encode_vtg",
]
