"""MotionNode (GLI Interactive) Motion Service Sensor stream: parser and encoder.

The loop owns the TCP connection (Sensor service, port 32078) and feeds the received bytes. Each
message is a 4-byte big-endian length, then the payload. The first message of a connection is the
service's text description: it is skipped (:meth:`MotionNodeParser.reset` on a new connection). A
Sensor payload is repeated little-endian ``[uint32 id, n x float32]`` elements, ``n`` = 9:
accelerometer x,y,z (g), magnetometer x,y,z (uT), gyroscope x,y,z (deg/s); they leave in m/s^2,
tesla and rad/s.

With several nodes on one service, the samples of ``node_id`` are emitted (by default the first id
seen); the others are counted in ``other_nodes``.

Faults: a payload whose length is not a whole number of elements, or holding a non-finite value, is
rejected (``rejected_frames``). A length prefix above ``max_message`` cannot be a Sensor message:
the stream is out of step, and the parser drops one byte at a time (``skipped_bytes``) until a
plausible length appears (TCP does not corrupt bytes, so this only guards against a wrong port or a
bug upstream). The buffer never holds more than one message plus its prefix.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence

from imulog.schemas.units import STANDARD_GRAVITY

from .base import ImuSample, ParserStats, Vec3

N_FLOATS = 9
UT_T = 1e-6


def element_size(n_floats: int = N_FLOATS) -> int:
    """Bytes of one ``[uint32 id, n x float32]`` element."""
    return 4 + 4 * n_floats


def decode_sensor_payload(
    payload: bytes, n_floats: int = N_FLOATS
) -> list[tuple[int, Vec3, Vec3, Vec3]]:
    """Decode a Sensor payload into ``(id, specific force m/s^2, mag T, angular rate rad/s)``.

    Raises:
        ValueError: the payload is not a whole number of elements or holds a non-finite value.
    """
    size = element_size(n_floats)
    if not payload or len(payload) % size:
        raise ValueError(f"payload of {len(payload)} bytes is not a multiple of {size}")
    fmt = f"<I{n_floats}f"
    out = []
    for off in range(0, len(payload), size):
        node, *v = struct.unpack_from(fmt, payload, off)
        if not all(map(math.isfinite, v[:9])):
            raise ValueError("non-finite value")
        g, d2r = STANDARD_GRAVITY, math.pi / 180.0
        acc = (v[0] * g, v[1] * g, v[2] * g)
        mag = (v[3] * UT_T, v[4] * UT_T, v[5] * UT_T)
        gyro = (v[6] * d2r, v[7] * d2r, v[8] * d2r)
        out.append((node, acc, mag, gyro))
    return out


class MotionNodeParser:
    """Parser for the Motion Service Sensor stream (see the module docstring)."""

    name = "motionnode"

    def __init__(
        self, node_id: int | None = None, n_floats: int = N_FLOATS, max_message: int = 1 << 16
    ) -> None:
        if n_floats < 9:
            raise ValueError(f"n_floats must be >= 9 (a, m, g), got {n_floats}")
        self.node_id_option = node_id
        self.n_floats = n_floats
        self.max_message = max_message
        self.stats = ParserStats()
        self.other_nodes = 0
        self.reset()

    def reset(self) -> None:
        """Start a new connection: no partial message; its first message is the description
        again; the node is ``node_id`` or again the first seen; ``stats`` and ``other_nodes``
        kept."""
        self.buf = bytearray()
        self.seen_description = False
        self.node_id = self.node_id_option

    def feed(self, data: bytes, host_ns: int) -> list[ImuSample]:
        """Consume ``data`` (TCP bytes received at ``host_ns``); return the samples completed."""
        out: list[ImuSample] = []
        buf = self.buf
        buf += data
        pos = 0
        while len(buf) - pos >= 4:
            (length,) = struct.unpack_from(">I", buf, pos)
            limit = self.max_message if self.seen_description else 1 << 20
            if length > limit:
                self.stats.skipped_bytes += 1
                pos += 1
                continue
            if len(buf) - pos - 4 < length:
                break
            payload = bytes(buf[pos + 4 : pos + 4 + length])
            pos += 4 + length
            if not self.seen_description:
                self.seen_description = True
                continue
            try:
                elements = decode_sensor_payload(payload, self.n_floats)
            except ValueError:
                self.stats.rejected_frames += 1
                continue
            self.stats.frames += 1
            for node, acc, mag, gyro in elements:
                if self.node_id is None:
                    self.node_id = node
                if node != self.node_id:
                    self.other_nodes += 1
                    continue
                self.stats.samples += 1
                out.append(ImuSample(host_ns, acc, gyro, mag))
        del buf[:pos]
        return out


# --- encoders (for the Motion Service emulator) --------------------------------------------


def encode_message(payload: bytes) -> bytes:
    """Prefix ``payload`` with its 4-byte big-endian length."""
    return struct.pack(">I", len(payload)) + payload


def encode_motionnode_description(text: str = '<?xml version="1.0"?><service/>') -> bytes:
    """The first message of a connection: the service's text description."""
    return encode_message(text.encode("utf-8"))


def encode_motionnode(
    samples: Iterable[tuple[int, Sequence[float], Sequence[float], Sequence[float]]],
) -> bytes:
    """One Sensor message from ``(id, specific force m/s^2, angular rate rad/s, mag T)`` tuples.

    The wire carries float32 in g, deg/s and uT (a float32 has about 7 significant digits).
    """
    payload = bytearray()
    for node, acc, gyro, mag in samples:
        vals = [a / STANDARD_GRAVITY for a in acc]
        vals += [m / UT_T for m in mag]
        vals += [math.degrees(w) for w in gyro]
        payload += struct.pack(f"<I{N_FLOATS}f", node, *vals)
    return encode_message(bytes(payload))
