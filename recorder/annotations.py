"""Keyboard annotations typed while recording: speedometer and odometer readings, notes, phases.

What the operator types (one line each, Enter ends it; a phase key alone acts at once on a terminal):

=============  ==========================================  ======================================
typed          meaning                                     lands on
=============  ==========================================  ======================================
``57``         speedometer shows 57 km/h                   ``/vehicle/speedometer`` (m/s, 1 km/h)
``o 12345.6``  odometer shows 12345.6 km                   ``/vehicle/odometer`` (m, 0.1 km)
``m text``     a note                                      ``/events`` kind ``note``
``s``          phase: static (standing still)              ``/events`` kind ``phase``
``a``          phase: accelerate                           ``/events`` kind ``phase``
``c``          phase: cruise (constant speed)              ``/events`` kind ``phase``
``b``          phase: brake                                ``/events`` kind ``phase``
``?``          show this help                              -
=============  ==========================================  ======================================

Each annotation is stamped with the moment its first character was typed: a speedometer reading is
what the passenger saw when they began to type it, not when they pressed Enter.

:func:`parse_annotation` is pure (text and stamp in, annotation out); :class:`KeyboardReader` is the
thread that reads the terminal (in cbreak mode when stdin is a terminal, lines otherwise).
"""

from __future__ import annotations

import contextlib
import os
import select
import termios
import threading
import tty
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from imulog.recorder.references.readings import Reading
from imulog.schemas import topics
from imulog.schemas.errors import InputError
from imulog.schemas.events import (
    ACCELERATE_PHASE,
    BRAKE_PHASE,
    CRUISE_PHASE,
    NOTE_KIND,
    PHASE_KIND,
    STATIC_PHASE,
)
from imulog.schemas.units import MPS_PER_KMH, kmh_to_mps

#: Single keys for the phases (``/events`` kind ``phase``).
PHASE_KEYS = {"s": STATIC_PHASE, "a": ACCELERATE_PHASE, "c": CRUISE_PHASE, "b": BRAKE_PHASE}
#: Resolution of a typed speedometer reading (m/s): whole km/h.
SPEEDOMETER_RESOLUTION = MPS_PER_KMH
#: Resolution of a typed odometer reading (m): 0.1 km.
ODOMETER_RESOLUTION = 100.0
#: ``source`` of typed readings.
SOURCE = "keyboard"

HELP = (
    "keys: NUMBER=speedometer km/h  o KM=odometer  m TEXT=note  "
    "s=static a=accelerate c=cruise b=brake  ?=help"
)


@dataclass(frozen=True)
class EventMark:
    stamp_ns: int
    kind: str
    label: str
    text: str = ""

    def describe(self) -> str:
        return f"{self.kind} {self.label} {self.text}".replace("  ", " ").strip()


@dataclass(frozen=True)
class HelpRequest:
    stamp_ns: int

    def describe(self) -> str:
        return HELP


#: What a typed line means: a speedometer or odometer :class:`Reading` (``source`` ``keyboard``,
#: stamped and received when its first key was pressed), an event, or a request for help.
Annotation = Reading | EventMark | HelpRequest


def _number(text: str, what: str) -> float:
    try:
        value = float(text.replace(",", "."))
    except ValueError:
        raise InputError("keyboard", f"{what} must be a number, got {text!r}") from None
    if not value >= 0.0 or value == float("inf"):
        raise InputError("keyboard", f"{what} must be a finite number >= 0, got {text!r}")
    return value


def parse_annotation(line: str, stamp_ns: int) -> Annotation | None:
    """What the typed ``line`` means, stamped ``stamp_ns`` (UTC ns); ``None`` for an empty line.

    Raises:
        InputError: the line is not one of the forms in the module docstring.
    """
    text = line.strip()
    if not text:
        return None
    head, _, rest = text.partition(" ")
    key = head.lower()
    if key in PHASE_KEYS and not rest:
        return EventMark(stamp_ns, PHASE_KIND, PHASE_KEYS[key])
    if key == "?" and not rest:
        return HelpRequest(stamp_ns)
    if key == "m":
        if not rest.strip():
            raise InputError("keyboard", "a note needs text: m SOME TEXT")
        return EventMark(stamp_ns, NOTE_KIND, "", rest.strip())
    if key == "o":
        km = _number(rest.strip(), "odometer reading (km)")
        return Reading(
            topics.ODOMETER, stamp_ns, km * 1000.0, ODOMETER_RESOLUTION, SOURCE, stamp_ns
        )
    if key[0].isdigit() or key[0] == ".":
        if rest:
            raise InputError("keyboard", f"a speedometer reading is one number, got {text!r}")
        speed = kmh_to_mps(_number(key, "speedometer reading (km/h)"))
        return Reading(
            topics.SPEEDOMETER, stamp_ns, speed, SPEEDOMETER_RESOLUTION, SOURCE, stamp_ns
        )
    raise InputError("keyboard", f"unknown annotation {text!r} ({HELP})")


class LineEditor:
    """Turns keystrokes into annotations (pure: characters and stamps in, annotations out).

    A phase key pressed on an empty line acts at once; anything else collects until Enter.
    Backspace edits; Ctrl-U clears. :attr:`buffer` is what is typed so far (shown in the status).
    """

    def __init__(self, immediate_keys: bool = True) -> None:
        self.immediate_keys = immediate_keys
        self.buffer = ""
        self._first_ns: int | None = None

    def feed(self, chars: str, stamp_ns: int) -> Iterator[tuple[str, int]]:
        """Yield ``(line, stamp_ns)`` for each finished line in ``chars``."""
        for ch in chars:
            if ch in "\r\n":
                if self.buffer.strip():
                    yield self.buffer, self._first_ns or stamp_ns
                self.buffer, self._first_ns = "", None
            elif ch in "\x7f\b":
                self.buffer = self.buffer[:-1]
                if not self.buffer:
                    self._first_ns = None
            elif ch == "\x15":
                self.buffer, self._first_ns = "", None
            elif ch.isprintable():
                if (
                    self.immediate_keys
                    and not self.buffer
                    and (ch.lower() in PHASE_KEYS or ch == "?")
                ):
                    yield ch, stamp_ns
                    continue
                if not self.buffer:
                    if ch == " ":
                        continue
                    self._first_ns = stamp_ns
                self.buffer += ch


@contextlib.contextmanager
def cbreak(fd: int) -> Iterator[bool]:
    """Put terminal ``fd`` in cbreak mode (keys arrive one by one, no echo, Ctrl-C still works).

    Yields whether ``fd`` is a terminal; the mode is restored on exit.
    """
    if not os.isatty(fd):
        yield False
        return
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield True
    finally:
        with contextlib.suppress(termios.error):
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)


class KeyboardReader(threading.Thread):
    """Reads annotations from ``fd`` until ``stop`` is set; hands each to ``sink``.

    Typing errors go to ``on_error`` (a one-line message), never stop the recording. On a terminal
    the caller should hold :func:`cbreak` around the thread; otherwise lines are read as typed.
    """

    def __init__(
        self,
        fd: int,
        sink: Callable[[Annotation], None],
        on_error: Callable[[str], None],
        stop: threading.Event,
        clock: Callable[[], int],
        *,
        immediate_keys: bool | None = None,
    ) -> None:
        super().__init__(name="keyboard", daemon=True)
        self.fd = fd
        self.sink = sink
        self.on_error = on_error
        self.stop = stop
        self.clock = clock
        keys = os.isatty(fd) if immediate_keys is None else immediate_keys
        self.editor = LineEditor(immediate_keys=keys)

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                ready, _, _ = select.select([self.fd], [], [], 0.1)
                if not ready:
                    continue
                data = os.read(self.fd, 1024)
            except OSError:
                return  # the terminal went away: keep recording without it
            if not data:
                return  # end of input
            stamp = self.clock()
            for line, first_ns in self.editor.feed(data.decode("utf-8", "replace"), stamp):
                try:
                    annotation = parse_annotation(line, first_ns)
                except InputError as err:
                    self.on_error(str(err))
                    continue
                if annotation is not None:
                    self.sink(annotation)
