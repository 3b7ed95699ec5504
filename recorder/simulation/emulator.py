"""Device emulators: a simulated session streamed in a device protocol through a real pseudo-terminal
(or TCP for MotionNode), in real time or faster, optionally with faults on the line.

Two layers:

- pure functions: :func:`imu_frames` and :func:`nmea_frames` turn a :class:`Session` into timed
  frames ``(t_ns since the session start, bytes)`` with the encoders of the protocol table
  (:data:`imulog.recorder.drivers.PROTOCOLS`);
  :func:`apply_faults` corrupts them reproducibly (garbage bursts, bit flips, dropped bytes);
  :func:`byte_stream` joins them (what a test compares a recording with);
- :class:`Emulator`: a thread that opens a pty (printing/returning its slave path, or a stable
  symlink ``link`` to it) or a TCP port, waits until a reader opens it, and writes each frame when
  it is due (session time runs ``rate`` times faster than real time). ``disconnect_after_s``
  closes the pty (the slave path vanishes, like an unplugged USB adapter) or the TCP connection,
  and after ``reconnect_after_s`` a new pty appears behind the same ``link`` (a new connection is
  accepted on the same TCP port); frames due meanwhile are lost, as on a real cable. An ELM327 is
  request/response: a ``responder`` answers what the reader writes.

Pacing starts when the first reader opens the port. When the reader hangs up, the emulator waits
for the next one and paces from when it comes (the session goes on where it stopped); when it
falls more than :attr:`Emulator.RESYNC_LAG_S` behind its schedule (the port open but not read),
it resumes from the frame due, at real-time pace. Either way a reader never gets a backlog of
frames at once, which a device does not keep.

The pty's slave is put in raw mode before anyone opens it, so nothing is echoed or translated.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import threading
import time
import tty
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from imulog.recorder.drivers import EMULATED, PROTOCOLS
from imulog.schemas import topics
from imulog.schemas.errors import DeviceError
from imulog.schemas.session import Session

#: Everything ``imulog simulate --serve`` can emulate: the IMU protocols with an encoder, GPS, OBD.
SERVE_PROTOCOLS = (*EMULATED, "nmea", "elm327")

Frames = list[tuple[int, bytes]]


# --- pure: session -> frames ----------------------------------------------------------------------


def _mag_rows(session: Session) -> np.ndarray:
    """Magnetic field (n, 3) T aligned with the IMU frames (nearest earlier; zeros if none)."""
    imu, mag = session.imu, session.mag
    if len(mag) == 0:
        return np.zeros((len(imu), 3))
    if len(mag) == len(imu) and np.array_equal(mag.stamp_ns, imu.stamp_ns):
        return mag.magnetic_field
    idx = np.clip(np.searchsorted(mag.stamp_ns, imu.stamp_ns, side="right") - 1, 0, len(mag) - 1)
    return mag.magnetic_field[idx]


def imu_frames(session: Session, protocol: str, **options: object) -> Frames:
    """One frame per IMU sample of ``session`` in ``protocol`` (one of
    :data:`imulog.recorder.drivers.EMULATED`), by the protocol's encoder with its keyword
    ``options`` (witmotion ``time=True``: a 0x50 time frame, the sample's UTC stamp, before each
    run; vectornav ``checksum``; motionnode ``node_id``).

    ``t_ns`` is the sample's time since the first sample. ``imucsv`` numbers the samples from 0
    and sends ``t_us`` since the first sample.

    Raises:
        ValueError: a protocol without an encoder.
    """
    imu = session.imu
    if len(imu) == 0:
        return []
    row = PROTOCOLS.get(protocol)
    if row is None or row.encoder is None:
        raise ValueError(f"protocol must be one of {', '.join(EMULATED)}, got {protocol!r}")
    stamps = imu.stamp_ns.tolist()
    data = row.encoder(
        stamps,
        imu.specific_force.tolist(),
        imu.angular_rate.tolist(),
        _mag_rows(session).tolist(),
        **options,
    )
    return [(stamp - stamps[0], frame) for stamp, frame in zip(stamps, data, strict=True)]


def speed_track(session: Session) -> tuple[np.ndarray, np.ndarray]:
    """(stamp_ns (n,), speed m/s (n,)) of the session's best speed reference
    (:data:`~imulog.schemas.topics.SPEED_PREFERENCE`), or zero speed over the IMU's span when it
    has none."""
    topic = topics.preferred_speed_topic(session.speed_topics())
    if topic is not None:
        return session.speed[topic].stamp_ns, session.speed[topic].speed
    span = session.imu.stamp_ns[[0, -1]] if len(session.imu) else np.zeros(2, dtype=np.int64)
    return span.astype(np.int64), np.zeros(2)


def speed_at(track: tuple[np.ndarray, np.ndarray], stamp_ns: int) -> float:
    """Speed (m/s) of ``track`` at ``stamp_ns``, linearly interpolated, held at the ends."""
    t, v = track
    return float(np.interp(float(stamp_ns), t.astype(np.float64), v))


def nmea_frames(
    session: Session,
    track: tuple[np.ndarray, np.ndarray] | None = None,
    *,
    rate_hz: float = 1.0,
    vtg: bool = True,
) -> Frames:
    """GPS sentences at ``rate_hz``: an RMC (fix time = session time) and a VTG per epoch, with the
    speed of ``track`` (default :func:`speed_track`)."""
    from imulog.recorder.references import encode_rmc, encode_vtg

    track = track or speed_track(session)
    if len(session.imu) == 0:
        return []
    t0, t1 = int(session.imu.stamp_ns[0]), int(session.imu.stamp_ns[-1])
    step = int(1e9 / rate_hz)
    out: Frames = []
    for stamp in range(t0, t1 + 1, step):
        speed = max(speed_at(track, stamp), 0.0)
        data = encode_rmc(speed, stamp) + (encode_vtg(speed) if vtg else b"")
        out.append((stamp - t0, data))
    return out


def byte_stream(frames: Iterable[tuple[int, bytes]]) -> bytes:
    """All the frames' bytes, in order."""
    return b"".join(data for _, data in frames)


@dataclass(frozen=True)
class Faults:
    """Line faults. ``garbage``: probability per frame of a burst of 1-32 random bytes before it;
    ``bit_flips``: probability per byte of one flipped bit; ``drop_bytes``: probability per byte
    of losing it. ``seed`` makes them reproducible."""

    garbage: float = 0.0
    bit_flips: float = 0.0
    drop_bytes: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("garbage", "bit_flips", "drop_bytes"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")

    @property
    def any(self) -> bool:
        return bool(self.garbage or self.bit_flips or self.drop_bytes)


def apply_faults(frames: Sequence[tuple[int, bytes]], faults: Faults) -> Frames:
    """``frames`` with ``faults`` applied (pure: the same seed gives the same bytes)."""
    if not faults.any:
        return list(frames)
    rng = np.random.default_rng(faults.seed)
    out: Frames = []
    for t, data in frames:
        buf = np.frombuffer(data, dtype=np.uint8).copy()
        if faults.bit_flips:
            hit = rng.random(len(buf)) < faults.bit_flips
            if hit.any():
                buf[hit] ^= (1 << rng.integers(0, 8, int(hit.sum()))).astype(np.uint8)
        if faults.drop_bytes:
            buf = buf[rng.random(len(buf)) >= faults.drop_bytes]
        prefix = b""
        if faults.garbage and rng.random() < faults.garbage:
            prefix = rng.integers(0, 256, int(rng.integers(1, 33)), dtype=np.uint8).tobytes()
        out.append((t, prefix + buf.tobytes()))
    return out


# --- threads: frames -> a pty or a TCP port -------------------------------------------------------
#: Where pseudo-terminal slaves live: a symlink pointing there is an emulator's own ``--link``.
PTY_DIRS = ("/dev/pts/", "/dev/ttyp", "/dev/ttys")


def check_link(link: Path) -> None:
    """``link`` may be made the emulator's symlink: it does not exist, or it is a symlink to a
    pseudo-terminal (left by an emulator before; a file, a folder or any other symlink is kept).

    Raises:
        DeviceError: ``link`` is something else.
    """
    if not os.path.lexists(link):
        if not link.parent.is_dir():
            raise DeviceError(str(link), "its folder does not exist")
        return
    if link.is_symlink() and os.readlink(link).startswith(PTY_DIRS):
        return
    what = (
        "a folder"
        if link.is_dir()
        else "a symlink to something else"
        if link.is_symlink()
        else "a file"
    )
    raise DeviceError(
        str(link),
        f"exists and is {what}, not an emulator's symlink to a "
        f"pseudo-terminal: it is left as it is (choose another --link)",
    )


def _own_link(link: Path, target: str) -> bool:
    """Whether ``link`` is still the symlink this emulator made (to ``target``)."""
    try:
        return link.is_symlink() and os.readlink(link) == target
    except OSError:
        return False


class Responder(Protocol):
    """A request/response device (the ELM327): answers what the reader wrote."""

    def receive(self, data: bytes, session_ns: int) -> bytes: ...


class _ClientGoneError(Exception):
    """The reader closed the port (internal)."""


class Emulator(threading.Thread):
    """Streams ``frames`` into a pty or a TCP port (see the module docstring).

    After :meth:`start_serving` :attr:`address` is the pty slave path (or ``link``) or
    ``host:port``. ``rate``: session seconds per real second (``float('inf')``: as fast as the
    reader reads). :attr:`sent` holds the indices of the frames written completely, :attr:`done`
    is set when the last one is written (or on :meth:`stop`). :attr:`max_lag_s` is the largest
    delay (real s) of a frame behind its schedule while a reader had the port (what a benchmark
    reads: did the reader keep up?); :attr:`resyncs` counts the times the schedule was moved
    because the delay passed :attr:`RESYNC_LAG_S`.
    """

    def __init__(
        self,
        frames: Sequence[tuple[int, bytes]],
        *,
        transport: str = "pty",
        rate: float = 1.0,
        link: str | Path | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        preamble: bytes = b"",
        responder: Responder | None = None,
        disconnect_after_s: float | None = None,
        reconnect_after_s: float = 1.0,
        duration_s: float | None = None,
        hold_open: bool = True,
    ) -> None:
        super().__init__(name=f"emulator {transport}", daemon=True)
        if transport not in ("pty", "tcp"):
            raise ValueError(f"transport must be 'pty' or 'tcp', got {transport!r}")
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        self.frames = list(frames)
        self.transport = transport
        self.rate = rate
        self.link = None if link is None else Path(link)
        self.host, self.port = host, port
        self.preamble = preamble
        self.responder = responder
        self.disconnect_after_ns = (
            None if disconnect_after_s is None else int(disconnect_after_s * 1e9)
        )
        self.reconnect_after_s = reconnect_after_s
        self.duration_ns = None if duration_s is None else int(duration_s * 1e9)
        self.hold_open = hold_open
        self.sent: list[int] = []
        self.sent_at: list[float] = []  # time.monotonic() when each frame in sent was written
        self.done = threading.Event()
        self.connected = threading.Event()
        self.disconnects = 0
        self.max_lag_s = 0.0
        self.resyncs = 0
        self.error: BaseException | None = None
        self._halt = threading.Event()
        self._master: int | None = None
        self._listener: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._t0 = 0.0
        self._rebase = False
        self.slave_path = ""

    # -- lifecycle ----------------------------------------------------------------------------------
    @property
    def address(self) -> str:
        if self.transport == "tcp":
            return f"{self.host}:{self.port}"
        return str(self.link) if self.link else self.slave_path

    def start_serving(self) -> str:
        """Open the pty / TCP port, start the thread and return :attr:`address`."""
        if self.transport == "pty":
            self._open_pty()
        else:
            self._listener = socket.create_server((self.host, self.port))
            self._listener.settimeout(0.1)
            self.port = self._listener.getsockname()[1]
        self.start()
        return self.address

    def stop(self) -> None:
        self._halt.set()

    def run(self) -> None:
        try:
            self._serve()
            self.done.set()
            while self.hold_open and not self._halt.wait(0.05):
                pass  # keep the port open: the reader may still be draining it
        except OSError as err:  # pragma: no cover - reported to the caller
            self.error = err
        finally:
            self.done.set()
            self._close_transport()
            if self._listener is not None:
                self._listener.close()

    # -- transport ----------------------------------------------------------------------------------
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        self.slave_path = os.ttyname(slave)
        os.close(slave)  # the reader opens it; until then the master reports POLLHUP
        os.set_blocking(master, False)
        self._master = master
        if self.link is not None:
            try:
                check_link(self.link)
            except BaseException:
                os.close(master)
                self._master = None
                raise
            tmp = self.link.with_name(self.link.name + ".new")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.slave_path, tmp)
            os.replace(tmp, self.link)

    def _close_transport(self) -> None:
        if self._master is not None:
            os.close(self._master)
            self._master = None
            if self.link is not None and _own_link(self.link, self.slave_path):
                with contextlib.suppress(FileNotFoundError):
                    self.link.unlink()
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def _wait_client(self) -> bool:
        """Wait until a reader has opened the port; False when stopped first."""
        if self.transport == "pty":
            assert self._master is not None
            poller = select.poll()
            poller.register(self._master, select.POLLHUP)
            # POLLHUP is reported at once while nobody has the slave open: poll, then sleep.
            while any(ev & select.POLLHUP for _, ev in poller.poll(0)):
                if self._halt.wait(0.02):
                    return False
            if self._halt.is_set():
                return False
        else:
            assert self._listener is not None
            while not self._halt.is_set():
                try:
                    self._conn, _ = self._listener.accept()
                    break
                except TimeoutError:
                    continue
            else:
                return False
        # pyserial flushes its input right after opening (socket:// and ttys): let it.
        if self._halt.wait(0.2):
            return False
        if self.preamble:
            self._write(self.preamble)
        self.connected.set()
        return True

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._halt.is_set():
            try:
                if self._conn is not None:
                    n = self._conn.send(view)
                else:
                    assert self._master is not None
                    n = os.write(self._master, view)
                view = view[n:]
            except BlockingIOError:
                self._wait_writable()
            except OSError as err:
                if err.errno in (errno.EIO, errno.EPIPE, errno.ECONNRESET, errno.EBADF):
                    raise _ClientGoneError from err
                raise

    def _wait_writable(self) -> None:
        """Wait (briefly) until the port takes more bytes. A pty whose reader has closed it
        reports POLLHUP: the reader is gone (its buffer would otherwise fill and block us)."""
        fd = self._master if self._conn is None else self._conn.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT | select.POLLHUP)
        for _, ev in poller.poll(50):
            if ev & select.POLLHUP and self._conn is None:
                raise _ClientGoneError

    def _read_available(self) -> bytes:
        fd = self._master if self._conn is None else self._conn.fileno()
        try:
            data = os.read(fd, 4096) if self._conn is None else self._conn.recv(4096)
        except BlockingIOError:
            return b""
        except OSError as err:
            raise _ClientGoneError from err
        if self._conn is not None and not data:
            raise _ClientGoneError
        return data

    # -- the stream ---------------------------------------------------------------------------------
    #: A paced emulator that falls this far (real s) behind its schedule - nobody read the port
    #: for a while - resumes real-time pacing from now instead of sending the backlog at once (a
    #: device does not buffer minutes of frames).
    RESYNC_LAG_S = 1.0

    def _session_ns(self) -> int:
        elapsed = time.monotonic() - self._t0
        return int(elapsed * self.rate * 1e9) if self.rate != float("inf") else 1 << 62

    def _serve(self) -> None:
        if self.transport == "tcp":
            self._conn = None
        if not self._wait_client():
            return
        self._t0 = time.monotonic()
        i, n = 0, len(self.frames)
        disconnected = False
        end_ns = self.duration_ns
        while not self._halt.is_set():
            if self._rebase:
                self._rebase_to(i)
            now = self._session_ns()
            if end_ns is not None and now >= end_ns:
                return
            if self.responder is None and i >= n:
                return  # everything sent
            if (
                self.disconnect_after_ns is not None
                and not disconnected
                and now >= self.disconnect_after_ns
            ):
                disconnected = True
                i = self._disconnect(i)
                continue
            try:
                i = self._send_due(i, now)
                if self.responder is not None:
                    self._answer()
                elif i < n:
                    self._sleep_until(self.frames[i][0])
            except _ClientGoneError:
                self._reconnect_client()

    def _rebase_to(self, i: int) -> None:
        """Shift the time base so that frame ``i`` is due now (pacing resumes from here)."""
        self._rebase = False
        if self.rate == float("inf") or i >= len(self.frames):
            return
        self._t0 = max(self._t0, time.monotonic() - self.frames[i][0] / 1e9 / self.rate)

    def _send_due(self, i: int, now: int) -> int:
        if self.rate != float("inf") and i < len(self.frames) and self.frames[i][0] <= now:
            lag = (now - self.frames[i][0]) / 1e9 / self.rate
            self.max_lag_s = max(self.max_lag_s, lag)  # the reader did not keep up
            if lag > self.RESYNC_LAG_S:
                self.resyncs += 1
                self._rebase_to(i)
                now = self.frames[i][0]
        j = i
        while j < len(self.frames) and self.frames[j][0] <= now:
            j += 1
        if j > i:
            self._write(b"".join(data for _, data in self.frames[i:j]))
            self.sent.extend(range(i, j))
            self.sent_at.extend([time.monotonic()] * (j - i))
        if j >= len(self.frames) and self.responder is None:
            self.done.set()
        return j

    def _sleep_until(self, t_ns: int) -> None:
        if self.rate == float("inf"):
            return
        delay = (t_ns - self._session_ns()) / 1e9 / self.rate
        if delay > 0:
            self._halt.wait(min(delay, 0.1))

    def _answer(self) -> None:
        fd = self._master if self._conn is None else self._conn.fileno()
        ready, _, _ = select.select([fd], [], [], 0.02)
        if ready:
            data = self._read_available()
            if data:
                assert self.responder is not None
                reply = self.responder.receive(data, self._session_ns())
                if reply:
                    self._write(reply)

    def _disconnect(self, i: int) -> int:
        """Pull the plug: close, wait, come back; return the first frame due after the gap."""
        self.disconnects += 1
        self.connected.clear()
        self._close_transport()
        if self._halt.wait(self.reconnect_after_s):
            return i
        if self.transport == "pty":
            self._open_pty()
        if not self._wait_client():
            return i
        now = self._session_ns()
        while i < len(self.frames) and self.frames[i][0] <= now:
            i += 1  # due while unplugged: lost
        return i

    def _reconnect_client(self) -> None:
        """The reader went away: wait for it to come back, then pace from then on (the frames
        are not sent as a backlog)."""
        self.connected.clear()
        if self.transport == "tcp" and self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._wait_client():
            self._rebase = True


# --- ELM327 ---------------------------------------------------------------------------------------


class ElmResponder:
    """Answers an ELM327 client like an adapter in the simulated car: speed from ``track`` at
    session time, the odometer advancing from ``odometer_km`` with the distance driven."""

    def __init__(
        self,
        track: tuple[np.ndarray, np.ndarray],
        start_ns: int,
        odometer_km: float = 12345.6,
        **emulator_options: object,
    ) -> None:
        from imulog.recorder.references import Elm327Emulator

        self.track = track
        self.start_ns = start_ns
        self.odometer_m = odometer_km * 1000.0
        self.elm = Elm327Emulator(odometer_m=self.odometer_m, **emulator_options)
        self._last_ns = start_ns

    def receive(self, data: bytes, session_ns: int) -> bytes:
        stamp = self.start_ns + session_ns
        speed = max(speed_at(self.track, stamp), 0.0)
        self.odometer_m += speed * max(stamp - self._last_ns, 0) / 1e9
        self._last_ns = stamp
        self.elm.speed_mps = speed
        self.elm.odometer_m = self.odometer_m
        return self.elm.feed(data)


# --- one emulator for ``imulog simulate --serve`` ---------------------------------------------------


def parse_speedup(text: str) -> float:
    """``"10x"``, ``"10"``, ``"0.5x"`` -> a factor; ``"max"`` -> ``inf`` (as fast as it is read).

    Raises:
        ValueError: not a positive factor (``expected e.g. 10x or max, got 'fast'``).
    """
    t = text.strip().lower()
    if t in ("max", "inf"):
        return float("inf")
    try:
        value = float(t.removesuffix("x"))
    except ValueError:
        value = float("nan")
    if not 0 < value < float("inf"):
        raise ValueError(f"expected e.g. 10x or max, got {text!r}")
    return value


def truth_speed_track(truth: object) -> tuple[np.ndarray, np.ndarray] | None:
    """(stamp_ns, velocity m/s) from a simulator truth table (``stamp_ns``, ``velocity``)."""
    try:
        names = truth.column_names  # type: ignore[attr-defined]
    except AttributeError:
        return None
    if "stamp_ns" not in names or "velocity" not in names:
        return None
    stamp = truth.column("stamp_ns").to_numpy().astype(np.int64)  # type: ignore[attr-defined]
    return stamp, truth.column("velocity").to_numpy().astype(np.float64)  # type: ignore[attr-defined]


def build_emulator(
    protocol: str,
    session: Session,
    *,
    rate: float = 1.0,
    track: tuple[np.ndarray, np.ndarray] | None = None,
    faults: Faults | None = None,
    link: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 0,
    gps_rate_hz: float = 1.0,
    disconnect_after_s: float | None = None,
    reconnect_after_s: float = 1.0,
    hold_open: bool = True,
) -> Emulator:
    """The :class:`Emulator` for ``protocol`` (:data:`SERVE_PROTOCOLS`) streaming ``session``
    (``track``: the speed for ``nmea``/``elm327``, default :func:`speed_track`). Not started.

    Raises:
        ValueError: unknown protocol.
    """
    common = dict(
        rate=rate,
        disconnect_after_s=disconnect_after_s,
        reconnect_after_s=reconnect_after_s,
        hold_open=hold_open,
    )
    if protocol in EMULATED:
        row = PROTOCOLS[protocol]
        frames = imu_frames(session, protocol)
        if faults is not None:
            frames = apply_faults(frames, faults)
        if row.transport == "tcp":
            return Emulator(
                frames, transport="tcp", host=host, port=port, preamble=row.preamble, **common
            )
        return Emulator(frames, link=link, preamble=row.preamble, **common)
    if protocol == "nmea":
        frames = nmea_frames(session, track, rate_hz=gps_rate_hz)
        if faults is not None:
            frames = apply_faults(frames, faults)
        return Emulator(frames, link=link, **common)
    if protocol == "elm327":
        start = int(session.imu.stamp_ns[0]) if len(session.imu) else 0
        duration = session.duration_s
        return Emulator(
            [],
            link=link,
            responder=ElmResponder(track or speed_track(session), start),
            duration_s=duration,
            **common,
        )
    raise ValueError(f"protocol must be one of {', '.join(SERVE_PROTOCOLS)}, got {protocol!r}")


def serve(emulator: Emulator, announce: Callable[[str], None]) -> None:
    """Start ``emulator``, announce its address, and block until it has streamed everything (then
    linger ``1`` s so the reader drains the port) or until interrupted (KeyboardInterrupt)."""
    address = emulator.start_serving()
    announce(address)
    try:
        while not emulator.done.wait(0.2):
            pass
        time.sleep(1.0)
    finally:
        emulator.stop()
        emulator.join(2.0)
