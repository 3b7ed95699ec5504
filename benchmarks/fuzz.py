"""Fuzzing: the session reader under damaged files, and the serial drivers under line faults.

    python -m benchmarks.fuzz --files 10000        # mutated copies of samples/*.mcap
    python -m benchmarks.fuzz --serial             # the serial fault matrix (through real ptys)

Files: each case takes one sample session, damages it one way (a bit flip anywhere or in chunk
data, an overwrite, a truncation, a zeroed region, an edit of a message index or of a record's
length or header fields, a duplicated or deleted record, appended bytes, or several of these at
once), writes it and reads it with :func:`imulog.schemas.read_session` in a worker process with a
time limit. What the reader returns is held against what it returns for the undamaged file:

- ``crash``: an exception that is not an ``ImulogError`` (or the worker died);
- ``hang``: no answer within ``--timeout`` seconds;
- ``memory``: a ``MemoryError``, or the worker's peak RSS grew by more than ``--memory-mb``;
- ``wrong``: a returned message (IMU, magnetometer, speed, distance, event, raw bytes) that is not
  in the undamaged file, or one returned more often than it is there (a duplicate);
- ``silent loss``: messages missing and ``session.loss`` saying nothing;
- ``error``: an ``ImulogError`` (a file that cannot be used: an acceptable answer), and whether
  its message is one line.

It prints a table per kind of damage, and for bit flips in chunk data the IMU frames kept per
file (median and worst). The cases depend on ``--seed`` only, so two versions of the reader can
be compared on the same damaged files (run it with another ``imulog`` on ``PYTHONPATH``).

Serial: every IMU protocol with a checksum (``witmotion``, ``vectornav``, ``imucsv``) streams a
sample drive through :class:`imulog.recorder.simulation.emulator.Emulator` on a pseudo-terminal with line
faults (bit flips 0.1/1/5 %, dropped bytes 0.1/1 %, garbage bursts); the parser reads the pty
through pyserial. A sample is *kept* when it equals the clean stream's sample at its place; a
*wrong* sample is one the parser accepted whose values differ from every clean sample near it.
"""

from __future__ import annotations

import argparse
import collections
import multiprocessing as mp
import os
import resource
import struct
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
SAMPLES = HERE.parent / "samples"
#: Sample sessions the cases are made from, with their weights.
SAMPLE_FILES = (
    ("drive_40kmh.mcap", 3.0),
    ("drive_60kmh.mcap", 3.0),
    ("drive_75kmh.mcap", 3.0),
    ("real/comma2k19_rav4_seg40.mcap", 3.0),
    ("calibration.mcap", 0.5),
)
OP_CHUNK, OP_MESSAGE_INDEX, OP_DATA_END = 0x06, 0x07, 0x0F
MAGIC_LEN = 8


# ---- the layout of a valid file --------------------------------------------------------------
@dataclass
class Record:
    """One top-level record of a valid MCAP file: its offset, opcode and body length (bytes)."""

    pos: int
    opcode: int
    length: int

    @property
    def end(self) -> int:
        return self.pos + 9 + self.length


@dataclass
class Layout:
    """Where things are in a valid file (data section records only, then the summary start)."""

    records: list[Record]
    data_end: int  # offset of the DataEnd record
    chunk_ranges: dict[int, tuple[int, int]] = field(default_factory=dict)

    def of(self, opcode: int) -> list[Record]:
        return [r for r in self.records if r.opcode == opcode]

    def chunk_data(self, chunk: Record, data: bytes) -> tuple[int, int]:
        """File offsets ``[start, stop)`` of a chunk record's compressed records (in the
        undamaged file)."""
        return self.chunk_ranges[chunk.pos]

    def with_indexes(self, k: int) -> tuple[int, int]:
        """Offsets ``[start, stop)`` of record ``k`` and, for a chunk, the message indexes after it."""
        r = self.records[k]
        stop = r.end
        if r.opcode == OP_CHUNK:
            for nxt in self.records[k + 1 :]:
                if nxt.opcode != OP_MESSAGE_INDEX:
                    break
                stop = nxt.end
        return r.pos, stop


def layout(data: bytes) -> Layout:
    """The data section records of a valid MCAP file."""
    pos, records = MAGIC_LEN, []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        records.append(Record(pos, opcode, length))
        if opcode == OP_DATA_END:
            ranges = {}
            for r in records:
                if r.opcode == OP_CHUNK:
                    p = r.pos + 9 + 8 + 8 + 8 + 4
                    (n,) = struct.unpack_from("<I", data, p)
                    (clen,) = struct.unpack_from("<Q", data, p + 4 + n)
                    ranges[r.pos] = (p + 4 + n + 8, p + 4 + n + 8 + clen)
            return Layout(records, pos, ranges)
        pos += 9 + length
    raise ValueError("not a complete MCAP file")


# ---- mutations ---------------------------------------------------------------------------------
def _flip(buf: bytearray, pos: int, rng: np.random.Generator) -> None:
    buf[pos] ^= 1 << int(rng.integers(0, 8))


def _bitflip(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    buf = bytearray(data)
    _flip(buf, int(rng.integers(0, len(buf))), rng)
    return bytes(buf)


def _bitflip_chunk(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    chunks = lay.of(OP_CHUNK)
    start, stop = lay.chunk_data(chunks[int(rng.integers(0, len(chunks)))], data)
    buf = bytearray(data)
    _flip(buf, int(rng.integers(start, stop)), rng)
    return bytes(buf)


def _overwrite(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    n = int(rng.integers(1, 65))
    pos = int(rng.integers(0, len(data) - n))
    return data[:pos] + rng.integers(0, 256, n, dtype=np.uint8).tobytes() + data[pos + n :]


def _truncate(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    return data[: int(rng.integers(0, len(data)))]


def _zero(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    n = int(rng.integers(1, 8193))
    pos = int(rng.integers(0, max(len(data) - n, 1)))
    return data[:pos] + bytes(min(n, len(data) - pos)) + data[pos + n :]


def _index_edit(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    """One edit of a message index record: an entry's offset or log time (a bit, or any value), the
    record's channel id, or two entries' offsets swapped."""
    indexes = [r for r in lay.of(OP_MESSAGE_INDEX) if r.length > 6]
    r = indexes[int(rng.integers(0, len(indexes)))]
    buf = bytearray(data)
    body = r.pos + 9
    n = (r.length - 6) // 16
    e = int(rng.integers(0, n))
    what = int(rng.integers(0, 6))
    if what == 0:  # a bit of an offset
        _flip(buf, body + 6 + 16 * e + 8 + int(rng.integers(0, 8)), rng)
    elif what == 1:  # an offset anywhere in the chunk (or past it)
        struct.pack_into("<Q", buf, body + 6 + 16 * e + 8, int(rng.integers(0, 1 << 17)))
    elif what == 2:  # a bit of a log time
        _flip(buf, body + 6 + 16 * e + int(rng.integers(0, 8)), rng)
    elif what == 3:  # a bit of the channel id
        _flip(buf, body + int(rng.integers(0, 2)), rng)
    elif what == 4 and n > 1:  # two entries' offsets swapped
        f = int(rng.integers(0, n))
        a, b = body + 6 + 16 * e + 8, body + 6 + 16 * f + 8
        buf[a : a + 8], buf[b : b + 8] = data[b : b + 8], data[a : a + 8]
    else:  # a bit of the entries' byte length
        _flip(buf, body + 2 + int(rng.integers(0, 4)), rng)
    return bytes(buf)


def _length_edit(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    """One edit of a length or header field: a record's length (a bit, a small step, any value), or
    a chunk's uncompressed size, CRC, compression name length, compressed size or times."""
    buf = bytearray(data)
    what = int(rng.integers(0, 3))
    if what < 2:
        r = lay.records[int(rng.integers(0, len(lay.records)))]
        if what == 0:
            _flip(buf, r.pos + 1 + int(rng.integers(0, 8)), rng)
        else:
            step = int(rng.choice([-16, -8, -1, 1, 8, 16, 1 << 20, 1 << 40]))
            struct.pack_into("<Q", buf, r.pos + 1, max(r.length + step, 0) % (1 << 64))
        return bytes(buf)
    chunks = lay.of(OP_CHUNK)
    c = chunks[int(rng.integers(0, len(chunks)))]
    body = c.pos + 9
    field_at = [body, body + 8, body + 16, body + 24, body + 28, lay.chunk_data(c, data)[0] - 8]
    widths = [8, 8, 8, 4, 4, 8]
    i = int(rng.integers(0, len(field_at)))
    if rng.random() < 0.5:
        _flip(buf, field_at[i] + int(rng.integers(0, widths[i])), rng)
    else:
        value = int(rng.integers(0, 1 << 62)) % (1 << (8 * widths[i]))
        buf[field_at[i] : field_at[i] + widths[i]] = value.to_bytes(widths[i], "little")
    return bytes(buf)


def _duplicate(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    k = int(rng.integers(1, len(lay.records)))
    start, stop = lay.with_indexes(k)
    return data[:stop] + data[start:stop] + data[stop:]


def _delete(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    k = int(rng.integers(1, len(lay.records)))
    start, stop = lay.records[k].pos, lay.records[k].end
    if rng.random() < 0.5:
        start, stop = lay.with_indexes(k)
    return data[:start] + data[stop:]


def _append(data: bytes, lay: Layout, rng: np.random.Generator) -> bytes:
    n = int(rng.integers(1, 1 << 18))
    tail = bytes(n) if rng.random() < 0.5 else rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    return data + tail


SINGLE: dict[str, Callable[[bytes, Layout, np.random.Generator], bytes]] = {
    "bitflip": _bitflip,
    "bitflip_chunk_data": _bitflip_chunk,
    "overwrite": _overwrite,
    "truncate": _truncate,
    "zero": _zero,
    "index_edit": _index_edit,
    "length_edit": _length_edit,
    "duplicate": _duplicate,
    "delete": _delete,
    "append": _append,
}
#: Kinds of damage and their weights; ``multi`` applies 2-5 in-place kinds at once.
KINDS = {**{k: 1.0 for k in SINGLE}, "bitflip_chunk_data": 2.0, "multi": 1.5}
_IN_PLACE = ("bitflip", "bitflip_chunk_data", "overwrite", "zero", "index_edit", "length_edit")


def mutate(data: bytes, lay: Layout, kind: str, rng: np.random.Generator) -> bytes:
    """``data`` damaged one way (``kind`` of :data:`KINDS`)."""
    if kind != "multi":
        return SINGLE[kind](data, lay, rng)
    for name in rng.choice(_IN_PLACE, int(rng.integers(2, 6))):
        data = SINGLE[str(name)](data, lay, rng)
    return data


@dataclass(frozen=True)
class Case:
    """One damaged file: which sample, which damage; everything follows from ``seed`` and ``index``."""

    index: int
    sample: str
    kind: str
    seed: int

    def rng(self) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.index])


def cases(n: int, seed: int = 0) -> list[Case]:
    """``n`` cases, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    names = [s for s, _ in SAMPLE_FILES]
    weights = np.array([w for _, w in SAMPLE_FILES])
    kinds = list(KINDS)
    kw = np.array([KINDS[k] for k in kinds])
    picked = rng.choice(len(names), n, p=weights / weights.sum())
    kind = rng.choice(len(kinds), n, p=kw / kw.sum())
    return [Case(i, names[int(picked[i])], kinds[int(kind[i])], seed) for i in range(n)]


# ---- what a read returned, against the undamaged file --------------------------------------------
_MIX = np.array(
    [
        0x9E3779B97F4A7C15,
        0xC2B2AE3D27D4EB4F,
        0x165667B19E3779F9,
        0xD6E8FEB86659FD93,
        0xFF51AFD7ED558CCD,
        0xC4CEB9FE1A85EC53,
        0x94D049BB133111EB,
        0xBF58476D1CE4E5B9,
    ],
    dtype=np.uint64,
)


def _row_hashes(*columns: np.ndarray) -> np.ndarray:
    """One uint64 per row of the given columns (int64 (n,) or float64 (n, k)), bit-exact."""
    n = len(columns[0])
    parts = [
        np.ascontiguousarray(c).reshape(n, c.size // n if n else 1).view(np.uint64) for c in columns
    ]
    bits = np.concatenate(parts, axis=1)
    h = np.zeros(len(bits), dtype=np.uint64)
    with np.errstate(over="ignore"):
        for j in range(bits.shape[1]):
            h ^= bits[:, j] * _MIX[j % len(_MIX)] + np.uint64(j)
            h = (h ^ (h >> np.uint64(29))) * _MIX[(j + 3) % len(_MIX)]
    return h


def fingerprint(session: Any) -> dict[str, collections.Counter]:
    """Every message of a session as a multiset of row fingerprints, per topic."""
    out: dict[str, collections.Counter] = {}
    imu = session.imu
    out["/imu/data_raw"] = collections.Counter(
        _row_hashes(imu.stamp_ns, imu.log_ns, imu.specific_force, imu.angular_rate).tolist()
    )
    mag = session.mag
    out["/imu/mag"] = collections.Counter(
        _row_hashes(mag.stamp_ns, mag.log_ns, mag.magnetic_field).tolist()
    )
    for topic, r in session.speed.items():
        out[topic] = collections.Counter(
            zip(
                r.stamp_ns.tolist(),
                r.log_ns.tolist(),
                r.speed.tolist(),
                r.resolution.tolist(),
                list(r.source),
                strict=True,
            )
        )
    for topic, r in session.distance.items():
        out[topic] = collections.Counter(
            zip(
                r.stamp_ns.tolist(),
                r.log_ns.tolist(),
                r.distance.tolist(),
                r.resolution.tolist(),
                list(r.source),
                strict=True,
            )
        )
    ev = session.events
    out["/events"] = collections.Counter(
        zip(
            ev.stamp_ns.tolist(),
            ev.log_ns.tolist(),
            list(ev.kind),
            list(ev.label),
            list(ev.text),
            strict=True,
        )
    )
    raw = session.raw_bytes
    out["/imu/raw_bytes"] = collections.Counter(
        zip(raw.stamp_ns.tolist(), raw.log_ns.tolist(), list(raw.port), raw.data, strict=True)
    )
    return out


@dataclass
class Outcome:
    """What one case gave (see the module docstring)."""

    case: Case
    status: str  # ok | error | crash | hang | memory
    detail: str = ""
    wrong: int = 0
    duplicates: int = 0
    lost: int = 0
    reported: bool = False
    imu_kept: int = 0
    imu_total: int = 0
    metadata_changed: bool = False
    one_line: bool = True
    seconds: float = 0.0
    rss_growth_mb: float = 0.0

    @property
    def silent_loss(self) -> bool:
        return self.status == "ok" and self.lost > 0 and not self.reported


def judge(
    case: Case, truth: dict[str, collections.Counter], truth_meta: Any, session: Any, elapsed: float
) -> Outcome:
    got = fingerprint(session)
    wrong = dups = lost = 0
    for topic in set(truth) | set(got):
        want, have = truth.get(topic, collections.Counter()), got.get(topic, collections.Counter())
        for key, count in have.items():
            if key not in want:
                wrong += count
            elif count > want[key]:
                dups += count - want[key]
        lost += sum(max(c - have.get(k, 0), 0) for k, c in want.items())
    imu_truth = truth["/imu/data_raw"]
    kept = sum(min(c, imu_truth.get(k, 0)) for k, c in got["/imu/data_raw"].items())
    return Outcome(
        case,
        "ok",
        wrong=wrong,
        duplicates=dups,
        lost=lost,
        reported=session.loss is not None,
        imu_kept=kept,
        imu_total=sum(imu_truth.values()),
        metadata_changed=session.metadata != truth_meta,
        seconds=elapsed,
    )


# ---- running cases ---------------------------------------------------------------------------------
class _Samples:
    """The undamaged samples, their layout and what reading them gives (per process)."""

    def __init__(self) -> None:
        self.data: dict[str, bytes] = {}
        self.layouts: dict[str, Layout] = {}
        self.truth: dict[str, tuple[dict[str, collections.Counter], Any]] = {}

    def get(self, name: str) -> tuple[bytes, Layout, dict[str, collections.Counter], Any]:
        if name not in self.data:
            from imulog.schemas import read_session

            path = SAMPLES / name
            self.data[name] = path.read_bytes()
            self.layouts[name] = layout(self.data[name])
            s = read_session(path, raw_bytes=True)
            self.truth[name] = (fingerprint(s), s.metadata)
        truth, meta = self.truth[name]
        return self.data[name], self.layouts[name], truth, meta


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_case(case: Case, samples: _Samples, folder: Path) -> Outcome:
    """Make the damaged file of ``case`` in ``folder``, read it, and judge what came back."""
    from imulog.schemas import read_session
    from imulog.schemas.errors import ImulogError

    data, lay, truth, meta = samples.get(case.sample)
    damaged = mutate(data, lay, case.kind, case.rng())
    path = folder / f"case{case.index}.mcap"
    path.write_bytes(damaged)
    rss0 = _peak_rss_mb()
    t0 = time.perf_counter()
    try:
        try:
            session = read_session(path, raw_bytes=True)
        except ImulogError as err:
            text = str(err)
            return Outcome(
                case,
                "error",
                text[:200],
                lost=sum(truth["/imu/data_raw"].values()),
                reported=True,
                imu_total=sum(truth["/imu/data_raw"].values()),
                one_line="\n" not in text and "\r" not in text,
                seconds=time.perf_counter() - t0,
            )
        except MemoryError:
            return Outcome(case, "memory", "MemoryError", seconds=time.perf_counter() - t0)
        except Exception as err:  # noqa: BLE001 - what the fuzzer looks for
            tb = traceback.extract_tb(err.__traceback__)[-1]
            where = f"{Path(tb.filename).name}:{tb.lineno}"
            return Outcome(
                case,
                "crash",
                f"{type(err).__name__} at {where}: {str(err)[:120]}",
                seconds=time.perf_counter() - t0,
            )
        out = judge(case, truth, meta, session, time.perf_counter() - t0)
    finally:
        path.unlink(missing_ok=True)
    out.rss_growth_mb = _peak_rss_mb() - rss0
    return out


def _worker(conn: Any, memory_limit_mb: int) -> None:
    """A worker process: reads case descriptions from ``conn``, answers with outcomes."""
    os.nice(5)
    if memory_limit_mb:
        with open("/proc/self/status") as f:
            vm = next(int(line.split()[1]) for line in f if line.startswith("VmSize:"))
        limit = (vm + memory_limit_mb * 1024) * 1024
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    samples = _Samples()
    with tempfile.TemporaryDirectory(prefix="imulog-fuzz-", dir=_tmp_dir()) as tmp:
        while True:
            case = conn.recv()
            if case is None:
                return
            conn.send(run_case(case, samples, Path(tmp)))


def _tmp_dir() -> str | None:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


def run_isolated(
    todo: Iterable[Case],
    timeout_s: float,
    memory_limit_mb: int,
    growth_mb: float,
    progress: Callable[[int], None] | None = None,
) -> list[Outcome]:
    """Run cases in one worker process at a time; a case that takes longer than ``timeout_s`` is a
    hang and one that kills the worker a crash (the worker is replaced in both cases)."""
    ctx = mp.get_context("spawn")
    outcomes: list[Outcome] = []
    proc = conn = None

    def start() -> tuple[Any, Any]:
        parent, child = ctx.Pipe()
        p = ctx.Process(target=_worker, args=(child, memory_limit_mb), daemon=True)
        p.start()
        return p, parent

    for k, case in enumerate(todo):
        if proc is None:
            proc, conn = start()
            warm = 120.0  # the first case of a worker also reads the samples once
        else:
            warm = 0.0
        conn.send(case)
        if conn.poll(timeout_s + warm):
            try:
                out = conn.recv()
            except EOFError:
                out = Outcome(case, "crash", f"worker died (exit code {proc.exitcode})")
                proc = None
        else:
            out = Outcome(case, "hang", f"no answer in {timeout_s:g} s")
            proc.kill()
            proc.join()
            proc = None
        if out.status == "ok" and out.rss_growth_mb > growth_mb:
            out.status, out.detail = "memory", f"peak RSS grew by {out.rss_growth_mb:.0f} MB"
        outcomes.append(out)
        if progress is not None:
            progress(k + 1)
    if proc is not None:
        conn.send(None)
        proc.join(5)
    return outcomes


def run_in_process(todo: Iterable[Case], timeout_s: float = 10.0) -> list[Outcome]:
    """Run cases in this process (for the test suite); a case over ``timeout_s`` is a hang
    (SIGALRM, so only from the main thread)."""
    import signal

    class _HangError(Exception):
        pass

    def alarm(signum: int, frame: object) -> None:
        raise _HangError

    samples = _Samples()
    outcomes = []
    old = signal.signal(signal.SIGALRM, alarm)
    try:
        with tempfile.TemporaryDirectory(prefix="imulog-fuzz-", dir=_tmp_dir()) as tmp:
            for case in todo:
                samples.get(case.sample)
                signal.setitimer(signal.ITIMER_REAL, timeout_s)
                try:
                    outcomes.append(run_case(case, samples, Path(tmp)))
                except _HangError:
                    outcomes.append(Outcome(case, "hang", f"no answer in {timeout_s:g} s"))
                finally:
                    signal.setitimer(signal.ITIMER_REAL, 0)
    finally:
        signal.signal(signal.SIGALRM, old)
    return outcomes


# ---- report ---------------------------------------------------------------------------------------
@dataclass
class Tally:
    """Counts over a set of outcomes."""

    n: int = 0
    counts: collections.Counter = field(default_factory=collections.Counter)

    def add(self, o: Outcome) -> None:
        self.n += 1
        self.counts[o.status] += 1
        self.counts["wrong values"] += o.wrong
        self.counts["files with wrong values"] += o.wrong > 0
        self.counts["duplicates kept"] += o.duplicates
        self.counts["silent loss"] += o.silent_loss
        self.counts["metadata changed"] += o.metadata_changed
        self.counts["multi-line errors"] += not o.one_line


def report(outcomes: list[Outcome], out: Callable[[str], None] = print) -> dict[str, Any]:
    """Print the tables; return the figures (for ``--json``)."""
    by_kind: dict[str, Tally] = collections.defaultdict(Tally)
    total = Tally()
    for o in outcomes:
        by_kind[o.case.kind].add(o)
        total.add(o)
    cols = [
        "ok",
        "error",
        "crash",
        "hang",
        "memory",
        "files with wrong values",
        "duplicates kept",
        "silent loss",
        "metadata changed",
        "multi-line errors",
    ]
    short = ["ok", "error", "crash", "hang", "memory", "wrong", "dups", "silent", "meta", "2-line"]
    out(f"{'damage':<20} {'files':>6} " + " ".join(f"{c:>7}" for c in short))
    for kind in sorted(by_kind):
        t = by_kind[kind]
        out(f"{kind:<20} {t.n:>6} " + " ".join(f"{t.counts[c]:>7}" for c in cols))
    out(f"{'all':<20} {total.n:>6} " + " ".join(f"{total.counts[c]:>7}" for c in cols))
    flips = [o for o in outcomes if o.case.kind == "bitflip_chunk_data"]
    figures: dict[str, Any] = {"files": total.n, **{c: total.counts[c] for c in cols}}
    if flips:
        frac = np.array([o.imu_kept / o.imu_total for o in flips if o.imu_total])
        kept = np.array([o.imu_kept for o in flips])
        lost = np.array([o.imu_total - o.imu_kept for o in flips])
        out(
            f"\nbit flip in chunk data ({len(flips)} files): IMU frames kept per file: median "
            f"{np.median(frac) * 100:.2f} % (median {np.median(lost):.0f} frames lost), worst "
            f"{frac.min() * 100:.2f} % (worst {lost.max():.0f} frames lost of "
            f"{flips[int(np.argmax(lost))].imu_total})"
        )
        figures.update(
            flip_kept_median_pct=float(np.median(frac) * 100),
            flip_kept_worst_pct=float(frac.min() * 100),
            flip_lost_median=float(np.median(lost)),
            flip_lost_worst=int(lost.max()),
            flip_kept_median=float(np.median(kept)),
        )
    bad = [
        o
        for o in outcomes
        if o.status in ("crash", "hang", "memory")
        or o.wrong
        or o.duplicates
        or o.silent_loss
        or not o.one_line
    ]
    details = collections.Counter(
        f"{o.status}: {o.detail}"
        if o.status != "ok"
        else f"wrong {o.wrong} dups {o.duplicates} silent {o.silent_loss}"
        for o in bad
    )
    for text, count in details.most_common(15):
        out(f"  {count:>5} x {text}")
    if bad:
        out("  first cases: " + ", ".join(f"{o.case.kind}#{o.case.index}" for o in bad[:10]))
    times = np.array([o.seconds for o in outcomes if o.status in ("ok", "error")])
    if len(times):
        out(
            f"read time per file: median {np.median(times) * 1e3:.1f} ms, "
            f"max {times.max() * 1e3:.0f} ms"
        )
        figures["read_ms_max"] = float(times.max() * 1e3)
    return figures


# ---- serial fault matrix ---------------------------------------------------------------------------
FAULTS = (
    ("bit flips 0.1 %", {"bit_flips": 0.001}),
    ("bit flips 1 %", {"bit_flips": 0.01}),
    ("bit flips 5 %", {"bit_flips": 0.05}),
    ("dropped bytes 0.1 %", {"drop_bytes": 0.001}),
    ("dropped bytes 1 %", {"drop_bytes": 0.01}),
    ("garbage bursts 10 %", {"garbage": 0.1}),
)


def _sample_values(s: Any) -> tuple:
    return (s.specific_force, s.angular_rate, s.magnetic_field)


def _matches(got: tuple, want: tuple) -> bool:
    return all(g is None or g == w for g, w in zip(got, want, strict=True))


def _error(got: tuple, want: tuple) -> float:
    """The largest difference of a component (SI units) between two samples' quantities."""
    return max(
        (
            abs(g - w)
            for gv, wv in zip(got, want, strict=True)
            if gv is not None and wv is not None
            for g, w in zip(gv, wv, strict=True)
        ),
        default=0.0,
    )


def score(
    clean: list[tuple],
    got: list[tuple],
    window: int = 400,
    errors: list[tuple[float, float]] | None = None,
) -> tuple[int, int]:
    """``(kept, wrong)``: samples of ``got`` that equal a clean sample near their place (in order),
    and samples that equal none. A sample missing a quantity (a WitMotion run split by a lost
    frame) that equals the rest of the sample before it is neither."""
    kept = wrong = 0
    j = 0
    for values in got:
        # a sample missing a quantity (a WitMotion frame lost) is matched close to its place
        # only: the magnetic field alone, say, is the same for many samples
        partial = any(v is None for v in values)
        if partial and j and _matches(values, clean[j - 1]):
            continue  # the rest of the sample before it (a run split by a lost byte)
        for k in range(j, min(j + (8 if partial else window), len(clean))):
            if _matches(values, clean[k]):
                kept += 1
                j = k + 1
                break
        else:
            wrong += 1
            if errors is not None and j < len(clean):
                # how wrong: against the sample it most likely is (the next one expected), in
                # m/s^2 for the specific force and rad/s for the angular rate
                want = clean[j]
                errors.append(
                    (
                        _error((values[0], None, None), (want[0], None, None)),
                        _error((None, values[1], None), (None, want[1], None)),
                    )
                )
    return kept, wrong


def _through_pty(frames: list[tuple[int, bytes]], parser: Any) -> list[Any]:
    """Stream ``frames`` through an emulator's pty as fast as the reader reads; parse what comes."""
    import serial

    from imulog.recorder.simulation.emulator import Emulator

    emulator = Emulator(frames, rate=float("inf"), hold_open=True)
    address = emulator.start_serving()
    out: list[Any] = []
    port = serial.Serial(address, 115200, timeout=0.05)
    try:
        idle = 0
        while idle < 10:
            data = port.read(65536)
            if data:
                idle = 0
                out.extend(parser.feed(data, time.time_ns()))
            elif emulator.done.is_set():
                idle += 1
    finally:
        port.close()
        emulator.stop()
        emulator.join(2)
    return out


def serial_matrix(
    n_frames: int = 6000, seed: int = 1, out: Callable[[str], None] = print, pty: bool = True
) -> list[dict[str, Any]]:
    """The fault matrix (see the module docstring); ``pty=False`` feeds the bytes directly."""
    from imulog.recorder.drivers import EMULATED, PROTOCOLS, make_parser
    from imulog.recorder.simulation.emulator import Faults, apply_faults, imu_frames
    from imulog.schemas import read_session

    session = read_session(SAMPLES / "drive_40kmh.mcap")
    rows = []
    out(
        f"{'protocol':<10} {'fault':<22} {'sent':>6} {'kept':>6} {'kept %':>7} {'wrong':>6} "
        f"{'implausible':>11} {'dropped*':>8} {'worst m/s2':>10} {'rad/s':>9}"
    )
    serial = [p for p in EMULATED if PROTOCOLS[p].transport == "serial"]  # through a pty
    for protocol in serial:
        frames = imu_frames(session, protocol)[:n_frames]
        clean_parser = make_parser(protocol)
        clean = [_sample_values(s) for s in clean_parser.feed(b"".join(d for _, d in frames), 0)]
        for name, spec in FAULTS:
            faulty = apply_faults(frames, Faults(seed=seed, **spec))
            parser = make_parser(protocol)
            if pty:
                got = _through_pty(faulty, parser)
            else:
                got = parser.feed(b"".join(d for _, d in faulty), 0)
            errors: list[tuple[float, float]] = []
            kept, wrong = score(clean, [_sample_values(s) for s in got], errors=errors)
            acc_err = max((e[0] for e in errors), default=0.0)
            gyro_err = max((e[1] for e in errors), default=0.0)
            implausible = getattr(parser.stats, "implausible", 0)
            dropped = parser.stats.dropped_samples
            rows.append(
                {
                    "protocol": protocol,
                    "fault": name,
                    "sent": len(clean),
                    "kept": kept,
                    "wrong": wrong,
                    "implausible": implausible,
                    "dropped": dropped,
                    "worst_acc_error": acc_err,
                    "worst_gyro_error": gyro_err,
                }
            )
            out(
                f"{protocol:<10} {name:<22} {len(clean):>6} {kept:>6} "
                f"{kept / len(clean) * 100:>6.1f}% {wrong:>6} {implausible:>11} {dropped:>8} "
                f"{acc_err:>10.3g} {gyro_err:>9.3g}"
            )
    out(
        "* dropped: samples the device's sequence counter says were lost ($IMU only); worst: the "
        "largest error of a wrong sample's specific force (m/s^2) and angular rate (rad/s)"
    )
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=1000, help="damaged files to read")
    parser.add_argument("--seed", type=int, default=14)
    parser.add_argument("--timeout", type=float, default=20.0, help="s per file before a hang")
    parser.add_argument(
        "--memory-mb",
        type=float,
        default=500.0,
        help="peak RSS growth over which a read counts as a memory error",
    )
    parser.add_argument(
        "--address-space-mb",
        type=int,
        default=3000,
        help="address space limit of the worker above its start (0: none)",
    )
    parser.add_argument("--serial", action="store_true", help="run the serial fault matrix")
    parser.add_argument("--no-pty", action="store_true", help="--serial: feed bytes directly")
    parser.add_argument("--frames", type=int, default=6000, help="--serial: frames per run")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    import imulog.schemas.reader as reader

    print(f"imulog reader: {reader.__file__}", flush=True)
    if args.serial:
        figures: Any = serial_matrix(args.frames, pty=not args.no_pty)
    else:
        todo = cases(args.files, args.seed)
        t0 = time.time()

        def progress(k: int) -> None:
            if k % 500 == 0:
                print(
                    f"  {k}/{len(todo)} files, {time.time() - t0:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )

        outcomes = run_isolated(todo, args.timeout, args.address_space_mb, args.memory_mb, progress)
        figures = report(outcomes)
        print(f"{len(outcomes)} files in {time.time() - t0:.0f} s")
    if args.json:
        import json

        args.json.write_text(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
