"""Guided six-position calibration: tells the operator which way to turn the sensor, waits until it
is still (and in the asked orientation) before it counts, warns when it moves, and marks each hold.

The plan is ``repetitions`` rounds of the six positions ``x_up, x_down, y_up, y_down, z_up, z_down``
(an axis pointing up reads +g of specific force, DESIGN.md errata). For each position:

1. *waiting*: the operator turns the sensor. Counting starts when, over the last ``window_s``, the
   standard deviation of every accelerometer axis is below ``still_std`` (m/s^2) and the asked axis
   carries most of the measured force with the asked sign (``|f_axis| >= 0.8 |f|``).
2. *holding*: an ``/events`` record kind ``position``, label the position, text ``rep=N`` marks the
   start. If the sensor moves (the deviation rises above ``still_std``) the hold ends early: kind
   ``position`` label ``moving`` (text ``rep=N interrupted``), a warning, and the position is asked
   again. After ``hold_s`` the hold ends with kind ``position`` label ``moving`` (text ``rep=N``).

:class:`CalibrationGuide` is pure: stamps and specific force in, :class:`GuideEvent` and
:class:`GuideMessage` out. The recording loop writes the events and shows the messages.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from imulog.schemas.events import MOVING, POSITION_KIND, POSITIONS, hold_text, position_axis


def describe_position(position: str) -> str:
    axis, _, direction = position.partition("_")
    return f"+{axis.upper()} axis pointing {direction}"


@dataclass(frozen=True)
class GuideEvent:
    """An ``/events`` record to write (kind ``position``)."""

    stamp_ns: int
    kind: str
    label: str
    text: str


@dataclass(frozen=True)
class GuideMessage:
    """Something to tell the operator; ``warning`` for movement and wrong orientation."""

    stamp_ns: int
    text: str
    warning: bool = False


GuideOutput = GuideEvent | GuideMessage


class CalibrationGuide:
    """The six-position state machine (see the module docstring).

    ``hold_s`` is the hold per position (the paper: one minute), ``still_std`` the per-axis standard
    deviation (m/s^2) below which the sensor counts as still, ``window_s`` the window it is taken
    over. ``nag_s``: how often a wrong orientation that has not changed is pointed out again
    (default: never; each new orientation seen is pointed out once).
    """

    def __init__(
        self,
        repetitions: int = 5,
        hold_s: float = 60.0,
        still_std: float = 0.1,
        window_s: float = 1.0,
        nag_s: float | None = None,
    ) -> None:
        if repetitions < 1:
            raise ValueError(f"repetitions must be >= 1, got {repetitions}")
        if hold_s <= 0:
            raise ValueError(f"hold_s must be > 0, got {hold_s}")
        self.plan = [(rep, pos) for rep in range(1, repetitions + 1) for pos in POSITIONS]
        self.repetitions = repetitions
        self.hold_ns = int(hold_s * 1e9)
        self.still_std = still_std
        self.window_ns = int(window_s * 1e9)
        #: The wrong-orientation warning is said once per orientation seen (a new one, or after
        #: a hold); ``nag_s`` repeats it that often while nothing changes (None: never).
        self.nag_ns = None if nag_s is None else int(nag_s * 1e9)
        self._said: str | None = None  # the orientation the last warning named
        self.step = 0
        self.holding = False
        self.hold_start_ns = 0
        self.last_ns = 0
        self.completed: list[tuple[int, str, int, int]] = []  # (rep, position, start, end)
        self.interruptions = 0
        self._window: deque[tuple[int, np.ndarray]] = deque()
        self._sum = np.zeros(3)
        self._sum2 = np.zeros(3)
        self._last_nag = -(1 << 62)
        self._started = False

    @property
    def done(self) -> bool:
        return self.step >= len(self.plan)

    @property
    def current(self) -> tuple[int, str] | None:
        return None if self.done else self.plan[self.step]

    def start(self, stamp_ns: int) -> list[GuideOutput]:
        """The first instruction."""
        self._started = True
        return [self._ask(stamp_ns)]

    def _ask(self, stamp_ns: int) -> GuideMessage:
        rep, pos = self.plan[self.step]
        return GuideMessage(
            stamp_ns,
            (
                f"calibration {self.step % len(POSITIONS) + 1}/6, repetition {rep}/{self.repetitions}:"
                f" place the sensor with its {describe_position(pos)} and keep it still"
            ),
        )

    def status(self) -> str:
        """A short state for the status line."""
        if self.done:
            return "calibration done"
        rep, pos = self.plan[self.step]
        if self.holding:
            held = (self.last_ns - self.hold_start_ns) / 1e9
            return f"cal {pos} {rep}/{self.repetitions}: hold {held:.0f}/{self.hold_ns / 1e9:.0f} s"
        return f"cal {pos} {rep}/{self.repetitions}: waiting until still"

    # -- stillness over the window ----------------------------------------------------------------
    def _push(self, stamp_ns: int, f: np.ndarray) -> None:
        self._window.append((stamp_ns, f))
        self._sum += f
        self._sum2 += f * f
        while self._window and stamp_ns - self._window[0][0] > self.window_ns:
            _, old = self._window.popleft()
            self._sum -= old
            self._sum2 -= old * old

    def _window_state(self) -> tuple[bool, np.ndarray] | None:
        """(still, mean force) once the window is (nearly) full; None before."""
        n = len(self._window)
        if n < 3 or self._window[-1][0] - self._window[0][0] < 0.8 * self.window_ns:
            return None
        mean = self._sum / n
        var = np.maximum(self._sum2 / n - mean * mean, 0.0)
        return bool(np.all(np.sqrt(var) < self.still_std)), mean

    # -- the state machine ------------------------------------------------------------------------
    def update(self, stamp_ns: np.ndarray, specific_force: np.ndarray) -> list[GuideOutput]:
        """Feed samples: ``stamp_ns`` (n,) UTC ns, ``specific_force`` (n, 3) m/s^2."""
        out: list[GuideOutput] = []
        stamps = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
        forces = np.asarray(specific_force, dtype=np.float64).reshape(-1, 3)
        if not self._started and len(stamps):
            out += self.start(int(stamps[0]))
        for stamp, f in zip(stamps.tolist(), forces, strict=True):
            if self.done:
                break
            self.last_ns = stamp
            self._push(stamp, f)
            state = self._window_state()
            if state is None:
                continue
            still, mean = state
            if self.holding:
                self._while_holding(stamp, still, out)
            elif still:
                self._while_waiting(stamp, mean, out)
        return out

    def _while_waiting(self, stamp: int, mean: np.ndarray, out: list[GuideOutput]) -> None:
        rep, pos = self.plan[self.step]
        axis, sign = position_axis(pos)
        norm = float(np.linalg.norm(mean))
        if norm > 0 and sign * mean[axis] >= 0.8 * norm:
            self.holding = True
            self.hold_start_ns = stamp
            self._said = None
            out.append(GuideEvent(stamp, POSITION_KIND, pos, hold_text(rep)))
            out.append(
                GuideMessage(
                    stamp,
                    f"{pos} rep {rep}: still, counting {self.hold_ns / 1e9:.0f} s - do not touch",
                )
            )
        elif (seen := _orientation(mean)) != self._said or (
            self.nag_ns is not None and stamp - self._last_nag >= self.nag_ns
        ):
            self._last_nag = stamp
            self._said = seen
            out.append(
                GuideMessage(
                    stamp,
                    f"the sensor is still with its {seen}; turn it so that "
                    f"its {describe_position(pos)}",
                    warning=True,
                )
            )

    def _while_holding(self, stamp: int, still: bool, out: list[GuideOutput]) -> None:
        rep, pos = self.plan[self.step]
        if not still:
            self.holding = False
            self.interruptions += 1
            self._last_nag = stamp
            held = (stamp - self.hold_start_ns) / 1e9
            out.append(GuideEvent(stamp, POSITION_KIND, MOVING, hold_text(rep, interrupted=True)))
            out.append(
                GuideMessage(
                    stamp,
                    f"{pos} rep {rep}: the sensor moved after {held:.0f} s; hold it still again",
                    warning=True,
                )
            )
            return
        if stamp - self.hold_start_ns >= self.hold_ns:
            self.holding = False
            self.completed.append((rep, pos, self.hold_start_ns, stamp))
            out.append(GuideEvent(stamp, POSITION_KIND, MOVING, hold_text(rep)))
            self.step += 1
            self._last_nag = stamp
            if self.done:
                out.append(GuideMessage(stamp, "calibration complete: all positions held"))
            else:
                out.append(GuideMessage(stamp, f"{pos} rep {rep} done"))
                out.append(self._ask(stamp))


def _orientation(mean: np.ndarray) -> str:
    axis = int(np.argmax(np.abs(mean)))
    direction = "up" if mean[axis] > 0 else "down"
    return f"+{'XYZ'[axis]} axis pointing {direction}"
