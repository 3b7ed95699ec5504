"""Device drivers: byte-stream parsers that turn what a port delivers into :class:`ImuSample`.

``PARSERS[name](**options)`` builds a parser; the recording loop feeds it. Names and options:

- ``witmotion``: :class:`WitmotionParser` (``mag_scale_t``: tesla per count, default 1e-7).
- ``vectornav``: :class:`VectornavParser` (``accept_unchecked``: accept ``*XX``, default False).
- ``imucsv``: :class:`ImuCsvParser` (the ``$IMU`` line format of docs/imucsv.md).
- ``csv``: :class:`CsvParser` (``columns="t_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6"``, required;
  ``delimiter``, ``acc_scale``, ``gyro_scale``, ``mag_scale``).
- ``motionnode``: :class:`MotionNodeParser` (``node_id``), fed with the Sensor-stream TCP bytes.

:func:`make_parser` builds one from a name and an option string ``"key=value;key=value"`` (for a
command line), e.g. ``make_parser("csv", "columns=t_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6;gyro_scale=
0.0174533")``.
"""

from __future__ import annotations

from collections.abc import Callable

from imulog.schemas.errors import InputError

from .base import ImuSample, Parser, ParserStats
from .imucsv import CsvParser, ImuCsvParser, encode_imucsv
from .motionnode import MotionNodeParser, encode_motionnode, encode_motionnode_description
from .vectornav import VectornavParser, encode_vectornav_imu, encode_vectornav_ymr
from .witmotion import WitmotionParser, encode_witmotion

PARSERS: dict[str, Callable[..., Parser]] = {
    "witmotion": WitmotionParser,
    "vectornav": VectornavParser,
    "imucsv": ImuCsvParser,
    "csv": CsvParser,
    "motionnode": MotionNodeParser,
}

_OPTION_TYPES: dict[str, type] = {
    "mag_scale_t": float,
    "accept_unchecked": bool,
    "columns": str,
    "delimiter": str,
    "acc_scale": float,
    "gyro_scale": float,
    "mag_scale": float,
    "node_id": int,
    "max_len": int,
}


def make_parser(name: str, options: str = "") -> Parser:
    """Build the parser ``name`` with options ``"key=value;key=value"``.

    Raises:
        InputError: an unknown protocol, an unknown option or a value that does not convert.
    """
    if name not in PARSERS:
        raise InputError("protocol", f"unknown protocol {name!r} (known: {', '.join(PARSERS)})")
    kwargs = parse_options(name, options)
    try:
        return PARSERS[name](**kwargs)
    except TypeError as err:
        raise InputError(f"{name} options", str(err)) from None
    except ValueError as err:
        raise InputError(f"{name} options", str(err)) from None


def parse_options(name: str, options: str) -> dict[str, object]:
    """The keyword arguments of parser ``name`` in ``"key=value;key=value"``.

    Raises:
        InputError: an unknown option or a value that does not convert.
    """
    kwargs: dict[str, object] = {}
    for item in (p.strip() for p in options.split(";") if p.strip()):
        key, sep, value = item.partition("=")
        key = key.strip()
        typ = _OPTION_TYPES.get(key)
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


__all__ = [
    "PARSERS",
    "CsvParser",
    "ImuCsvParser",
    "ImuSample",
    "MotionNodeParser",
    "Parser",
    "ParserStats",
    "VectornavParser",
    "WitmotionParser",
    "encode_imucsv",
    "encode_motionnode",
    "encode_motionnode_description",
    "encode_vectornav_imu",
    "encode_vectornav_ymr",
    "encode_witmotion",
    "make_parser",
    "parse_options",
]
