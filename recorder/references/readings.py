"""Readings of the reference sources, in SI units, and what a source counts."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SpeedSample:
    """A speed reading (``imulog_msgs/SpeedReading``)."""

    host_ns: int
    """Host receive time (ns since Unix epoch, UTC) of the reply or sentence."""
    speed_mps: float
    """m/s."""
    resolution_mps: float
    """Quantisation step of the source (m/s): 1 km/h for OBD, the last digit for NMEA."""
    source: str = ""
    """Where the reading came from: ``"obd"``, ``"gps"``."""
    device_time_ns: int | None = None
    """The source's own time of the reading (GPS fix time, UTC), if it has one."""


@dataclass(frozen=True)
class DistanceSample:
    """A distance (odometer) reading (``imulog_msgs/DistanceReading``)."""

    host_ns: int
    """Host receive time (ns since Unix epoch, UTC) of the reply."""
    distance_m: float
    """m."""
    resolution_m: float
    """Quantisation step (m): 100 m for OBD PID 0xA6."""
    source: str = ""


@dataclass
class ReferenceStats:
    """Counters of a reference source.

    ``readings``: samples emitted; ``replies``: replies or sentences that were checked and parsed;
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
