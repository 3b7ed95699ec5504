"""Write -> read round trips are exact, and the fast reader equals the mcap_ros2 reference."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SAMPLES, T0_NS, make_session
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from imulog.schemas import read_session, topics, write_session
from imulog.schemas.session import (
    DistanceReadings,
    Events,
    ImuFrames,
    MagFrames,
    RawByteBlocks,
    Session,
    SessionMetadata,
    SpeedReadings,
)


def assert_sessions_equal(a: Session, b: Session) -> None:
    for name in ("stamp_ns", "log_ns", "specific_force", "angular_rate"):
        np.testing.assert_array_equal(getattr(a.imu, name), getattr(b.imu, name), err_msg=name)
    for name in ("stamp_ns", "log_ns", "magnetic_field"):
        np.testing.assert_array_equal(getattr(a.mag, name), getattr(b.mag, name), err_msg=name)
    assert a.speed.keys() == b.speed.keys() and a.distance.keys() == b.distance.keys()
    for x, y in [(a.speed[t], b.speed[t]) for t in a.speed] + [
        (a.distance[t], b.distance[t]) for t in a.distance
    ]:  # noqa: E501
        for name in x.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name), err_msg=name)
    for name in a.events.__dataclass_fields__:
        np.testing.assert_array_equal(
            getattr(a.events, name), getattr(b.events, name), err_msg=name
        )


def test_round_trip_is_exact(tmp_path):
    session = make_session()
    path = tmp_path / "s.mcap"
    write_session(path, session)
    back = read_session(path, raw_bytes=True)
    assert_sessions_equal(session, back)
    assert back.raw_bytes.data == session.raw_bytes.data
    assert list(back.raw_bytes.port) == list(session.raw_bytes.port)
    assert back.metadata == session.metadata
    assert back.loss is None


def stamp(decoded) -> int:
    return decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec


def _vec(v) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def reference_messages(path) -> dict[str, list[tuple]]:
    """Every message of the topics imulog reads, decoded by mcap_ros2 through mcap's own reader,
    as one tuple of every field imulog keeps: (stamp, log time, values...)."""
    out: dict[str, list[tuple]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, d in reader.iter_decoded_messages():
            topic, head = channel.topic, (stamp(d), message.log_time)
            if topic == topics.IMU:
                row = (*head, *_vec(d.linear_acceleration), *_vec(d.angular_velocity))
            elif topic == topics.MAG:
                row = (*head, *_vec(d.magnetic_field))
            elif topic in topics.SPEED_TOPICS:
                row = (*head, float(d.speed), float(d.resolution), d.source)
            elif topic in topics.DISTANCE_TOPICS:
                row = (*head, float(d.distance), float(d.resolution), d.source)
            elif topic == topics.EVENTS:
                row = (*head, d.kind, d.label, d.text)
            elif topic == topics.RAW_BYTES:
                row = (*head, d.port, bytes(d.data))
            else:
                continue  # a topic imulog does not read
            out.setdefault(topic, []).append(row)
    return out


def session_messages(s: Session) -> dict[str, list[tuple]]:
    """The same tuples from a Session (read by imulog, or the one that was written)."""
    out: dict[str, list[tuple]] = {}
    if len(s.imu):
        out[topics.IMU] = list(
            zip(
                s.imu.stamp_ns.tolist(),
                s.imu.log_ns.tolist(),
                *s.imu.specific_force.T.tolist(),
                *s.imu.angular_rate.T.tolist(),
                strict=True,
            )
        )
    if len(s.mag):
        out[topics.MAG] = list(
            zip(
                s.mag.stamp_ns.tolist(),
                s.mag.log_ns.tolist(),
                *s.mag.magnetic_field.T.tolist(),
                strict=True,
            )
        )
    for topic, r in s.speed.items():
        out[topic] = list(
            zip(
                r.stamp_ns.tolist(),
                r.log_ns.tolist(),
                r.speed.tolist(),
                r.resolution.tolist(),
                map(str, r.source),
                strict=True,
            )
        )
    for topic, r in s.distance.items():
        out[topic] = list(
            zip(
                r.stamp_ns.tolist(),
                r.log_ns.tolist(),
                r.distance.tolist(),
                r.resolution.tolist(),
                map(str, r.source),
                strict=True,
            )
        )
    e = s.events
    if len(e):
        out[topics.EVENTS] = list(
            zip(
                e.stamp_ns.tolist(),
                e.log_ns.tolist(),
                map(str, e.kind),
                map(str, e.label),
                map(str, e.text),
                strict=True,
            )
        )
    r = s.raw_bytes
    if len(r):
        out[topics.RAW_BYTES] = list(
            zip(r.stamp_ns.tolist(), r.log_ns.tolist(), map(str, r.port), r.data, strict=True)
        )
    return {topic: rows for topic, rows in out.items() if rows}


def assert_same_messages(got: dict[str, list[tuple]], want: dict[str, list[tuple]]) -> None:
    """The same topics, and per topic the same messages field by field (as multisets: each side
    has every message of the other, as often), naming the first difference."""
    assert sorted(got) == sorted(want), "topics differ"
    for topic in want:
        a, b = sorted(got[topic]), sorted(want[topic])
        assert len(a) == len(b), f"{topic}: {len(a)} messages, expected {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert x == y, f"{topic} message {i} (in stamp order): {x} != {y}"


def assert_equals_reference(path, raw_bytes: bool = True, threads: bool = True) -> Session:
    """imulog's reader (fast path and its fallbacks) against mcap_ros2, both ways: every message
    the reference decodes, with every field imulog keeps, is in imulog's session, and nothing
    else is; imulog's arrays are in stamp order."""
    ours = read_session(path, raw_bytes=raw_bytes, threads=threads)
    ref = reference_messages(path)
    if not raw_bytes:
        ref.pop(topics.RAW_BYTES, None)
    assert_same_messages(session_messages(ours), ref)
    for readings in [
        ours.imu,
        ours.mag,
        *ours.speed.values(),
        *ours.distance.values(),
        ours.events,
        ours.raw_bytes,
    ]:
        assert (np.diff(readings.stamp_ns) >= 0).all()
    return ours


def test_fast_reader_equals_reference_on_a_written_session(tmp_path):
    path = tmp_path / "s.mcap"
    session = make_session(n=3000)
    write_session(path, session)
    ours = assert_equals_reference(path)
    assert_same_messages(session_messages(ours), session_messages(session))


@pytest.mark.parametrize("threads", [True, False], ids=["unpacking-thread", "one-thread"])
@pytest.mark.parametrize("name", ["calibration", "drive_40kmh", "drive_60kmh", "drive_75kmh"])
def test_fast_reader_equals_reference_on_the_samples(name, threads):
    """With the chunks unpacked on a second thread or in the reading one (``threads``)."""
    assert_equals_reference(SAMPLES / f"{name}.mcap", threads=threads)


# --- sessions of every topic, written by imulog or by a third party (mcap_ros2) ---------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
#: ROS strings: any text without NUL (CDR strings end at the first NUL).
text = st.text(
    st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=24
)
#: frame_ids of other lengths than imulog's "imu_link" move a record off the fixed layout.
frame_ids = st.sampled_from(["imu_link", "", "x", "base_imu", "frame_ü", "a" * 41])


def _stamps(rng: np.random.Generator, n: int, step_ns: int) -> np.ndarray:
    """``n`` distinct stamps (int64 ns) from T0_NS, unsorted: the writer gets them in any order."""
    out = T0_NS + np.cumsum(rng.integers(1, 2 * step_ns, n))
    return rng.permutation(out) if n > 1 else out


@st.composite
def sessions(draw) -> tuple[Session, dict[str, list[str]]]:
    """A session with every topic of the format (IMU, magnetometer, the three speed topics, the
    odometer, events, raw bytes; any may be empty but the IMU), finite values of any size, text
    fields of any length, and a frame_id per message (used by the third-party writer)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    rate = draw(st.sampled_from([10.0, 60.0, 200.0]))
    step = int(1e9 / rate)
    n = draw(st.integers(1, 150))
    scale = np.array(draw(st.lists(finite, min_size=9, max_size=9)))
    imu_t = _stamps(rng, n, step)
    with np.errstate(over="ignore", invalid="ignore"):  # huge floats may overflow to inf: fine
        sf = rng.normal(0, 1, (n, 3)) * scale[:3]
        gyro = rng.normal(0, 1, (n, 3)) * scale[3:6]
    sf[np.isnan(sf)] = 0.0
    gyro[np.isnan(gyro)] = 0.0
    m = draw(st.integers(0, n))
    mag_t = _stamps(rng, m, step)
    mag = np.tile(scale[6:9], (m, 1))
    speed, distance = {}, {}
    for topic in (*topics.SPEED_TOPICS, *topics.DISTANCE_TOPICS):
        rows = draw(st.lists(st.tuples(finite, finite, text), max_size=6))
        if not rows:
            continue
        t = _stamps(rng, len(rows), 10 * step)
        value, res, src = (list(c) for c in zip(*rows, strict=True))
        kind = SpeedReadings if topic in topics.SPEED_TOPICS else DistanceReadings
        (speed if topic in topics.SPEED_TOPICS else distance)[topic] = kind(
            t, value, res, src, t + rng.integers(0, 10**7, len(t))
        )
    ev = draw(st.lists(st.tuples(text, text, text), max_size=6))
    ev_t = _stamps(rng, len(ev), 10 * step)
    events = Events(ev_t, *([list(c) for c in zip(*ev, strict=True)] if ev else [[], [], []]))
    raw = draw(st.lists(st.tuples(text, st.binary(max_size=200)), max_size=6))
    raw_t = _stamps(rng, len(raw), step)
    blocks = RawByteBlocks(raw_t, [p for p, _ in raw], [d for _, d in raw])
    session = Session(
        SessionMetadata(rate_hz=rate, notes=draw(text)),
        ImuFrames(imu_t, sf, gyro, imu_t + rng.integers(0, 5 * 10**6, n)),
        MagFrames(mag_t, mag),
        speed,
        distance,
        events,
        blocks,
    )
    counts = {topics.IMU: n, topics.MAG: m, topics.EVENTS: len(ev), topics.RAW_BYTES: len(raw)}
    counts.update({t: len(r) for t, r in (*speed.items(), *distance.items())})
    frames = {
        topic: draw(st.lists(frame_ids, min_size=k, max_size=k)) for topic, k in counts.items()
    }
    return session, frames


def write_third_party(
    path,
    session: Session,
    frames: dict[str, list[str]],
    chunk_size: int,
    compression,
    comment: bool = False,
    lazy: bool = False,
) -> None:
    """``session`` written message by message with mcap_ros2's writer, as ros2 bag or Foxglove
    would, each message with its own frame_id, in log-time order. With ``comment`` each schema
    text has a comment line more (the same types: imulog must then decode the low-rate topics
    with the reference decoder instead of its own). Schemas are registered up front (as ros2
    bag registers a topic when it is created), or with ``lazy`` when first used (mcap's writer
    may then end a chunk right after a schema record, its channel starting the next chunk)."""
    from mcap_ros2.writer import Writer

    from imulog.schemas.definitions import schema_text

    def header(t: int, frame: str) -> dict:
        return {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": frame}

    def xyz(v) -> dict:
        return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}

    out = []  # (log, topic, message)
    imu, mag = session.imu, session.mag
    for i, frame in enumerate(frames[topics.IMU]):
        out.append(
            (
                int(imu.log_ns[i]),
                topics.IMU,
                {
                    "header": header(int(imu.stamp_ns[i]), frame),
                    "orientation_covariance": [-1.0] + [0.0] * 8,
                    "angular_velocity": xyz(imu.angular_rate[i]),
                    "linear_acceleration": xyz(imu.specific_force[i]),
                },
            )
        )
    for i, frame in enumerate(frames[topics.MAG]):
        out.append(
            (
                int(mag.log_ns[i]),
                topics.MAG,
                {
                    "header": header(int(mag.stamp_ns[i]), frame),
                    "magnetic_field": xyz(mag.magnetic_field[i]),
                },
            )
        )
    for topic, r in [*session.speed.items(), *session.distance.items()]:
        name = "speed" if topic in topics.SPEED_TOPICS else "distance"
        values = getattr(r, name)
        for i, frame in enumerate(frames[topic]):
            out.append(
                (
                    int(r.log_ns[i]),
                    topic,
                    {
                        "header": header(int(r.stamp_ns[i]), frame),
                        name: float(values[i]),
                        "resolution": float(r.resolution[i]),
                        "source": str(r.source[i]),
                    },
                )
            )
    e = session.events
    for i, frame in enumerate(frames[topics.EVENTS]):
        out.append(
            (
                int(e.log_ns[i]),
                topics.EVENTS,
                {
                    "header": header(int(e.stamp_ns[i]), frame),
                    "kind": str(e.kind[i]),
                    "label": str(e.label[i]),
                    "text": str(e.text[i]),
                },
            )
        )
    b = session.raw_bytes
    for i, frame in enumerate(frames[topics.RAW_BYTES]):
        out.append(
            (
                int(b.log_ns[i]),
                topics.RAW_BYTES,
                {
                    "header": header(int(b.stamp_ns[i]), frame),
                    "port": str(b.port[i]),
                    "data": b.data[i],
                },
            )
        )
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=compression)
        schemas = {}

        def register(type_name: str) -> None:
            definition = schema_text(type_name)
            if comment:
                definition = "# written by another tool\n" + definition
            schemas[type_name] = w.register_msgdef(type_name, definition)

        if not lazy:
            for type_name in dict.fromkeys(topics.TOPIC_TYPES[topic] for _, topic, _ in out):
                register(type_name)
        for log, topic, msg in sorted(out, key=lambda m: m[0]):
            type_name = topics.TOPIC_TYPES[topic]
            if type_name not in schemas:
                register(type_name)
            w.write_message(topic, schemas[type_name], msg, log_time=log, publish_time=log)
        w.finish()


def test_a_schema_record_before_a_chunk_boundary(tmp_path):
    """mcap's writer closes a chunk when a record takes it past chunk_size, also right after a
    schema record: the schema then ends one chunk and its channel starts the next. Legal MCAP
    (the channel's schema came before it in the file); mcap's reader reads it."""
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    from imulog.schemas.definitions import schema_text

    def header(i: int) -> dict:
        return {"stamp": {"sec": 1_700_000_000 + i, "nanosec": 0}, "frame_id": "imu_link"}

    path = tmp_path / "lazy.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1000, compression=CompressionType.NONE)
        event = w.register_msgdef(topics.EVENT_TYPE, schema_text(topics.EVENT_TYPE))
        w.write_message(
            topics.EVENTS,
            event,
            {"header": header(0), "kind": "note"},
            log_time=1_700_000_000 * 10**9,
        )
        imu = w.register_msgdef(topics.IMU_TYPE, schema_text(topics.IMU_TYPE))  # ends chunk 1
        for i in range(3):
            msg = {"header": header(i), "linear_acceleration": {"x": float(i), "y": 0.0, "z": 9.8}}
            w.write_message(topics.IMU, imu, msg, log_time=(1_700_000_000 + i) * 10**9 + 5)
        w.finish()
    ours = assert_equals_reference(path)
    assert len(ours.imu) == 3 and len(ours.events) == 1


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    drawn=sessions(),
    third_party=st.booleans(),
    chunk_seconds=st.sampled_from([None, 0.05, 1.0]),
    chunk_size=st.sampled_from([256, 4096, 1 << 20]),
    compressed=st.booleans(),
    comment=st.booleans(),
    lazy=st.booleans(),
)
def test_fast_reader_equals_reference_hypothesis(
    tmp_path, drawn, third_party, chunk_seconds, chunk_size, compressed, comment, lazy
):
    from mcap.writer import CompressionType

    session, frames = drawn
    path = tmp_path / "h.mcap"
    if third_party:
        compression = CompressionType.ZSTD if compressed else CompressionType.NONE
        write_third_party(path, session, frames, chunk_size, compression, comment, lazy)
    else:
        write_session(path, session, chunk_seconds=chunk_seconds)
    back = assert_equals_reference(path)
    # and both equal what was written
    assert_same_messages(session_messages(back), session_messages(session))
    assert back.loss is None
    if not third_party:
        assert back.metadata == session.metadata


def test_other_frame_id_takes_the_reference_path(tmp_path):
    """A third-party IMU with another frame_id (and one odd message) still reads exactly."""
    from mcap_ros2.writer import Writer

    from imulog.schemas.definitions import schema_text

    path = tmp_path / "third_party.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef(topics.IMU_TYPE, schema_text(topics.IMU_TYPE))
        for i in range(50):
            frame = "base_imu" if i != 7 else "a_much_longer_frame_name"
            msg = {
                "header": {"stamp": {"sec": 1_700_000_000 + i, "nanosec": 5}, "frame_id": frame},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                "orientation_covariance": [-1.0] + [0.0] * 8,
                "angular_velocity": {"x": 0.1 * i, "y": 0.0, "z": -0.1},
                "angular_velocity_covariance": [0.0] * 9,
                "linear_acceleration": {"x": float(i), "y": 2.0, "z": 9.81},
                "linear_acceleration_covariance": [0.0] * 9,
            }
            w.write_message(topics.IMU, schema, msg, log_time=(1_700_000_000 + i) * 10**9 + 9)
        w.finish()
    session = read_session(path)
    np.testing.assert_array_equal(session.imu.specific_force[:, 0], np.arange(50.0))
    np.testing.assert_allclose(session.imu.angular_rate[:, 0], 0.1 * np.arange(50))
    assert session.metadata.kind == "drive"  # no imulog.session record: the default
    assert_equals_reference(path)


@pytest.mark.parametrize("chunk_seconds", [0.5, 1.0, 2.0])
def test_chunks_span_at_most_chunk_seconds(tmp_path, chunk_seconds):
    path = tmp_path / "c.mcap"
    write_session(path, make_session(n=1200), chunk_seconds=chunk_seconds)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in summary.chunk_indexes]
    assert len(spans) > 1 and max(spans) < chunk_seconds
    assert all(c.compression == "zstd" for c in summary.chunk_indexes)
    assert all(c.message_index_offsets for c in summary.chunk_indexes)


def test_head_only_reads_the_metadata_and_the_first_frames(tmp_path):
    session = make_session(n=1200)
    path = tmp_path / "s.mcap"
    write_session(path, session, chunk_seconds=1.0)
    head = read_session(path, head_only=True)
    assert head.metadata == session.metadata
    assert head.start_ns == session.start_ns
    assert 0 < len(head.imu) < len(session.imu)
    np.testing.assert_array_equal(
        head.imu.specific_force, session.imu.specific_force[: len(head.imu)]
    )
