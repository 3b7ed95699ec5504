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
from imulog.schemas.session import ImuFrames, MagFrames, Session, SessionMetadata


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


def reference_read(path) -> dict[str, list]:
    """Every message decoded by mcap_ros2 through mcap's own indexed reader."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message, decoded))
    return out


def stamp(decoded) -> int:
    return decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec


def assert_equals_reference(path) -> None:
    ours = read_session(path)
    ref = reference_read(path)
    imu = sorted(ref[topics.IMU], key=lambda m: stamp(m[1]))
    np.testing.assert_array_equal(ours.imu.stamp_ns, [stamp(d) for _, d in imu])
    np.testing.assert_array_equal(ours.imu.log_ns, [m.log_time for m, _ in imu])
    v = [d.linear_acceleration for _, d in imu]
    np.testing.assert_array_equal(ours.imu.specific_force, [[a.x, a.y, a.z] for a in v])
    w = [d.angular_velocity for _, d in imu]
    np.testing.assert_array_equal(ours.imu.angular_rate, [[a.x, a.y, a.z] for a in w])
    mag = sorted(ref.get(topics.MAG, []), key=lambda m: stamp(m[1]))
    np.testing.assert_array_equal(ours.mag.stamp_ns, [stamp(d) for _, d in mag])
    f = [d.magnetic_field for _, d in mag]
    np.testing.assert_array_equal(
        ours.mag.magnetic_field.reshape(-1, 3), np.reshape([[a.x, a.y, a.z] for a in f], (-1, 3))
    )  # noqa: E501
    for topic, readings in ours.speed.items():
        np.testing.assert_array_equal(readings.speed, [d.speed for _, d in ref[topic]])
    for topic, readings in ours.distance.items():
        np.testing.assert_array_equal(readings.distance, [d.distance for _, d in ref[topic]])
    if len(ours.events):
        assert list(ours.events.label) == [d.label for _, d in ref[topics.EVENTS]]


def test_fast_reader_equals_reference_on_a_written_session(tmp_path):
    path = tmp_path / "s.mcap"
    write_session(path, make_session(n=3000))
    assert_equals_reference(path)


@pytest.mark.parametrize("name", ["calibration", "drive_40kmh", "drive_60kmh", "drive_75kmh"])
def test_fast_reader_equals_reference_on_the_samples(name):
    assert_equals_reference(SAMPLES / f"{name}.mcap")


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    n=st.integers(1, 400),
    values=st.lists(finite, min_size=9, max_size=9),
    rate=st.sampled_from([10.0, 60.0, 100.0, 200.0]),
    chunk_seconds=st.sampled_from([None, 0.05, 1.0, 5.0]),
    seed=st.integers(0, 2**31),
)
def test_fast_reader_equals_reference_hypothesis(tmp_path, n, values, rate, chunk_seconds, seed):
    rng = np.random.default_rng(seed)
    stamps = T0_NS + np.sort(rng.integers(0, int(n * 1e9 / rate) + 1, n))
    with np.errstate(over="ignore"):  # huge hypothesis floats may overflow to inf: fine
        sf = rng.normal(0, 1, (n, 3)) * values[:3]
    gyro = np.tile(values[3:6], (n, 1))
    session = Session(
        SessionMetadata(rate_hz=rate),
        ImuFrames(stamps, sf, gyro),
        MagFrames(stamps[::2], np.tile(values[6:9], (len(stamps[::2]), 1))),
    )
    path = tmp_path / f"h{seed}.mcap"
    write_session(path, session, chunk_seconds=chunk_seconds)
    assert_equals_reference(path)
    back = read_session(path)
    np.testing.assert_array_equal(back.imu.specific_force, sf[np.argsort(stamps, kind="stable")])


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
            msg = {"header": {"stamp": {"sec": 1_700_000_000 + i, "nanosec": 5}, "frame_id": frame},
                   "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                   "orientation_covariance": [-1.0] + [0.0] * 8,
                   "angular_velocity": {"x": 0.1 * i, "y": 0.0, "z": -0.1},
                   "angular_velocity_covariance": [0.0] * 9,
                   "linear_acceleration": {"x": float(i), "y": 2.0, "z": 9.81},
                   "linear_acceleration_covariance": [0.0] * 9}  # fmt: skip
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
