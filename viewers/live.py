"""The live view of a recording in progress: frames go to a viewer as they arrive, without slowing
the recording down.

:class:`LiveView` only appends what it is given to a list (under a lock); a background thread
sends whatever has gathered every ``period_s`` as whole columns (``rr.send_columns``), so the
recording loop never waits for rerun. The plots show the recording from its first sample until
it is a minute long, then its newest minute; until a bias is known the velocity plot's title
(and a note in the events) says what it waits for. Once a static bias is known - given with
:meth:`LiveView.set_bias`, or found by the view itself in the first ``auto_bias_s`` seconds in
which the sensor is at rest - it also integrates the forward axis into a running velocity
estimate with the pipeline's trapezoid step (:func:`imulog.pipeline.integrate.trapezoid_steps`,
the paper's eq. 6), carried on from one batch to the next. That estimate is for watching only:
nothing is corrected for scale factor or tilt changes, and it drifts; ``imulog process`` does it
properly. The rest is the view's own test (every axis's standard deviation below ``rest_std``
over ``auto_bias_s`` of the frames seen so far): the pipeline's detector
(:func:`imulog.pipeline.static.static_mask`) takes its threshold from the quietest windows of the
whole session, which a recording in progress does not have yet.

Hook for the recorder (``imulog record --view``)::

    live = LiveView(session_name, Target()) if view else None   # NoDisplayError: no display
    ...  # for each batch of frames the driver emits:
    live.add_frames(stamp_ns, specific_force, angular_rate)
    ...  # at the end (finally):
    live.close()
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr

from imulog.pipeline.integrate import trapezoid_steps
from imulog.schemas import topics
from imulog.schemas.events import NOTE_KIND
from imulog.schemas.session import Events
from imulog.schemas.units import KMH_PER_MPS
from imulog.viewers import entities as ent
from imulog.viewers.blueprint import LIVE_WINDOW_S, live_blueprint
from imulog.viewers.series import event_lines, send_scalars, time_columns
from imulog.viewers.spawn import Output, Target
from imulog.viewers.text import events_markdown

APPLICATION_ID = "imulog_live"
#: Seconds between two sends to the viewer.
DEFAULT_PERIOD_S = 0.15
#: Seconds at rest that give the automatic bias.
DEFAULT_AUTO_BIAS_S = 10.0
#: Largest standard deviation of each axis (m/s^2) over that time that still counts as at rest.
DEFAULT_REST_STD = 0.05


class LiveView:
    """Stream a recording in progress to ``target`` (default: a spawned viewer).

    ``forward_axis``: the sensor axis (0, 1, 2 = x, y, z) that points forward in the car.
    ``auto_bias_s``: find the bias from the first that many seconds at rest (``None``: only
    :meth:`set_bias`); at rest means every axis varies by less than ``rest_std`` (m/s^2).

    Raises (on construction):
        NoDisplayError: the target is a viewer window and there is no display.
        ViewerError: the viewer to connect to does not answer.
    """

    def __init__(
        self,
        recording_name: str,
        target: Target | None = None,
        *,
        period_s: float = DEFAULT_PERIOD_S,
        forward_axis: int = 0,
        auto_bias_s: float | None = DEFAULT_AUTO_BIAS_S,
        rest_std: float = DEFAULT_REST_STD,
        speed_topics: Sequence[str] = topics.SPEED_TOPICS,
    ) -> None:
        if forward_axis not in (0, 1, 2):
            raise ValueError(f"forward_axis must be 0, 1 or 2, got {forward_axis!r}")
        self.speed_topics = tuple(speed_topics)
        self.auto_bias_s = auto_bias_s
        self._first_minute = True  # the plots show the recording from its first sample
        self._velocity_note = self._waiting_note()
        self._layout_changed = False
        self._out = Output(target or Target(), APPLICATION_ID, recording_name, self._blueprint())
        self.rec = self._out.rec
        self.period_s = period_s
        self.forward_axis = forward_axis
        self.rest_std = rest_std
        self._lock = threading.Lock()
        self._frames: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._speeds: list[tuple[str, np.ndarray, np.ndarray]] = []
        self._events: list[tuple[int, str, str, str]] = []
        self._all_events: list[tuple[int, str, str, str]] = []  # sent so far (the table)
        self._bias: np.ndarray | None = None
        self._bias_note = ""
        # owned by the sending thread
        self._start_ns: int | None = None
        self._velocity = 0.0
        self._previous: tuple[int, float] | None = None
        self._rest: tuple[np.ndarray, ...] = ()
        self.frames_sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="imulog-live-view", daemon=True)
        self._thread.start()

    # ---- called by the recorder (cheap: no rerun call here) --------------------------------
    def add_frames(self, stamp_ns: object, specific_force: object, angular_rate: object) -> None:
        """Queue IMU frames: ``stamp_ns`` int64 (n,) ns since the Unix epoch, ``specific_force``
        (n, 3) m/s^2 and ``angular_rate`` (n, 3) rad/s, raw (sensor frame). One frame (shape (3,))
        is accepted too."""
        stamp = np.array(stamp_ns, dtype=np.int64).reshape(-1)
        force = np.array(specific_force, dtype=np.float64).reshape(-1, 3)
        rate = np.array(angular_rate, dtype=np.float64).reshape(-1, 3)
        if not len(stamp) == len(force) == len(rate):
            raise ValueError(
                f"add_frames: {len(stamp)} stamps, {len(force)} specific forces, "
                f"{len(rate)} angular rates"
            )
        with self._lock:
            self._frames.append((stamp, force, rate))

    def add_speed(self, topic: str, stamp_ns: object, speed: object) -> None:
        """Queue readings of a speed reference (``speed`` in m/s), e.g. a typed speedometer."""
        stamp = np.array(stamp_ns, dtype=np.int64).reshape(-1)
        value = np.array(speed, dtype=np.float64).reshape(-1)
        with self._lock:
            self._speeds.append((topic, stamp, value))

    def add_event(self, stamp_ns: int, kind: str, label: str = "", text: str = "") -> None:
        """Queue an event (phase mark, note, gap) for the event log."""
        with self._lock:
            self._events.append((int(stamp_ns), kind, label, text))

    def set_bias(self, bias: object, note: str = "given") -> None:
        """The static bias (m/s^2, (3,) per sensor axis, or the forward axis's alone): from now
        on the forward axis minus it is integrated to a running velocity."""
        value = np.array(bias, dtype=np.float64).reshape(-1)
        full = np.full(3, np.nan)
        if value.size == 1:
            full[self.forward_axis] = value[0]
        elif value.size == 3:
            full = value
        else:
            raise ValueError(f"set_bias: expected 1 or 3 values, got {value.size}")
        with self._lock:
            self._bias, self._bias_note = full, note

    @property
    def bias(self) -> np.ndarray | None:
        with self._lock:
            return None if self._bias is None else self._bias.copy()

    # ---- the layout --------------------------------------------------------------------------
    def _waiting_note(self) -> str:
        """When the velocity plot starts (its title: why it is empty until then)."""
        if self.auto_bias_s is None:
            return "starts once a bias is given"
        return f"starts after the first {self.auto_bias_s:g} s at rest (keep the car still)"

    def _blueprint(self) -> Any:
        return live_blueprint(
            self.speed_topics, first_minute=self._first_minute, velocity_note=self._velocity_note
        )

    def _relayout(self, newest_ns: int) -> None:
        """Send the layout again once the recording is a minute long: the plots' window, from
        the first sample until then, is the newest minute from then on. (A saved ``.rrd`` opens
        with the first layout: the whole recording.)"""
        assert self._start_ns is not None
        if self._first_minute and newest_ns - self._start_ns > LIVE_WINDOW_S * 1e9:
            self._first_minute = False
            self._layout_changed = True
        with self._lock:
            changed, self._layout_changed = self._layout_changed, False
        if changed:
            self.rec.send_blueprint(self._blueprint(), make_active=True, make_default=False)

    # ---- the sending thread ------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.flush()

    def flush(self) -> None:
        """Send everything queued now (the background thread does this every ``period_s``)."""
        with self._lock:
            frames, self._frames = self._frames, []
            speeds, self._speeds = self._speeds, []
            events, self._events = self._events, []
        if frames:
            stamp = np.concatenate([f[0] for f in frames])
            force = np.concatenate([f[1] for f in frames])
            rate = np.concatenate([f[2] for f in frames])
            if self._start_ns is None:
                self._start_ns = int(stamp[0])
                if self.bias is None:  # the velocity plot stays empty for now: say why
                    events.insert(0, (self._start_ns, NOTE_KIND, "velocity", self._waiting_note()))
            send_scalars(self.rec, ent.RAW_ACCELERATION, stamp, force, self._start_ns)
            send_scalars(self.rec, ent.ANGULAR_RATE, stamp, rate, self._start_ns)
            self.frames_sent += len(stamp)
            self._velocity_estimate(stamp, force)
            self._relayout(int(stamp[-1]))
        start = self._start_ns
        for topic, stamp, value in speeds:
            send_scalars(
                self.rec,
                ent.reference(ent.VELOCITY, topic),
                stamp,
                value * KMH_PER_MPS,
                start if start is not None else int(stamp[0]),
            )
        if events:
            self._send_events(events)

    def _send_events(self, events: list[tuple[int, str, str, str]]) -> None:
        """The events as a text log on ``ent.EVENTS``, and every event so far as a table on
        ``ent.EVENTS_TABLE`` (logged at the newest one's time: the view shows the table as of
        the time cursor)."""
        batch = _events(events)
        start = self._start_ns if self._start_ns is not None else int(batch.stamp_ns[0])
        text = event_lines(batch)
        self.rec.send_columns(
            ent.EVENTS,
            indexes=time_columns(batch.stamp_ns, start),
            columns=rr.TextLog.columns(text=text, level=[rr.TextLogLevel.INFO] * len(text)),
        )
        self._all_events += events
        table = _events(self._all_events)
        newest = int(table.stamp_ns.max())
        self.rec.set_time(ent.TIME, duration=np.timedelta64(newest - start, "ns"))
        self.rec.log(
            ent.EVENTS_TABLE,
            rr.TextDocument(events_markdown(table, start), media_type=rr.MediaType.MARKDOWN),
        )
        self.rec.reset_time()

    def _find_rest(self, stamp: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Look for the first ``auto_bias_s`` seconds at rest in the frames seen so far (a bounded
        buffer). When found, set the bias and return the frames after that window (the velocity
        is 0 at its end); else return nothing."""
        if self._rest:
            stamp = np.concatenate([self._rest[0], stamp])
            force = np.concatenate([self._rest[1], force])
        width = int(round(float(self.auto_bias_s or 0.0) * 1e9))
        while len(stamp) and stamp[-1] - stamp[0] >= width:
            end = int(np.searchsorted(stamp, stamp[0] + width, side="right"))
            window = force[:end]
            if np.all(np.std(window, axis=0) < self.rest_std):
                note = f"from {self.auto_bias_s:g} s at rest"
                self.set_bias(window.mean(axis=0), note)
                self._rest = ()
                values = np.array2string(window.mean(axis=0), precision=4)
                self._send_events(
                    [(int(stamp[end - 1]), NOTE_KIND, "bias", f"{note}: {values} m/s^2")]
                )
                self._previous = (
                    int(stamp[end - 1]),
                    float(window[-1, self.forward_axis] - self._bias_forward()),
                )
                self._send_velocity(stamp[end - 1 : end], np.zeros(1))
                return stamp[end:], force[end:]
            drop = max(1, end // 2)
            stamp, force = stamp[drop:], force[drop:]
        self._rest = (stamp, force)
        return stamp[:0], force[:0]

    def _bias_forward(self) -> float:
        bias = self.bias
        return float("nan") if bias is None else float(bias[self.forward_axis])

    def _velocity_estimate(self, stamp: np.ndarray, force: np.ndarray) -> None:
        if self.bias is None:
            if self.auto_bias_s is None:
                return
            stamp, force = self._find_rest(stamp, force)
        if self.bias is None or len(stamp) == 0:
            return
        a = force[:, self.forward_axis] - self._bias_forward()
        if self._previous is None:  # the bias was given: v = 0 at the first frame after it
            self._previous = (int(stamp[0]), float(a[0]))
        t = np.concatenate([[self._previous[0]], stamp])
        a_all = np.concatenate([[self._previous[1]], a])
        # on from the last frame integrated: the steps in m/s^2 ns, each then in m/s
        v = self._velocity + np.cumsum(trapezoid_steps(a_all, np.diff(t)) / 1e9)
        self._velocity = float(v[-1])
        self._previous = (int(stamp[-1]), float(a[-1]))
        self._send_velocity(stamp, v)

    def _send_velocity(self, stamp: np.ndarray, velocity: np.ndarray) -> None:
        assert self._start_ns is not None
        send_scalars(self.rec, ent.VELOCITY_ESTIMATE, stamp, velocity * KMH_PER_MPS, self._start_ns)

    # ---- the end -------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the thread, send what is left and close the stream (an ``.rrd`` is then complete)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join()
        self.flush()
        self._out.close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        self.close()


def _events(events: Sequence[tuple[int, str, str, str]]) -> Events:
    """Queued events ``(stamp_ns, kind, label, text)`` as an :class:`Events` table."""
    return Events(
        np.array([e[0] for e in events], dtype=np.int64),
        [e[1] for e in events],
        [e[2] for e in events],
        [e[3] for e in events],
    )
