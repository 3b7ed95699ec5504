"""Schema texts in ROS 2 bag form, and gravity against published values."""

import numpy as np
import pytest

from imulog.schemas import gravity, topics
from imulog.schemas.definitions import schema_text


def test_imu_schema_text_has_each_dependency_once_after_separators():
    text = schema_text(topics.IMU_TYPE)
    assert text.startswith("std_msgs/Header header\n")
    sections = text.split("=" * 80 + "\n")
    names = [s.splitlines()[0] for s in sections[1:]]
    assert names == [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: geometry_msgs/Quaternion",
        "MSG: geometry_msgs/Vector3",
    ]


@pytest.mark.parametrize("type_name", sorted(set(topics.TOPIC_TYPES.values())))
def test_every_type_parses_with_the_reference_parser(type_name):
    from mcap.records import Schema
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(
        id=1, name=type_name, encoding=SchemaEncoding.ROS2, data=schema_text(type_name).encode()
    )
    assert DecoderFactory().decoder_for(MessageEncoding.CDR, schema) is not None


@pytest.mark.parametrize(
    ("latitude", "height", "published"),
    [
        (0.0, 0.0, 9.780327),  # GRS80 normal gravity at the equator
        (45.0, 0.0, 9.806199),  # International Gravity Formula 1980 at 45 deg
        (90.0, 0.0, 9.832186),  # at the pole (9.780327 * 1.0053024)
    ],
)
def test_gravity_matches_published_values(latitude, height, published):
    assert gravity(latitude, height) == pytest.approx(published, abs=2e-6)


def test_gravity_free_air_gradient_and_riga():
    # 3.086e-6 s^-2 free-air gradient; Riga (56.95 N, sea level) is 9.8167, not the paper's 9.8148.
    assert gravity(45.0, 1000.0) == pytest.approx(9.806199 - 0.003086, abs=2e-6)
    assert float(gravity(56.95, 0.0)) == pytest.approx(9.8167, abs=1e-4)
    assert np.shape(gravity(np.array([0.0, 45.0]))) == (2,)
