"""imulog.schemas: the session file format.

One session is one MCAP file (profile ``ros2``, ``cdr`` messages, ``ros2msg`` schemas, zstd chunks,
full indexes). Inside imulog everything is SI: m/s^2, rad/s, m/s, m, T; times are int64 ns since the
Unix epoch (UTC). ``header.stamp`` is the sample time, ``publish_time`` equals it and ``log_time`` is
the host receive time.
"""

import importlib
from typing import Any

#: Public name -> the module that defines it. Loaded on first use (PEP 562), so that importing a
#: light submodule (``imulog.schemas.errors``, say) does not load numpy and mcap.
_EXPORTS = {
    "gravity": "earth",
    "ImulogError": "errors",
    "SessionFileError": "errors",
    "read_session": "reader",
    **dict.fromkeys(
        (
            "DistanceReadings",
            "Events",
            "ImuFrames",
            "MagFrames",
            "RawByteBlocks",
            "ReadLoss",
            "Session",
            "SessionMetadata",
            "SpeedReadings",
        ),
        "session",
    ),
    "SessionWriter": "writer",
    "write_session": "writer",
}


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)


__all__ = [
    "DistanceReadings",
    "Events",
    "ImuFrames",
    "ImulogError",
    "MagFrames",
    "RawByteBlocks",
    "ReadLoss",
    "Session",
    "SessionFileError",
    "SessionMetadata",
    "SessionWriter",
    "SpeedReadings",
    "gravity",
    "read_session",
    "write_session",
]
