"""CDR (XCDR1, little endian) codec for the session's message types.

``sensor_msgs/Imu`` and ``sensor_msgs/MagneticField`` with a fixed ``frame_id`` are fixed-size records,
so they are encoded and decoded for whole arrays at once through numpy structured dtypes. The other
types are small and rare; they have one ``encode_*``/``decode_*`` pair each.

Alignment in CDR is relative to the end of the 4-byte encapsulation header.
"""

from __future__ import annotations

import struct
from functools import cache

import numpy as np

#: Encapsulation header of little-endian plain CDR.
CDR_LE = b"\x00\x01\x00\x00"
_HEADER_FIXED = 12  # sec, nanosec, string length


def _pad_to(offset: int, align: int) -> int:
    return (-offset) % align


def header_size(frame_id: bytes) -> int:
    """Bytes of ``std_msgs/Header`` (after the encapsulation) up to the next 8-byte boundary."""
    end = _HEADER_FIXED + len(frame_id) + 1
    return end + _pad_to(end, 8)


def _header_fields(frame_id: bytes) -> list[tuple]:
    pad = header_size(frame_id) - _HEADER_FIXED - len(frame_id) - 1
    fields: list[tuple] = [
        ("encapsulation", "u1", (4,)),
        ("sec", "<i4"),
        ("nanosec", "<u4"),
        ("frame_id_length", "<u4"),
        ("frame_id", f"S{len(frame_id) + 1}"),
    ]
    if pad:
        fields.append(("header_pad", f"V{pad}"))
    return fields


@cache
def imu_dtype(frame_id: bytes) -> np.dtype:
    """Packed structured dtype of one ``sensor_msgs/Imu`` CDR payload with this ``frame_id``."""
    return np.dtype(
        _header_fields(frame_id)
        + [
            ("orientation", "<f8", (4,)),
            ("orientation_covariance", "<f8", (9,)),
            ("angular_velocity", "<f8", (3,)),
            ("angular_velocity_covariance", "<f8", (9,)),
            ("linear_acceleration", "<f8", (3,)),
            ("linear_acceleration_covariance", "<f8", (9,)),
        ]
    )


@cache
def mag_dtype(frame_id: bytes) -> np.dtype:
    """Packed structured dtype of one ``sensor_msgs/MagneticField`` CDR payload."""
    return np.dtype(
        _header_fields(frame_id)
        + [("magnetic_field", "<f8", (3,)), ("magnetic_field_covariance", "<f8", (9,))]
    )


def _fill_header(rows: np.ndarray, stamp_ns: np.ndarray, frame_id: bytes) -> None:
    rows["encapsulation"] = np.frombuffer(CDR_LE, dtype=np.uint8)
    sec, nanosec = np.divmod(stamp_ns, 1_000_000_000)
    rows["sec"] = sec
    rows["nanosec"] = nanosec
    rows["frame_id_length"] = len(frame_id) + 1
    rows["frame_id"] = frame_id


def stamp_from_rows(rows: np.ndarray) -> np.ndarray:
    """int64 ns from the ``sec``/``nanosec`` fields of decoded rows."""
    return rows["sec"].astype(np.int64) * 1_000_000_000 + rows["nanosec"].astype(np.int64)


def encode_imu(
    stamp_ns: np.ndarray, specific_force: np.ndarray, angular_rate: np.ndarray, frame_id: bytes
) -> np.ndarray:
    """Encode n IMU frames; returns a structured array whose rows are the CDR payloads.

    ``specific_force`` (n, 3) m/s^2 goes to ``linear_acceleration``, ``angular_rate`` (n, 3) rad/s to
    ``angular_velocity``; ``orientation_covariance[0] = -1`` (no orientation, REP 145).
    """
    rows = np.zeros(len(stamp_ns), dtype=imu_dtype(frame_id))
    _fill_header(rows, stamp_ns, frame_id)
    rows["orientation"][:, 3] = 1.0
    rows["orientation_covariance"][:, 0] = -1.0
    rows["angular_velocity"] = angular_rate
    rows["linear_acceleration"] = specific_force
    return rows


def encode_mag(stamp_ns: np.ndarray, magnetic_field: np.ndarray, frame_id: bytes) -> np.ndarray:
    """Encode n magnetometer frames (tesla); returns structured rows as :func:`encode_imu`."""
    rows = np.zeros(len(stamp_ns), dtype=mag_dtype(frame_id))
    _fill_header(rows, stamp_ns, frame_id)
    rows["magnetic_field"] = magnetic_field
    return rows


class _Builder:
    """Appends CDR primitives with alignment relative to the encapsulation header."""

    def __init__(self) -> None:
        self.buf = bytearray(CDR_LE)

    def _align(self, size: int) -> None:
        self.buf += b"\x00" * _pad_to(len(self.buf) - 4, size)

    def put(self, fmt: str, *values: object) -> None:
        self._align(struct.calcsize(fmt[-1]))
        self.buf += struct.pack("<" + fmt, *values)

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self.put("I", len(data))
        self.buf += data

    def octets(self, data: bytes) -> None:
        self.put("I", len(data))
        self.buf += data

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.put("iI", sec, nanosec)
        self.string(frame_id)


class _Parser:
    """Reads CDR primitives written by :class:`_Builder`."""

    def __init__(self, data: bytes) -> None:
        if data[:2] != CDR_LE[:2]:
            raise ValueError("not little-endian CDR")
        self.data = memoryview(data)
        self.pos = 4

    def get(self, fmt: str) -> tuple:
        size = struct.calcsize(fmt[-1])
        self.pos += _pad_to(self.pos - 4, size)
        values = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += struct.calcsize("<" + fmt)
        return values

    def octets(self) -> bytes:
        (n,) = self.get("I")
        out = bytes(self.data[self.pos : self.pos + n])
        if len(out) != n:
            raise ValueError("truncated sequence")
        self.pos += n
        return out

    def string(self) -> str:
        return self.octets().rstrip(b"\x00").decode()

    def header(self) -> int:
        sec, nanosec = self.get("iI")
        self.string()
        return sec * 1_000_000_000 + nanosec


def encode_reading(
    stamp_ns: int, frame_id: str, value: float, resolution: float, source: str
) -> bytes:
    """``imulog_msgs/SpeedReading`` (value m/s) or ``DistanceReading`` (value m): same layout."""
    b = _Builder()
    b.header(stamp_ns, frame_id)
    b.put("dd", value, resolution)
    b.string(source)
    return bytes(b.buf)


def decode_reading(data: bytes) -> tuple[int, float, float, str]:
    """Inverse of :func:`encode_reading`: ``(stamp_ns, value, resolution, source)``."""
    p = _Parser(data)
    stamp = p.header()
    value, resolution = p.get("dd")
    return stamp, value, resolution, p.string()


def encode_event(stamp_ns: int, frame_id: str, kind: str, label: str, text: str) -> bytes:
    """``imulog_msgs/Event``."""
    b = _Builder()
    b.header(stamp_ns, frame_id)
    for s in (kind, label, text):
        b.string(s)
    return bytes(b.buf)


def decode_event(data: bytes) -> tuple[int, str, str, str]:
    """Inverse of :func:`encode_event`: ``(stamp_ns, kind, label, text)``."""
    p = _Parser(data)
    return p.header(), p.string(), p.string(), p.string()


def encode_raw_bytes(stamp_ns: int, frame_id: str, port: str, data: bytes) -> bytes:
    """``imulog_msgs/RawBytes``."""
    b = _Builder()
    b.header(stamp_ns, frame_id)
    b.string(port)
    b.octets(data)
    return bytes(b.buf)


def decode_raw_bytes(data: bytes) -> tuple[int, str, bytes]:
    """Inverse of :func:`encode_raw_bytes`: ``(stamp_ns, port, data)``."""
    p = _Parser(data)
    return p.header(), p.string(), p.octets()
