"""Ports: opening a device by path or URL, and reader threads that keep it open across unplugging.

The runner owns the port (pyserial's ``ReaderThread`` habit): a :class:`PortReader` opens the port,
reads whatever arrives in bounded chunks, stamps each chunk with the host clock and hands it to a
sink. It never interprets a byte; the parsers in :mod:`imulog.recorder.drivers` do that, in the
recording loop. When the port vanishes (a USB cable pulled, a pseudo-terminal's master closed, a TCP
peer gone) the reader reports a :class:`PortLost`, reopens the same path with exponential backoff and
reports a :class:`PortRestored` carrying the gap.

Ports open through :func:`serial.serial_for_url`, so device paths, ``socket://host:port``,
``loop://`` and ``spy://`` all work; a bare ``host:port`` (MotionNode's Motion Service) becomes
``socket://host:port``.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from imulog.schemas.errors import DeviceError

#: Largest chunk one read returns (bytes): bounds the memory a burst can take.
MAX_READ = 4096
#: Read timeout (s): how long a read waits for the first byte (also how fast a stop is noticed).
READ_TIMEOUT_S = 0.05

_HOST_PORT = re.compile(r"^[A-Za-z0-9_.\-]+:\d{1,5}$|^\[[0-9A-Fa-f:]+\]:\d{1,5}$")


def port_url(spec: str) -> str:
    """The pyserial URL for a port given on the command line.

    ``/dev/ttyUSB0``, ``COM3`` and URLs (``socket://...``, ``loop://``) are returned unchanged; a
    bare ``host:port`` becomes ``socket://host:port``.
    """
    if "://" in spec:
        return spec
    if _HOST_PORT.match(spec) and not spec.upper().startswith("COM"):
        return f"socket://{spec}"
    return spec


def utc_ns() -> int:
    """Host UTC now (ns since the Unix epoch)."""
    return time.time_ns()


class HostClock:
    """Host time in UTC ns that never steps: ``time.monotonic_ns()`` anchored to UTC once.

    NTP may step the wall clock while a drive is being recorded; stamps must not jump with it.
    """

    def __init__(self) -> None:
        self._offset = time.time_ns() - time.monotonic_ns()

    def now(self) -> int:
        return time.monotonic_ns() + self._offset


#: Why a port is refused when another program holds it (said once, naming the usual suspects).
BUSY = (
    "busy: another program has it open (another imulog record, a terminal program, ModemManager?)"
)


def open_port(
    spec: str, baudrate: int = 115200, timeout: float = READ_TIMEOUT_S, *, label: str = ""
) -> serial.SerialBase:
    """Open ``spec`` (a path or URL, see :func:`port_url`) for reading and writing. ``label``
    names the option it came from in errors (``--device``).

    A serial device is opened exclusively: pyserial's ``exclusive=True`` takes an ``flock`` on it
    (a second ``imulog record``, or any program that locks, is refused), and a real serial port
    (not a pseudo-terminal, whose flag would outlive the close) is also set ``TIOCEXCL``, so the
    kernel refuses any later ``open`` of it by another program (root excepted). A second reader
    would otherwise take bytes from the stream and leave gaps in the recording.

    Raises:
        DeviceError: the port does not exist, cannot be opened, or is busy (names the port and
            the reason).
    """
    url = port_url(spec)
    where = f"{label} {spec}" if label else spec
    local = "://" not in url
    try:
        if local:
            port = serial.serial_for_url(
                url, baudrate=baudrate, timeout=timeout, write_timeout=1.0, exclusive=True
            )
        else:
            port = serial.serial_for_url(url, baudrate=baudrate, timeout=timeout, write_timeout=1.0)
    except (serial.SerialException, OSError, ValueError) as err:
        raise DeviceError(where, f"cannot open: {error_reason(err)}") from err
    if local:
        _refuse_other_openers(port)
    return port


#: Linux's major device numbers of Unix98 pseudo-terminal slaves (``/dev/pts/N``).
_PTY_SLAVE_MAJORS = range(136, 144)


def _refuse_other_openers(port: serial.SerialBase) -> None:
    """Set ``TIOCEXCL`` on a real serial port (not a pseudo-terminal: its flag would outlive our
    close while the other end stays open, and refuse our own reopen). Best effort: a platform
    without it keeps the ``flock``."""
    import stat

    try:
        import fcntl
        import termios
    except ImportError:  # pragma: no cover - not POSIX
        return
    fd = getattr(port, "fd", None)
    request = getattr(termios, "TIOCEXCL", None)
    if fd is None or request is None:
        return
    with contextlib.suppress(OSError):
        st = os.fstat(fd)
        if stat.S_ISCHR(st.st_mode) and os.major(st.st_rdev) not in _PTY_SLAVE_MAJORS:
            fcntl.ioctl(fd, request)


#: What an errno means for a port, said once (pyserial repeats the path and the OS message).
_PORT_ERRNO_REASONS = {
    errno.ENOENT: "no such device",
    errno.ENODEV: "no such device",
    errno.ENXIO: "no such device (unplugged?)",
    errno.EACCES: "permission denied (is the user in the dialout group?)",
    errno.EPERM: "permission denied",
    errno.EBUSY: BUSY,
    errno.EAGAIN: BUSY,  # pyserial's exclusive=True: the flock is held by another program
    errno.ENOTTY: "not a serial port",
    errno.EISDIR: "is a folder, not a serial port",
    errno.ECONNREFUSED: "connection refused",
    errno.EHOSTUNREACH: "host unreachable",
    errno.ETIMEDOUT: "timed out",
}
_ERRNO_IN_TEXT = re.compile(r"\[Errno (-?\d+)\]|\((\d+), '")


def error_reason(err: BaseException) -> str:
    """What went wrong with a port, in a few words: the errno's meaning when there is one
    (pyserial wraps the OS error in its own message, which names the port again), else the first
    line of what pyserial said."""
    code = getattr(err, "errno", None)
    text = str(err).strip() or type(err).__name__
    if not isinstance(code, int):
        found = _ERRNO_IN_TEXT.search(text)
        code = int(found.group(1) or found.group(2)) if found else None
    if code is not None:
        return _PORT_ERRNO_REASONS.get(code) or os.strerror(code).lower()
    return text.splitlines()[0]


@dataclass(frozen=True)
class Backoff:
    """Reopen delays: ``first`` s, doubling up to ``maximum`` s."""

    first: float = 0.1
    maximum: float = 2.0

    def delays(self):
        delay = self.first
        while True:
            yield delay
            delay = min(delay * 2.0, self.maximum)


@dataclass(frozen=True)
class Chunk:
    """Bytes read from ``port`` in one read; ``host_ns`` is when the read returned (UTC ns)."""

    port: str
    host_ns: int
    data: bytes


@dataclass(frozen=True)
class PortLost:
    """``port`` stopped answering at ``host_ns``: ``reason`` is what the OS said."""

    port: str
    host_ns: int
    reason: str


@dataclass(frozen=True)
class PortRestored:
    """``port`` is open again at ``host_ns`` after a gap that began at ``lost_ns``."""

    port: str
    host_ns: int
    lost_ns: int

    @property
    def gap_s(self) -> float:
        return (self.host_ns - self.lost_ns) / 1e9


PortItem = Chunk | PortLost | PortRestored


class PortReader(threading.Thread):
    """Reads ``spec`` until ``stop`` is set; hands every chunk and every loss/restore to ``sink``.

    The port is opened by :meth:`open_first` in the caller's thread so a wrong path fails at once
    with a :class:`DeviceError`. After that the thread only reads and queues; when the port
    vanishes it reopens it with :class:`Backoff` until ``stop`` is set.
    """

    def __init__(
        self,
        spec: str,
        sink: Callable[[PortItem], None],
        stop: threading.Event,
        *,
        baudrate: int = 115200,
        clock: HostClock | None = None,
        backoff: Backoff = Backoff(),
        name: str | None = None,
        label: str = "",
    ) -> None:  # noqa: B008
        super().__init__(name=name or f"read {spec}", daemon=True)
        self.spec = spec
        self.label = label  # the option it came from (``--device``), for errors
        self.sink = sink
        self.stop = stop
        self.baudrate = baudrate
        self.clock = clock or HostClock()
        self.backoff = backoff
        self.port: serial.SerialBase | None = None
        self.bytes_read = 0
        self.reconnects = 0

    def open_first(self) -> None:
        """Open the port now (raises :class:`DeviceError`)."""
        self.port = open_port(self.spec, self.baudrate, label=self.label)

    def run(self) -> None:
        try:
            self._run()
        finally:
            self._close()

    def _run(self) -> None:
        if self.port is None:
            self.open_first()
        while not self.stop.is_set():
            port = self.port
            assert port is not None
            try:
                data = port.read(min(max(port.in_waiting, 1), MAX_READ))
            except (serial.SerialException, OSError) as err:
                if not self._recover(err):
                    return
                continue
            if data:
                self.bytes_read += len(data)
                self.sink(Chunk(self.spec, self.clock.now(), data))

    def _recover(self, err: Exception) -> bool:
        """The port failed: report the loss, reopen with backoff, report the return. False when
        stopped before it came back."""
        lost_ns = self.clock.now()
        self._close()
        self.sink(PortLost(self.spec, lost_ns, error_reason(err)))
        if not self._reopen():
            return False
        self.reconnects += 1
        self.sink(PortRestored(self.spec, self.clock.now(), lost_ns))
        return True

    def _reopen(self) -> bool:
        """Reopen with backoff; False when stopped first."""
        for delay in self.backoff.delays():
            if self.stop.wait(delay):
                return False
            try:
                self.port = open_port(self.spec, self.baudrate)
                return True
            except DeviceError:
                continue
        return False  # pragma: no cover - delays() never ends

    def _close(self) -> None:
        if self.port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self.port.close()
            self.port = None
