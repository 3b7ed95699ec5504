"""The ``/events`` vocabulary: the kinds of event, their labels, and the texts that carry fields.

An event is a stamp, a kind, a label and a text (:class:`imulog.schemas.session.Events`):

============  =====================================  ==============================================
kind          label                                  text
============  =====================================  ==============================================
``phase``     ``static``, ``accelerate``,            empty
              ``cruise``, ``brake``
``position``  ``x_up`` ... ``z_down``: a             ``rep=N`` (the guided calibration), ``rep=N
              calibration hold starts                end=<ns>`` (the simulator: the stamp of the
                                                     hold's last sample)
``position``  ``moving``: the hold ends              ``rep=N``, ``rep=N interrupted`` (the sensor
                                                     moved before the hold was over), or empty
``note``      free (empty when typed)                free
``gap``       ``disconnect``: a port was lost        ``port=P gap=S s`` (S: seconds until its data
                                                     came again), ``port=P gap=S s (not back before
                                                     the end)``
``gap``       ``overflow``: reads were dropped       ``N reads dropped: the writer fell behind``
============  =====================================  ==============================================

The ``*_text`` functions write the texts and the ``parse_*`` functions read them back; a reader
is lenient where texts may come from elsewhere (``rep = 3`` is read as ``rep=3``).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import NamedTuple

# ---- kinds and labels ------------------------------------------------------------------------
PHASE_KIND = "phase"
POSITION_KIND = "position"
NOTE_KIND = "note"
GAP_KIND = "gap"

#: Labels of ``phase`` events: the phases of a drive.
STATIC_PHASE = "static"
ACCELERATE_PHASE = "accelerate"
CRUISE_PHASE = "cruise"
BRAKE_PHASE = "brake"

#: Labels of ``position`` events that start a hold: the six calibration positions, each axis
#: pointing up then down, x then y then z (the order of a repetition). An axis pointing up reads
#: +g of specific force.
POSITIONS = ("x_up", "x_down", "y_up", "y_down", "z_up", "z_down")
#: Label of the ``position`` event that ends a hold.
MOVING = "moving"

#: Labels of ``gap`` events.
DISCONNECT = "disconnect"
OVERFLOW = "overflow"

_AXES = "xyz"


def position_axis(position: str) -> tuple[int, float]:
    """(axis index, sign of the gravity reading on it) of a position: ``y_down`` -> (1, -1.0).

    Raises:
        ValueError: ``position`` is not one of :data:`POSITIONS`.
    """
    if position not in POSITIONS:
        raise ValueError(f"position must be one of {', '.join(POSITIONS)}, got {position!r}")
    axis, _, direction = position.partition("_")
    return _AXES.index(axis), 1.0 if direction == "up" else -1.0


# ---- position texts: rep=N [end=<ns>] [interrupted] -------------------------------------------
_REP = re.compile(r"\brep\s*=\s*(\d+)")
#: ``end=<ns since the Unix epoch>``: a calibration hold's last sample.
_END = re.compile(r"\bend=(\d{16,20})\b")
_INTERRUPTED = "interrupted"


class Hold(NamedTuple):
    """The fields of a ``position`` event's text: the repetition, the stamp (ns) of the hold's
    last sample, whether the hold was cut short; ``None`` where the text does not say."""

    rep: int | None
    end_ns: int | None = None
    interrupted: bool = False


def hold_text(rep: int, end_ns: int | None = None, interrupted: bool = False) -> str:
    """The text of a ``position`` event: ``rep=N``, then ``end=<ns>`` and ``interrupted`` when
    given."""
    return " ".join(
        [f"rep={rep}"]
        + ([f"end={end_ns}"] if end_ns is not None else [])
        + ([_INTERRUPTED] if interrupted else [])
    )


def parse_hold(text: str) -> Hold:
    """The fields of :func:`hold_text` found anywhere in ``text`` (``rep = N`` with spaces too)."""
    rep, end = _REP.search(text), _END.search(text)
    return Hold(
        int(rep.group(1)) if rep else None,
        int(end.group(1)) if end else None,
        _INTERRUPTED in text.split(),
    )


def replace_hold_end(text: str, new: str | Callable[[int], str]) -> str:
    """``text`` with its ``end=<ns>`` replaced by ``new`` (e.g. the time from the start), or by
    what ``new`` makes of the end (ns)."""
    if callable(new):
        return _END.sub(lambda m: new(int(m.group(1))), text)
    return _END.sub(new, text)


# ---- gap texts ---------------------------------------------------------------------------------
_NOT_BACK = " (not back before the end)"
_DISCONNECT = re.compile(r"port=(?P<port>.+?) gap=(?P<gap>-?\d+(?:\.\d+)?) s(?P<rest>.*)")
_OVERFLOW = re.compile(r"(?P<dropped>\d+) reads dropped: the writer fell behind")


class Disconnect(NamedTuple):
    """The fields of a ``disconnect`` event's text: the port, the gap (s) until its data came
    again (or until the end of the recording, when ``back`` is false)."""

    port: str
    gap_s: float
    back: bool = True


def disconnect_text(port: str, gap_s: float, back: bool = True) -> str:
    """The text of a ``disconnect`` event: ``port=P gap=S s`` (S to the ms), with `` (not back
    before the end)`` when the port did not come back."""
    return f"port={port} gap={gap_s:.3f} s" + ("" if back else _NOT_BACK)


def parse_disconnect(text: str) -> Disconnect | None:
    """The fields of a :func:`disconnect_text`; ``None`` when ``text`` is not one."""
    found = _DISCONNECT.search(text)
    if found is None:
        return None
    return Disconnect(found["port"], float(found["gap"]), found["rest"] != _NOT_BACK)


def overflow_text(dropped: int) -> str:
    """The text of an ``overflow`` event: how many reads were dropped."""
    return f"{dropped} reads dropped: the writer fell behind"


def parse_overflow(text: str) -> int | None:
    """The number of reads dropped in an :func:`overflow_text`; ``None`` when it is not one."""
    found = _OVERFLOW.search(text)
    return int(found["dropped"]) if found else None
