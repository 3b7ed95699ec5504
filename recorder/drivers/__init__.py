"""Device drivers: byte-stream parsers that turn what a port delivers into :class:`ImuSample`.

The protocols are rows of :data:`PROTOCOLS` (:mod:`.protocols`: name, parser, option types,
default baud rate, transport, the emulator's encoder and preamble). :func:`make_parser` builds a
parser from a name and options, given as keyword values or as a command line's
``"key=value;key=value"`` text, e.g. ``make_parser("csv", "columns=t_us=0,ax=1,ay=2,az=3,gx=4,
gy=5,gz=6;gyro_scale=0.0174533")``; the recording loop feeds it (:mod:`.base`: the interface).
"""

from __future__ import annotations

from .base import ImuSample, Parser, ParserStats
from .imucsv import CsvParser, ImuCsvParser, encode_imucsv
from .motionnode import MotionNodeParser, encode_motionnode, encode_motionnode_description
from .protocols import EMULATED, PROTOCOLS, ImuProtocol, make_parser, parse_options, protocol
from .vectornav import VectornavParser, encode_vectornav_imu, encode_vectornav_ymr
from .witmotion import WitmotionParser, encode_witmotion

__all__ = [
    "EMULATED",
    "PROTOCOLS",
    "CsvParser",
    "ImuCsvParser",
    "ImuProtocol",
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
    "protocol",
]
