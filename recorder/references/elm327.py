"""ELM327 OBD-II adapter: a sans-I/O client, the PID table and an adapter emulator.

Stack (as in python-OBD): the loop is the transport (write the command, read until ``>``);
:func:`reply_lines` turns a reply into lines; :func:`parse_reply` classifies them; the PID table
:data:`PIDS` holds pure ``bytes -> value`` decoders.

:class:`Elm327Client` decides what to send: ``ATZ`` (then waits ``reset_wait_s``), ``ATE0``,
``ATL0``, ``ATS0``, ``ATH0``, ``ATSP0``, the ``0100`` and ``01A0`` support bitmaps, then ``010D``
as fast as the adapter answers and ``01A6`` every ``odometer_every`` polls where the ``01A0``
bitmap lists it. It never sends before the prompt and never sends an empty line. The loop::

    client = Elm327Client(port)
    while recording:
        cmd = client.next_command(now_ns())        # None while a reply is pending or waiting
        if cmd:
            ser.write(cmd)
        data = ser.read(256)                       # finite timeout
        for reading in client.feed(data, now_ns()):
            ...                                    # Reading on /vehicle/obd_speed, ...
        if client.deadline_ns is not None and now_ns() > client.deadline_ns:
            client.on_timeout(now_ns())

Replies that are not data: ``SEARCHING...`` (dropped, the data follows), ``NO DATA`` (counted),
``STOPPED`` (the command is sent again), ``?`` (an AT command the clone lacks is skipped; ``010D1``
falls back to ``010D``; ``01A6`` is dropped), ``UNABLE TO CONNECT`` / ``CAN ERROR`` / ``BUS
INIT...ERROR`` (retried after ``retry_s``: the ignition may be off), ``BUFFER FULL`` (counted).
Echo and spaces on or off, CAN headers on, NUL bytes and several ECUs answering are tolerated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from imulog.schemas import topics
from imulog.schemas.errors import DeviceError
from imulog.schemas.units import MPS_PER_KMH, kmh_to_mps, mps_to_kmh

from .readings import Reading, ReferenceStats

PROMPT = b">"
INIT_COMMANDS = ("ATZ", "ATE0", "ATL0", "ATS0", "ATH0", "ATSP0")
ERROR_REPLIES = (
    "?",
    "STOPPED",
    "UNABLE TO CONNECT",
    "CAN ERROR",
    "BUFFER FULL",
    "BUS ERROR",
    "BUS BUSY",
    "DATA ERROR",
    "FB ERROR",
    "LV RESET",
    "ACT ALERT",
    "ERR",
)


# --- decoders: pure functions bytes -> value ------------------------------------------------


def decode_speed(data: bytes) -> float:
    """PID 0x0D vehicle speed: A km/h (0-255 km/h) -> m/s."""
    return kmh_to_mps(data[0])


def decode_odometer(data: bytes) -> float:
    """PID 0xA6 odometer: (A 2^24 + B 2^16 + C 2^8 + D) / 10 km (0-429,496,729.5 km) -> m."""
    return int.from_bytes(data[:4], "big") * 100.0


def decode_bitmap(data: bytes) -> int:
    """PIDs 0x00, 0x20, ... 0xA0 support bitmap: a 32-bit integer, MSB = PID base + 1."""
    return int.from_bytes(data[:4], "big")


def supports(bitmap: int, base: int, pid: int) -> bool:
    """Whether the bitmap of PID ``base`` (0x00, 0x20, ...) lists ``pid`` (base+1 ... base+32)."""
    return base < pid <= base + 32 and bool(bitmap >> (32 - (pid - base)) & 1)


@dataclass(frozen=True)
class Pid:
    """One row of the PID table (mode 01)."""

    pid: int
    name: str
    n_bytes: int
    decoder: Callable[[bytes], float]
    unit: str
    resolution: float


PIDS: dict[int, Pid] = {
    p.pid: p
    for p in (
        Pid(0x00, "pids_01_20", 4, decode_bitmap, "bitmap", 1),
        Pid(0x0D, "speed", 1, decode_speed, "m/s", MPS_PER_KMH),
        Pid(0xA0, "pids_a1_c0", 4, decode_bitmap, "bitmap", 1),
        Pid(0xA6, "odometer", 4, decode_odometer, "m", 100.0),
    )
}


# --- reply parsing --------------------------------------------------------------------------


def reply_lines(raw: bytes, command: str | None = None) -> list[str]:
    """Split a reply (without the prompt) into stripped, non-empty lines, dropping NULs, the echo
    of ``command`` and ``SEARCHING...`` / ``BUS INIT: ...OK`` progress lines."""
    text = raw.replace(b"\x00", b"").decode("ascii", errors="replace").upper()
    lines = [ln.strip() for ln in text.replace("\n", "\r").split("\r")]
    lines = [ln for ln in lines if ln]
    echo = command.replace(" ", "").upper() if command else None
    if lines and echo and lines[0].replace(" ", "") == echo:
        lines = lines[1:]
    out = []
    for ln in lines:
        if ln.startswith("SEARCHING"):
            continue
        if ln.startswith("BUS INIT"):
            rest = ln.split("OK", 1)
            if len(rest) == 2 and "ERROR" not in ln:
                ln = rest[1].strip()
                if not ln:
                    continue
        out.append(ln)
    return out


def find_pid_data(lines: list[str], pid: int) -> bytes | None:
    """The data bytes of the first line answering mode 01 ``pid`` (``41 PID ...``), or None.

    Accepts spaces on or off and 11-bit (3 hex) or 29-bit (8 hex) CAN headers with a length byte.
    """
    row = PIDS.get(pid)
    want = f"41{pid:02X}"
    for ln in lines:
        hexs = ln.replace(" ", "")
        if not hexs or any(c not in "0123456789ABCDEF" for c in hexs):
            continue
        for off in (0, 5, 10):
            if hexs[off : off + 4] == want:
                data = hexs[off + 4 :]
                n = row.n_bytes if row else len(data) // 2
                if len(data) >= 2 * n:
                    return bytes.fromhex(data[: 2 * n])
    return None


def classify(lines: list[str]) -> str | None:
    """The first non-data status of a reply (``NO DATA``, ``?``, ``STOPPED``, ...), or None."""
    for ln in lines:
        if ln.startswith("NO DATA"):
            return "NO DATA"
        if "ERROR" in ln and ln.startswith("BUS INIT"):
            return "UNABLE TO CONNECT"
        for e in ERROR_REPLIES:
            if ln == e or ln.startswith(e + " ") or (e != "?" and ln.startswith(e)):
                return e
    return None


# --- the client -----------------------------------------------------------------------------


class Elm327Client:
    """ELM327 sans-I/O client: what to send next, and the readings in each reply."""

    name = "elm327"

    def __init__(
        self,
        port: str = "obd",
        *,
        odometer_every: int = 10,
        reply_count: bool = True,
        reset_wait_s: float = 1.0,
        retry_s: float = 1.0,
        timeout_s: float = 2.0,
        search_timeout_s: float = 15.0,
        max_reply: int = 4096,
    ) -> None:
        if odometer_every < 1:
            raise ValueError(f"odometer_every must be >= 1, got {odometer_every}")
        self.port = port
        self.odometer_every = odometer_every
        self.reply_count = reply_count
        self.reset_wait_ns = int(reset_wait_s * 1e9)
        self.retry_ns = int(retry_s * 1e9)
        self.timeout_ns = int(timeout_s * 1e9)
        self.search_timeout_ns = int(search_timeout_s * 1e9)
        self.max_reply = max_reply
        self.stats = ReferenceStats()
        self.buf = bytearray()
        self.pending: str | None = None
        self.deadline_ns: int | None = None
        self.not_before_ns = 0
        self.step = 0  # index into INIT_COMMANDS, then the bitmap and polling phases
        self.state = "init"
        self.speed_supported: bool | None = None
        self.odometer_supported: bool | None = None
        self.polls = 0
        self.searched = False
        self.last_status: str | None = None

    # -- what to send

    def next_command(self, now_ns: int) -> bytes | None:
        """The command to write now (ASCII + CR), or None while a reply is pending or waiting."""
        if self.pending is not None or now_ns < self.not_before_ns:
            return None
        cmd = self._choose()
        self.pending = cmd
        first_query = not self.searched and not cmd.startswith("AT")
        self.deadline_ns = now_ns + (self.search_timeout_ns if first_query else self.timeout_ns)
        if cmd == "ATZ":
            self.deadline_ns = now_ns + max(self.timeout_ns, 5_000_000_000)
        return cmd.encode("ascii") + b"\r"

    def _choose(self) -> str:
        if self.state == "init":
            return INIT_COMMANDS[self.step]
        if self.state == "bitmap00":
            return "0100"
        if self.state == "bitmapA0":
            return "01A0"
        self.polls += 1
        if self.odometer_supported and self.polls % self.odometer_every == 0:
            return "01A61" if self.reply_count else "01A6"
        return "010D1" if self.reply_count else "010D"

    # -- what came back

    def feed(self, data: bytes, host_ns: int) -> list[Reading]:
        """Consume adapter bytes received at ``host_ns``; return readings of completed replies.

        Raises:
            DeviceError: the vehicle's 0100 bitmap says it does not report speed (PID 0x0D).
        """
        out: list[Reading] = []
        self.buf += data
        while True:
            i = self.buf.find(PROMPT)
            if i < 0:
                if len(self.buf) > self.max_reply:
                    self.stats.skipped_bytes += len(self.buf)
                    self.stats.rejected += 1
                    self.buf.clear()
                break
            raw = bytes(self.buf[:i])
            del self.buf[: i + 1]
            if self.pending is None:
                self.stats.skipped_bytes += len(raw)  # unsolicited (power-up banner, ...)
                continue
            out.extend(self._handle(raw, host_ns))
        return out

    def on_timeout(self, now_ns: int) -> None:
        """No prompt before ``deadline_ns``: count it and start again from ``ATZ``."""
        self.stats.timeouts += 1
        self.stats.skipped_bytes += len(self.buf)
        self.buf.clear()
        self._restart(now_ns)

    def _restart(self, now_ns: int) -> None:
        self.pending = None
        self.deadline_ns = None
        self.state, self.step = "init", 0
        self.searched = False
        self.not_before_ns = now_ns

    def _done(self, host_ns: int, wait_ns: int = 0) -> None:
        self.pending = None
        self.deadline_ns = None
        self.not_before_ns = host_ns + wait_ns

    def _handle(self, raw: bytes, host_ns: int) -> list[Reading]:
        cmd = self.pending or ""
        lines = reply_lines(raw, cmd)
        status = classify(lines)
        self.last_status = status
        if not cmd.startswith("AT"):
            self.searched = True
        if self.state == "init":
            if status == "STOPPED":
                self.stats.errors += 1
                self._done(host_ns)
                return []
            if status is not None:
                self.stats.errors += 1  # e.g. a clone without ATL0: carry on
            else:
                self.stats.replies += 1
            self.step += 1
            if self.step == len(INIT_COMMANDS):
                self.state = "bitmap00"
            self._done(host_ns, self.reset_wait_ns if cmd == "ATZ" else 0)
            return []
        pid = int(cmd[2:4], 16)
        data = find_pid_data(lines, pid)
        if data is None:
            return self._no_value(cmd, pid, status, host_ns)
        self.stats.replies += 1
        self._done(host_ns)
        if pid == 0x00:
            self.speed_supported = supports(decode_bitmap(data), 0x00, 0x0D)
            if not self.speed_supported:
                raise DeviceError(self.port, "the vehicle does not report speed (PID 0x0D)")
            self.state = "bitmapA0"
            return []
        if pid == 0xA0:
            self.odometer_supported = supports(decode_bitmap(data), 0xA0, 0xA6)
            self.state = "poll"
            return []
        row = PIDS[pid]
        value = row.decoder(data)
        self.stats.readings += 1
        topic = topics.OBD_SPEED if pid == 0x0D else topics.ODOMETER
        return [Reading(topic, host_ns, value, row.resolution, "obd", host_ns)]

    def _no_value(self, cmd: str, pid: int, status: str | None, host_ns: int) -> list[Reading]:
        if status == "NO DATA":
            self.stats.no_data += 1
        elif status is None:
            self.stats.rejected += 1
        else:
            self.stats.errors += 1
        if self.state == "bitmapA0" and status in ("NO DATA", "?", None):
            self.odometer_supported = False
            self.state = "poll"
            self._done(host_ns)
        elif status == "?" and len(cmd) == 5:
            self.reply_count = False  # the adapter does not take the reply count
            self._done(host_ns)
        elif status == "?" and pid == 0xA6:
            self.odometer_supported = False
            self._done(host_ns)
        elif self.state == "bitmap00" and status != "STOPPED":
            self.searched = False
            self._done(host_ns, self.retry_ns)  # no answer yet (ignition off?): ask again
        elif status in ("UNABLE TO CONNECT", "CAN ERROR", "BUS ERROR", "BUS BUSY"):
            self.searched = False
            self._done(host_ns, self.retry_ns)
        else:
            self._done(host_ns)
        if status == "STOPPED" and self.state == "poll":
            self.polls -= 1  # the same poll again
        return []


# --- the emulator ---------------------------------------------------------------------------


class Elm327Emulator:
    """A sans-I/O ELM327 with a car behind it: feed command bytes, get reply bytes (ending ``>``).

    Set ``speed_mps``, ``odometer_m`` and ``engine_on`` as the simulated drive goes. Supports
    ``ATZ``, ``ATI``, ``ATD``, ``ATE0/1``, ``ATL0/1``, ``ATS0/1``, ``ATH0/1``, ``ATSPn``, ``ATRV``,
    ``AT@1``; mode 01 PIDs 00, 20, 40, 60, 80, A0 (bitmaps), 0D and A6 (if
    ``odometer_supported``), with an optional reply count (``010D1``). The first OBD query after a
    reset or ``ATSP`` answers ``SEARCHING...`` first; with the engine off OBD queries answer
    ``NO DATA``. An empty line repeats the last command, as on the real chip. Speed is sent in
    whole km/h (rounded), the odometer in 0.1 km (truncated).
    """

    def __init__(
        self,
        *,
        speed_mps: float = 0.0,
        odometer_m: float = 0.0,
        engine_on: bool = True,
        odometer_supported: bool = True,
        version: str = "ELM327 v1.5",
    ) -> None:
        self.speed_mps = speed_mps
        self.odometer_m = odometer_m
        self.engine_on = engine_on
        self.odometer_supported = odometer_supported
        self.version = version
        self.buf = bytearray()
        self.last = ""
        self._defaults()

    def _defaults(self) -> None:
        self.echo, self.linefeeds, self.spaces, self.headers = True, True, True, False
        self.searched = False

    def feed(self, data: bytes) -> bytes:
        """Consume command bytes; return the replies of every command completed by a CR."""
        self.buf += data
        out = bytearray()
        while (i := self.buf.find(b"\r")) >= 0:
            line = self.buf[:i].decode("ascii", errors="replace")
            del self.buf[: i + 1]
            out += self._reply(line)
        if len(self.buf) > 64:  # the chip's line buffer overflows: it answers "?"
            self.buf.clear()
            out += self._format(["?"])
        return bytes(out)

    def _format(self, lines: list[str], echo: str | None = None) -> bytes:
        eol = "\r\n" if self.linefeeds else "\r"
        head = echo + eol if echo is not None and self.echo else ""
        return (head + eol.join(lines) + eol + eol + ">").encode("ascii")

    def _reply(self, line: str) -> bytes:
        echo = line
        cmd = line.replace(" ", "").upper()
        if not cmd:
            cmd = self.last
        self.last = cmd
        if not cmd:
            return self._format(["?"], echo)
        if cmd.startswith("AT"):
            return self._at(cmd[2:], echo)
        return self._obd(cmd, echo)

    def _at(self, at: str, echo: str) -> bytes:
        flags = {"E": "echo", "L": "linefeeds", "S": "spaces", "H": "headers"}
        if at == "Z":
            self._defaults()
            return self._format(["", self.version], echo)
        if at == "I":
            return self._format([self.version], echo)
        if at == "D":
            self._defaults()
            return self._format(["OK"], echo)
        if at == "RV":
            return self._format(["12.6V"], echo)
        if at == "@1":
            return self._format(["OBDII to RS232 Interpreter"], echo)
        if len(at) == 2 and at[0] in flags and at[1] in "01":
            if at[0] == "E":
                out = self._format(["OK"], echo)  # the echo of ATE0 itself is still sent
                self.echo = at[1] == "1"
                return out
            setattr(self, flags[at[0]], at[1] == "1")
            return self._format(["OK"], echo)
        if at.startswith("SP") and len(at) == 3 and at[2] in "0123456789ABC":
            self.searched = False
            return self._format(["OK"], echo)
        return self._format(["?"], echo)

    def _obd(self, cmd: str, echo: str) -> bytes:
        if len(cmd) not in (4, 5) or any(c not in "0123456789ABCDEF" for c in cmd):
            return self._format(["?"], echo)
        lines = [] if self.searched else ["SEARCHING..."]
        self.searched = True
        mode, pid = cmd[0:2], int(cmd[2:4], 16)
        data = self._pid(pid) if mode == "01" and self.engine_on else None
        if data is None:
            return self._format([*lines, "NO DATA"], echo)
        payload = bytes([0x41, pid]) + data
        sep = " " if self.spaces else ""
        text = sep.join(f"{b:02X}" for b in payload) + sep
        if self.headers:
            text = sep.join(["7E8", f"{len(payload):02X}", text])
        return self._format([*lines, text], echo)

    def _pid(self, pid: int) -> bytes | None:
        if pid % 0x20 == 0 and pid <= 0xA0:
            supported = {0x0D} | ({0xA6} if self.odometer_supported else set())
            supported |= {p + 0x20 for p in (0x00, 0x20, 0x40, 0x60, 0x80)}
            bits = sum(1 << (32 - (p - pid)) for p in supported if pid < p <= pid + 32)
            return bits.to_bytes(4, "big")
        if pid == 0x0D:
            return bytes([max(0, min(255, round(mps_to_kmh(self.speed_mps))))])
        if pid == 0xA6 and self.odometer_supported:
            return max(0, min(2**32 - 1, int(self.odometer_m / 100.0))).to_bytes(4, "big")
        return None
