"""Readings of the reference sources, in SI units, and what a source counts."""

from __future__ import annotations

from dataclasses import dataclass

from imulog.schemas import topics
from imulog.schemas.units import mps_to_kmh


@dataclass(frozen=True)
class Reading:
    """A speed or distance reading of a reference, as it is written: one
    ``imulog_msgs/SpeedReading`` (speed topics) or ``imulog_msgs/DistanceReading``
    (``/vehicle/odometer``) on ``topic``.

    Every source makes them: the OBD client, the NMEA parser, the keyboard (what the operator
    reads off the speedometer and the odometer).
    """

    topic: str
    """The topic it is written to: one of ``topics.SPEED_TOPICS`` or ``topics.DISTANCE_TOPICS``."""
    stamp_ns: int
    """Sample time (ns since Unix epoch, UTC, host clock): when the value held. The receive time,
    or the source's own time of the reading where it has a plausible one (a GPS fix time); the
    recorder puts it on the IMU stamps' clock when it writes it (``header.stamp``)."""
    value: float
    """m/s on a speed topic, m on a distance topic."""
    resolution: float
    """Quantisation step of the source, in the unit of ``value``: 1 km/h for OBD speed, 100 m
    for the OBD odometer, the last digit for NMEA, whole km/h and 0.1 km typed."""
    source: str
    """Where the reading came from: ``"obd"``, ``"gps"``, ``"keyboard"``."""
    host_ns: int
    """Host receive time (ns since Unix epoch, UTC) of the reply or sentence (``log_time``); for
    a typed reading the moment its first key was pressed."""

    @property
    def is_speed(self) -> bool:
        """A speed reading (m/s), else a distance reading (m)."""
        return self.topic in topics.SPEED_TOPICS

    def describe(self) -> str:
        """``speedometer 57 km/h``, ``odometer 12345.6 km``: the reading in the car's units."""
        name = self.topic.rsplit("/", 1)[-1]
        if self.is_speed:
            return f"{name} {mps_to_kmh(self.value):.6g} km/h"
        return f"{name} {self.value / 1000.0:.1f} km"


@dataclass
class ReferenceStats:
    """Counters of a reference source.

    ``readings``: readings emitted; ``replies``: replies or sentences that were checked and parsed;
    ``checksum_errors``; ``rejected``: replies or sentences that did not decode; ``no_data``: the
    source answered but had no value (OBD ``NO DATA``, GPS status V or mode N); ``errors``: OBD
    error replies (``?``, ``STOPPED``, ``UNABLE TO CONNECT``, ``CAN ERROR``, ``BUFFER FULL``, ...);
    ``timeouts``; ``skipped_bytes``: bytes thrown away outside replies or sentences.
    """

    readings: int = 0
    replies: int = 0
    checksum_errors: int = 0
    rejected: int = 0
    no_data: int = 0
    errors: int = 0
    timeouts: int = 0
    skipped_bytes: int = 0
