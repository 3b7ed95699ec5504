"""``imulog reparse``: read a session's ``/imu/raw_bytes`` again with a (fixed, or other) parser.

The recorder keeps the untouched byte stream of each port, so a parser bug can be fixed and old
drives re-read, and a recording made with the wrong ``--protocol`` (which keeps only raw bytes)
can be rescued. :func:`reparse_session` feeds the blocks of the IMU port, in order, to a fresh
parser with each block's stamp (its host receive time) as the host time, and stamps the samples
as the recorder does (:class:`~imulog.recorder.stamping.Stamper`, same options); a disconnect
gap of the port in ``/events`` resets the parser, as the recorder does when the port is back.
Every other topic (speeds, distances, events, raw bytes) and the metadata are kept; the metadata
gets the new ``protocol`` and a note.

The recorder batches the reads of a port into blocks of ``raw_batch_s``: a block's stamp is the
host time of its first read, its log time that of its last. Where the parser finds as many frames
in a block as the recording holds there, each frame gets the read time the recorder logged for it
and the stamps come out as recorded, bit for bit (:func:`_recorded_reads`). Otherwise (another
protocol, a fixed parser, a file with raw bytes only) the samples were read in between: the first
by the first read, one a period after it, the last by the last read; so they are spread back by
the period from the first read plus their count less one periods, or from the last read if that
is sooner (a backlog), as the recorder spreads the samples of one read back from it
(:func:`_read_time`; in a recording made before log times were kept, both are the first read's
time and the next block's first read ends the block), within about a period of the truth. The
stamper knows the rate from the first block on (the session's nominal rate, else the rate its
blocks hold). Sample values are exactly what the parser makes of the bytes. Gaps are counted as
``imulog info`` and the recorder count them (:func:`imulog.schemas.summary.gap_counts`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from imulog.recorder.drivers import make_parser
from imulog.recorder.drivers.frames import frames_from_samples
from imulog.recorder.outputs import check_output, write_atomically
from imulog.recorder.stamping import Stamper
from imulog.schemas import topics
from imulog.schemas.errors import InputError, SessionFileError
from imulog.schemas.events import DISCONNECT, GAP_KIND, parse_disconnect
from imulog.schemas.reader import read_session
from imulog.schemas.session import Session
from imulog.schemas.summary import gap_counts
from imulog.schemas.version import imulog_version
from imulog.schemas.writer import write_session


@dataclass
class ReparseResult:
    """What :func:`reparse_session` made of the raw bytes of ``port``."""

    port: str
    protocol: str
    blocks: int
    bytes: int
    frames: int  # IMU frames (samples with specific force)
    mag_frames: int
    incomplete: int  # samples without specific force (not written to /imu/data_raw)
    stats: dict[str, int] = field(default_factory=dict)  # parser counters, summed
    replaced: int = 0  # IMU frames the input held
    output: Path | None = None
    #: (gaps, frames missing) in the new IMU stamps and in the input's, as ``imulog info``
    #: counts them (:func:`imulog.schemas.summary.gap_counts`).
    imu_gaps: tuple[int, int] = (0, 0)
    input_gaps: tuple[int, int] = (0, 0)

    def describe(self) -> str:
        where = f"wrote {self.output}: " if self.output else ""
        return (
            f"{where}{self.frames} IMU frames and {self.mag_frames} magnetometer frames from "
            f"{self.bytes} bytes of {self.port} ({self.protocol}; the input had {self.replaced} "
            f"IMU frames, imu gaps {self.input_gaps[0]} ({self.input_gaps[1]} frames missing)); "
            f"imu gaps {self.imu_gaps[0]} ({self.imu_gaps[1]} frames missing), rejected "
            f"{self.stats.get('rejected_frames', 0)}, checksum errors "
            f"{self.stats.get('checksum_errors', 0)}, skipped {self.stats.get('skipped_bytes', 0)} "
            "bytes"
        )


def imu_port(session: Session, port: str | None = None) -> str:
    """The port whose raw bytes are the IMU's: ``port`` if given, else the recorded ``device``
    (metadata), else the only port.

    Raises:
        InputError: ``port`` is not in the file, or several ports and none is known as the IMU's.
    """
    ports = list(dict.fromkeys(session.raw_bytes.port.tolist()))
    if port is not None:
        if port not in ports:
            raise InputError("--port", f"no raw bytes from {port!r} (ports: {', '.join(ports)})")
        return port
    device = session.metadata.extra.get("device")
    if device in ports:
        return str(device)
    if len(ports) == 1:
        return ports[0]
    raise InputError("--port", f"several ports ({', '.join(ports)}): say which is the IMU's")


def _disconnects(session: Session, port: str) -> list[int]:
    """Stamps (ns) at which ``port`` was lost (the recorder's ``gap``/``disconnect`` events)."""
    ev = session.events
    return sorted(
        int(stamp)
        for stamp, kind, label, text in zip(ev.stamp_ns, ev.kind, ev.label, ev.text, strict=True)
        if kind == GAP_KIND
        and label == DISCONNECT
        and (gap := parse_disconnect(str(text))) is not None
        and gap.port == port
    )


@dataclass(frozen=True)
class _PortRates:
    """What a port's blocks hold: ``samples`` per second (Hz); ``span_ns`` the usual time from
    one block to the next; ``batched_without_ends``: the blocks are batches of reads written
    before their last read's time was kept (every log time equals its stamp, yet a block holds
    several samples and follows the one before by 50 ms or more: ``raw_batch_s`` blocks)."""

    samples: float | None
    span_ns: float
    batched_without_ends: bool = False


def _port_rates(raw: Any, blocks: np.ndarray, protocol: str, options: dict[str, Any]) -> _PortRates:
    """The samples per second of the port's blocks (a first pass of a throwaway parser), over
    the blocks that follow one another (not across a disconnect)."""
    if len(blocks) < 3:
        return _PortRates(None, 0.0)
    parser = make_parser(protocol, options)
    counts = np.array(
        [len(parser.feed(raw.data[i], int(raw.stamp_ns[i]))) for i in blocks.tolist()]
    )
    spans = np.diff(raw.stamp_ns[blocks]).astype(np.float64)  # block to block (ns)
    usual = float(np.median(spans))
    kept = spans <= 3 * usual
    total_s = float(spans[kept].sum()) / 1e9
    samples = float(counts[:-1][kept].sum()) / total_s if total_s > 0 else 0.0
    old = bool(
        np.array_equal(raw.log_ns[blocks], raw.stamp_ns[blocks])
        and np.median(counts) >= 2
        and usual >= 50e6
    )
    return _PortRates(samples or None, usual, old)


def _block_end(raw: Any, blocks: np.ndarray, k: int, rates: _PortRates) -> int:
    """The host time (ns) of the last read of block ``blocks[k]``: its log time; in batches
    written before that was kept (:class:`_PortRates`), the next block's first read when it
    follows at the usual pace (the block's reads came before it)."""
    i = int(blocks[k])
    first, last = int(raw.stamp_ns[i]), int(raw.log_ns[i])
    if last > first or not rates.batched_without_ends or k + 1 >= len(blocks):
        return max(last, first)
    following = int(raw.stamp_ns[blocks[k + 1]])
    return following if following - first <= 3 * rates.span_ns else first


def _read_time(first_ns: int, end_ns: int, count: int, period_ns: float | None) -> int:
    """The host time (ns) the recorder's stamper would spread a block's ``count`` samples back
    from: they were read between its first read (``first_ns``, which completed the first) and its
    last (``end_ns``). Arriving one a period, the last came ``(count - 1)`` periods after the
    first, or by ``end_ns`` if that is sooner (a backlog that the first read took at once)."""
    if period_ns is None or count < 1:
        return end_ns
    return min(
        end_ns, first_ns + int((count - 1) * period_ns)
    )  # int: ns since 1970 in a float lose digits


def _recorded_reads(
    batch: list[Any], recorded_ns: np.ndarray, first_ns: int, end_ns: int
) -> np.ndarray | None:
    """The host time (ns) of the read that completed each sample of one block: the log times of
    the recorded IMU frames within the block's reads (``recorded_ns``, sorted), where the parser
    finds as many frames in the block as were recorded there. The stamper spreads each read's
    samples back from it, so the stamps come out as recorded, gaps included. A sample without
    specific force goes with the next frame's read. None where the counts differ (another
    protocol, a fixed parser bug): the block's model (:func:`_read_time`) applies."""
    lo = int(np.searchsorted(recorded_ns, first_ns, side="left"))
    hi = int(np.searchsorted(recorded_ns, end_ns, side="right"))
    complete = [j for j, s in enumerate(batch) if s.specific_force is not None]
    if not complete or len(complete) != hi - lo:
        return None
    at = np.minimum(np.searchsorted(complete, np.arange(len(batch))), len(complete) - 1)
    return recorded_ns[lo:hi][at]


def reparse_session(
    session: Session,
    protocol: str,
    parser_options: dict[str, Any] | None = None,
    *,
    port: str | None = None,
    device_clock: bool = False,
) -> tuple[Session, ReparseResult]:
    """``session`` with its IMU and magnetometer frames parsed again from its raw bytes.

    ``rate_hz`` for the stamper is the session's nominal rate (metadata), as when recording.

    Raises:
        SessionFileError: the session has no raw bytes (names its file).
        InputError: the port is unknown or ambiguous, bad parser options, or not one frame of
            ``protocol`` in the port's bytes.
    """
    raw = session.raw_bytes
    if len(raw) == 0:
        raise SessionFileError(
            session.path or "session", f"no {topics.RAW_BYTES} messages: nothing to re-read"
        )
    name = imu_port(session, port)
    options = dict(parser_options or {})
    parser = make_parser(protocol, options)
    gaps = _disconnects(session, name)
    mine = np.flatnonzero(raw.port == name)  # blocks are sorted by stamp
    rates = _port_rates(raw, mine, protocol, options)
    rate_hz = session.metadata.rate_hz or rates.samples
    period_ns = 1e9 / rate_hz if rate_hz else None
    # Over a recording's own frames the stamper measures the rate as the recorder's did (unless
    # it was given one), from the same reads (:func:`_recorded_reads`).
    stamper = Stamper(
        session.metadata.rate_hz if len(session.imu) else rate_hz, device_clock=device_clock
    )
    recorded_reads = np.sort(session.imu.log_ns)
    stamps: list[int] = []
    samples: list[Any] = []
    n_bytes = 0
    for k, i in enumerate(mine.tolist()):
        host_ns, data = int(raw.stamp_ns[i]), raw.data[i]
        if gaps and host_ns > gaps[0]:  # the port came back: a new stream
            while gaps and host_ns > gaps[0]:
                gaps.pop(0)
            parser.reset()
        n_bytes += len(data)
        batch = parser.feed(data, host_ns)
        end_ns = _block_end(raw, mine, k, rates)
        reads = _recorded_reads(batch, recorded_reads, host_ns, end_ns)
        if reads is not None:
            batch = [replace(s, host_ns=int(t)) for s, t in zip(batch, reads, strict=True)]
            stamps.extend(stamper.stamp_batch(batch))
            samples.extend(batch)
            continue
        read_ns = _read_time(host_ns, end_ns, len(batch), period_ns)
        stamps.extend(stamper.stamp_batch([replace(s, host_ns=read_ns) for s in batch]))
        # log time: the block's last read, which the recording holds (the samples' own is not)
        last_ns = max(int(raw.log_ns[i]), host_ns)
        samples.extend(replace(s, host_ns=last_ns) for s in batch)
    stats = {key: int(value) for key, value in vars(parser.stats).items()}
    if not samples:
        raise InputError(
            "--protocol",
            f"no {protocol} frames in {n_bytes} bytes from {name}: wrong --protocol"
            + (" or --columns?" if protocol == "csv" else "?"),
        )
    new_imu, new_mag = frames_from_samples(samples, stamps)
    old = session.metadata
    note = f"reparsed from {topics.RAW_BYTES} of {name} as {protocol} by imulog {imulog_version()}"
    if old.protocol and old.protocol != protocol:
        note += f" (recorded as {old.protocol})"
    metadata = replace(
        old,
        protocol=protocol,
        sensor=old.sensor if old.sensor and old.sensor != old.protocol else protocol,
        notes=f"{old.notes}; {note}" if old.notes else note,
        extra=dict(old.extra),
    )
    result = ReparseResult(
        port=name,
        protocol=protocol,
        blocks=len(mine),
        bytes=n_bytes,
        frames=len(new_imu),
        mag_frames=len(new_mag),
        incomplete=len(samples) - len(new_imu),
        stats=stats,
        replaced=len(session.imu),
        imu_gaps=gap_counts(new_imu.stamp_ns),
        input_gaps=gap_counts(session.imu.stamp_ns),
    )
    return replace(session, metadata=metadata, imu=new_imu, mag=new_mag, loss=None), result


def reparse(
    path: str | Path,
    output: str | Path,
    protocol: str,
    parser_options: dict[str, Any] | None = None,
    *,
    port: str | None = None,
    device_clock: bool = False,
    force: bool = False,
) -> ReparseResult:
    """Read ``path`` with its raw bytes, :func:`reparse_session` it, write the result to ``output``.

    Raises:
        SessionFileError: ``path`` cannot be read or has no raw bytes; ``output`` is ``path``,
            does not end in ``.mcap``, exists (without ``force``) or cannot be written.
        InputError: see :func:`reparse_session`.
    """
    source, out = Path(path), Path(output)
    if out.exists() and out.resolve() == source.resolve():
        raise SessionFileError(out, "the output must not overwrite the input")
    check_output(out, force=force)
    session = read_session(source, raw_bytes=True, require_imu=False)
    new, result = reparse_session(
        session, protocol, parser_options, port=port, device_clock=device_clock
    )
    write_atomically(out, lambda tmp: write_session(tmp, new))
    result.output = out
    return result


__all__ = ["ReparseResult", "imu_port", "reparse", "reparse_session"]
