"""CSV logs -> a session, driven by a small TOML mapping file (``imulog import csv``).

The importer is a source of sessions, like the recorder: it reads the CSV files a mapping names
(:mod:`.csv_mapping`, :mod:`.csv_reading`), converts units to SI, rotates the sensor axes into the
vehicle frame (x forward, y left, z up) when the mapping says how the sensor sits, and returns a
:class:`~imulog.schemas.session.Session`. Nothing is resampled: the IMU keeps its own timestamps
and rate, every reference keeps its own.

Errors: a bad mapping file or CSV raises :class:`~imulog.schemas.errors.InputError` whose message is
one line naming the file, the line and (for a CSV) the column.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from imulog.recorder.offline.csv_mapping import Mapping, load_mapping
from imulog.recorder.offline.csv_reading import CsvFileMissingError, match_stamps, read_stream
from imulog.schemas.errors import InputError
from imulog.schemas.session import (
    DistanceReadings,
    ImuFrames,
    MagFrames,
    Session,
    SessionMetadata,
    SpeedReadings,
)
from imulog.schemas.version import imulog_version


def _iso(ns: int) -> str:
    dt = datetime.fromtimestamp(ns // 1_000_000_000, tz=UTC)
    return dt.strftime("%Y-%m-%dT%H:%M:%S") + f".{(ns % 1_000_000_000) // 1_000_000:03d}Z"


def _merge_imu(mapping: Mapping, notes: list[str]) -> ImuFrames:
    acc = read_stream(mapping.accel)
    if (
        mapping.gyro.file == mapping.accel.file
        and mapping.gyro.time == mapping.accel.time
        and mapping.gyro.where == mapping.accel.where
    ):
        gyr = read_stream(mapping.gyro)
        if not np.array_equal(acc.rows, gyr.rows):
            ia, ig = match_stamps(acc.stamp_ns, gyr.stamp_ns)
        else:
            ia = ig = np.arange(len(acc.stamp_ns))
    else:
        gyr = read_stream(mapping.gyro)
        ia, ig = match_stamps(acc.stamp_ns, gyr.stamp_ns, mapping.match_tolerance_ns)
        if not len(ia):
            raise InputError(
                str(mapping.path),
                f"[imu] no accelerometer stamp in "
                f"{mapping.accel.file.name} matches a gyro stamp in "
                f"{mapping.gyro.file.name} (set match_tolerance_s)",
            )
        lost_a, lost_g = len(acc.stamp_ns) - len(ia), len(gyr.stamp_ns) - len(ig)
        if lost_a or lost_g:
            notes.append(
                f"accelerometer and gyro merged by timestamp (tolerance "
                f"{mapping.match_tolerance_ns / 1e9:g} s): dropped {lost_a} accelerometer "
                f"and {lost_g} gyro samples without a partner"
            )
        if len(ia) < 0.5 * min(len(acc.stamp_ns), len(gyr.stamp_ns)):
            raise InputError(
                str(mapping.path),
                f"[imu] only {len(ia)} of {len(acc.stamp_ns)} "
                f"accelerometer stamps match a gyro stamp: the "
                f"files do not share timestamps (set "
                f"match_tolerance_s)",
            )
        shift = np.abs(gyr.stamp_ns[ig] - acc.stamp_ns[ia]).max() if len(ia) else 0
        if shift:
            notes.append(
                f"gyro stamps differ from the accelerometer's by up to {shift / 1e3:.1f} "
                f"us; the accelerometer's stamps are kept"
            )
    R = mapping.rotation
    if len(ia) < 2:
        raise InputError(
            str(mapping.path), f"[imu] only {len(ia)} IMU sample(s): a session needs at least 2"
        )
    return ImuFrames(acc.stamp_ns[ia], acc.values[ia] @ R.T, gyr.values[ig] @ R.T)


def import_mapping(mapping: Mapping) -> Session:
    """The session described by a mapping: IMU (accelerometer and gyro merged by timestamp),
    magnetometer, speed and distance references, and the metadata.

    Raises:
        InputError: a CSV that is missing, malformed, or does not fit the mapping.
    """
    notes: list[str] = []
    imu = _merge_imu(mapping, notes)
    mag = MagFrames.empty()
    if mapping.mag is not None:
        m = read_stream(mapping.mag)
        mag = MagFrames(m.stamp_ns, m.values @ mapping.mag_rotation.T)  # type: ignore[union-attr]
    speed: dict[str, SpeedReadings] = {}
    for ref in mapping.speed:
        r = read_stream(ref.stream)
        speed[ref.topic] = SpeedReadings(r.stamp_ns, r.values[:, 0], ref.resolution, ref.source)
    distance: dict[str, DistanceReadings] = {}
    for ref in mapping.distance:
        r = read_stream(ref.stream)
        distance[ref.topic] = DistanceReadings(
            r.stamp_ns, r.values[:, 0], ref.resolution, ref.source
        )
    return Session(_metadata(mapping, imu, notes), imu, mag, speed, distance)


def _metadata(mapping: Mapping, imu: ImuFrames, notes: list[str]) -> SessionMetadata:
    """The session's metadata: the mapping's [session] table, the IMU's median rate (Hz) and
    start (UTC, when the mapping gives utc_offset_s), and the notes: the mapping's own, its
    attribution, where it was imported from, then ``notes`` and what the mapping did to the
    stamps and axes."""
    s = mapping.metadata
    if not mapping.accel.time.utc_known:
        notes.append("the mapping gives no utc_offset_s: stamps are the log's own clock, not UTC")
    if not np.allclose(mapping.rotation, np.eye(3)):
        notes.append(
            "axes rotated from the sensor frame to the vehicle frame (x forward, y left, "
            "z up) by the mapping: R = "
            + np.array2string(mapping.rotation, precision=4, separator=", ").replace("\n", "")
        )
    attribution = []
    if s.get("source"):
        attribution.append(f"source: {s['source']}")
    licence = s.get("licence", s.get("license"))
    if licence:
        attribution.append(f"licence: {licence}")
    text = [str(s["notes"]).strip()] if s.get("notes") else []
    text += attribution + [f"imported with imulog import csv from {mapping.path.name}"] + notes
    dt = np.diff(imu.stamp_ns)
    return SessionMetadata(
        kind=s.get("kind", "drive"),
        vehicle=str(s.get("vehicle", "")),
        sensor=str(s.get("sensor", "")),
        protocol=str(s.get("protocol", "csv")),
        rate_hz=float(1e9 / np.median(dt)) if len(dt) else None,
        latitude_deg=float(s["latitude_deg"]) if "latitude_deg" in s else None,
        height_m=float(s["height_m"]) if "height_m" in s else None,
        started_at=str(
            s.get("started_at")
            or (_iso(int(imu.stamp_ns[0])) if mapping.accel.time.utc_known else "")
        ),
        imulog_version=imulog_version(),
        notes="; ".join(text),
        extra={
            k: str(v)
            for k, v in (("attribution.source", s.get("source")), ("attribution.licence", licence))
            if v
        },
    )


def import_csv(mapping_path: str | Path, data_dir: str | Path | None = None) -> Session:
    """Read the mapping file ``mapping_path`` and the CSV files it names into a session.

    Raises:
        InputError: the mapping or a CSV file is bad; a CSV file not found says where it was
            looked for and, without ``data_dir``, that ``--data-dir`` says where they are.
    """
    mapping = load_mapping(mapping_path, data_dir)
    try:
        return import_mapping(mapping)
    except CsvFileMissingError as err:
        if data_dir is not None:
            raise
        raise InputError(
            err.where,
            f"{err.reason}: the mapping's paths are relative to its own "
            f"folder; give --data-dir FOLDER if the CSV files are "
            f"elsewhere",
        ) from None
