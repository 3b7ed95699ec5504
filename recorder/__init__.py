"""imulog.recorder: recording an IMU (and the car's speed) to a session file, and the tools around it.

The live loop is the top level: :func:`record` runs one session of ``imulog record``
(:class:`RecordConfig` in, :class:`RecordResult` out). Its modules, each one job:

- :mod:`.recording`: :class:`Recorder`, the threads (a reader per port, the writer, the caller's
  wait loop), the queue between them, signals, the status line;
- :mod:`.sink`: :class:`SessionSink`, the items the readers queue written to the session file,
  without threads (IMU batches, raw-byte blocks, readings, gaps, the calibration guide);
- :mod:`.ports` and :mod:`.obd`: the reader threads that own the ports (reopened when they
  vanish); :mod:`.stamping`: sample stamps; :mod:`.annotations`: what the operator types;
  :mod:`.calibration_guide`: the six-position calibration; :mod:`.status`: the console;
  :mod:`.outputs`: the checks and atomic write of an output file.

Subpackages:

- :mod:`.drivers`: sans-I/O byte-stream parsers of the IMUs, one per protocol
  (:func:`make_parser`), and their encoders;
- :mod:`.references`: the speed and distance references (ELM327 OBD-II, NMEA GPS), sans-I/O too,
  and the one :class:`Reading` type every reference source makes (the keyboard's included);
- :mod:`.offline`: what turns files into session files without a port (CSV import, reparse,
  recovery);
- :mod:`.simulation`: simulated sessions with known truth, and the device emulators (not
  imported here: it loads the simulator's numerics; ``import imulog.recorder.simulation``).

Units are SI (m/s^2, rad/s, T, m/s, m); times are int64 ns since the Unix epoch (UTC).
"""

import importlib
from typing import Any

#: Public name -> the module that defines it. Loaded on first use (PEP 562, as in
#: :mod:`imulog.schemas`), so that importing one light module (a driver, say) does not load the
#: recording loop, numpy, mcap and pyserial.
_EXPORTS = {
    "make_parser": "drivers",
    **dict.fromkeys(
        ("CalibrationOptions", "RecordConfig", "Recorder", "RecordResult", "record"), "recording"
    ),
    "Reading": "references",
    "SessionSink": "sink",
}


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)


__all__ = [
    "CalibrationOptions",
    "Reading",
    "RecordConfig",
    "RecordResult",
    "Recorder",
    "SessionSink",
    "make_parser",
    "record",
]
