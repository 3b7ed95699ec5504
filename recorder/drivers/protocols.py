"""The protocol table: one row per IMU protocol, and :func:`make_parser`.

A row says everything the rest of imulog needs to know about a protocol: its ``name`` (the
``--protocol`` value), the ``parser`` class, the types of its ``options`` (for ``key=value`` text),
the ``default_baud`` (bit/s, the device's factory setting), the ``transport`` (``"serial"``, or
``"tcp"`` for a stream from a network service), the ``encoder`` the device emulator uses (None:
not emulated) and the ``preamble``, the bytes a device sends before its first frame on every
connection (MotionNode's service description).

To add a protocol: write its parser (and encoder) in a module of this package, then add its row.

Protocols and options:

- ``witmotion``: :class:`WitmotionParser` (``mag_scale_t``: tesla per count, default 1e-7).
- ``vectornav``: :class:`VectornavParser` (``accept_unchecked``: accept ``*XX``, default False).
- ``imucsv``: :class:`ImuCsvParser` (the ``$IMU`` line format of docs/imucsv.md).
- ``csv``: :class:`CsvParser` (``columns="t_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6"``, required;
  ``delimiter``, ``acc_scale``, ``gyro_scale``, ``mag_scale``).
- ``motionnode``: :class:`MotionNodeParser` (``node_id``), fed with the Sensor-stream TCP bytes.

The line formats also take ``max_len`` (bytes, the longest line kept).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from imulog.schemas.errors import InputError

from .base import Parser
from .imucsv import CsvParser, ImuCsvParser, encode_imucsv
from .motionnode import MotionNodeParser, encode_motionnode, encode_motionnode_description
from .vectornav import VectornavParser, encode_vectornav_ymr
from .witmotion import WitmotionParser, encode_witmotion

Rows = Sequence[Sequence[float]]

#: Samples -> one frame (bytes) per sample, as the device sends them (for the emulator):
#: ``(stamp_ns (n,) ns since the Unix epoch, specific_force (n, 3) m/s^2, angular_rate (n, 3)
#: rad/s, magnetic_field (n, 3) T, **the protocol's keyword options) -> list[bytes]``.
Encoder = Callable[..., list[bytes]]


@dataclass(frozen=True)
class ImuProtocol:
    """One row of the protocol table (see the module docstring)."""

    name: str
    parser: Callable[..., Parser]
    default_baud: int
    transport: Literal["serial", "tcp"] = "serial"
    options: Mapping[str, type] = field(default_factory=dict)
    encoder: Encoder | None = None
    preamble: bytes = b""


def _witmotion(
    stamp_ns: Sequence[int], sf: Rows, gyro: Rows, mag: Rows, *, time: bool = False
) -> list[bytes]:
    """One run of frames per sample; ``time``: a 0x50 time frame (the sample's stamp) first."""
    rows = zip(stamp_ns, sf, gyro, mag, strict=True)
    return [encode_witmotion(f, w, m, time_ns=t if time else None) for t, f, w, m in rows]


def _vectornav(
    stamp_ns: Sequence[int], sf: Rows, gyro: Rows, mag: Rows, *, checksum: str = "xor"
) -> list[bytes]:
    """One ``$VNYMR`` per sample (yaw, pitch, roll 0); ``checksum``: ``xor``, ``crc`` or ``none``."""
    rows = zip(sf, gyro, mag, strict=True)
    return [encode_vectornav_ymr((0.0, 0.0, 0.0), m, f, w, checksum=checksum) for f, w, m in rows]


def _imucsv(stamp_ns: Sequence[int], sf: Rows, gyro: Rows, mag: Rows) -> list[bytes]:
    """One ``$IMU`` line per sample: ``seq`` from 0, ``t_us`` since the first sample."""
    t0 = stamp_ns[0] if stamp_ns else 0
    rows = zip(stamp_ns, sf, gyro, mag, strict=True)
    return [encode_imucsv(i, (t - t0) // 1000, f, w, m) for i, (t, f, w, m) in enumerate(rows)]


def _motionnode(
    stamp_ns: Sequence[int], sf: Rows, gyro: Rows, mag: Rows, *, node_id: int = 1
) -> list[bytes]:
    """One Sensor message per sample, from node ``node_id``."""
    rows = zip(sf, gyro, mag, strict=True)
    return [encode_motionnode([(node_id, f, w, m)]) for f, w, m in rows]


#: The protocols by name, in the order the command line lists them.
PROTOCOLS: dict[str, ImuProtocol] = {
    row.name: row
    for row in (
        ImuProtocol(
            "witmotion",
            WitmotionParser,
            9600,
            options={"mag_scale_t": float},
            encoder=_witmotion,
        ),
        ImuProtocol(
            "vectornav",
            VectornavParser,
            115200,
            options={"accept_unchecked": bool, "max_len": int},
            encoder=_vectornav,
        ),
        ImuProtocol("imucsv", ImuCsvParser, 115200, options={"max_len": int}, encoder=_imucsv),
        ImuProtocol(
            "csv",
            CsvParser,
            115200,
            options={
                "columns": str,
                "delimiter": str,
                "acc_scale": float,
                "gyro_scale": float,
                "mag_scale": float,
                "max_len": int,
            },
        ),
        ImuProtocol(
            "motionnode",
            MotionNodeParser,
            115200,  # what pyserial is given for the socket://, which has no baud rate
            transport="tcp",
            options={"node_id": int},
            encoder=_motionnode,
            preamble=encode_motionnode_description(),
        ),
    )
}

#: The protocols the device emulator streams (those with an encoder), in table order.
EMULATED = tuple(name for name, row in PROTOCOLS.items() if row.encoder is not None)


def protocol(name: str) -> ImuProtocol:
    """The row of protocol ``name``.

    Raises:
        InputError: an unknown protocol.
    """
    row = PROTOCOLS.get(name)
    if row is None:
        raise InputError("protocol", f"unknown protocol {name!r} (known: {', '.join(PROTOCOLS)})")
    return row


def make_parser(name: str, options: str | Mapping[str, object] = "") -> Parser:
    """A new parser for protocol ``name``.

    Args:
        name: a key of :data:`PROTOCOLS`.
        options: ``"key=value;key=value"`` text (a command line's; converted by the row's option
            types, see :func:`parse_options`), or the parser's keyword arguments.

    Raises:
        InputError: an unknown protocol, an unknown option or a value the parser refuses.
    """
    row = protocol(name)
    kwargs = parse_options(name, options) if isinstance(options, str) else dict(options)
    try:
        return row.parser(**kwargs)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name} options", str(err)) from None


def parse_options(name: str, options: str) -> dict[str, object]:
    """The keyword arguments of protocol ``name``'s parser in ``"key=value;key=value"``.

    Raises:
        InputError: an unknown protocol, an unknown option or a value that does not convert.
    """
    types = protocol(name).options
    kwargs: dict[str, object] = {}
    for item in (p.strip() for p in options.split(";") if p.strip()):
        key, sep, value = item.partition("=")
        key = key.strip()
        typ = types.get(key)
        if not sep or typ is None:
            raise InputError(f"{name} options", f"unknown option {item!r}")
        try:
            if typ is bool:
                if value.strip().lower() not in ("1", "0", "true", "false", "yes", "no"):
                    raise ValueError(value)
                kwargs[key] = value.strip().lower() in ("1", "true", "yes")
            else:
                kwargs[key] = typ(value.strip())
        except ValueError:
            reason = f"{key}: {value!r} is not a {typ.__name__}"
            raise InputError(f"{name} options", reason) from None
    return kwargs
