"""Reference sources: the car's speed and distance from an ELM327 OBD-II adapter or a GPS.

Like the IMU drivers they are sans-I/O: the recording loop owns the port, feeds the bytes and
writes the :class:`Reading` objects they return (SI units, each naming its topic).
"""

from .elm327 import Elm327Client, Elm327Emulator
from .nmea import NmeaSpeedParser, encode_rmc, encode_vtg
from .readings import Reading, ReferenceStats

__all__ = [
    "Elm327Client",
    "Elm327Emulator",
    "NmeaSpeedParser",
    "Reading",
    "ReferenceStats",
    "encode_rmc",
    "encode_vtg",
]
