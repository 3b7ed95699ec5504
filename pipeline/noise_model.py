"""The noise model of an IMU: the white noise and bias drift of its accelerometer and gyro.

Plain data (no numpy), in SI units and in the key names of Kalibr's ``imu.yaml`` where Kalibr has
one, so that one model serves the ``ins`` method (its process and measurement noise) and a Kalibr
user alike. A figure that is not known is NaN.

- ``accelerometer_noise_density``: white noise of the specific force, m/s^2/sqrt(Hz) (the
  velocity random walk, m/s/sqrt(s)); Kalibr's key.
- ``accelerometer_random_walk``: random walk of the accelerometer bias, m/s^3/sqrt(Hz)
  (m/s^2/sqrt(s)); Kalibr's key.
- ``accelerometer_bias_instability``: the flat minimum of the Allan deviation / 0.664, m/s^2.
- ``gyroscope_noise_density``: white noise of the angular rate, rad/s/sqrt(Hz) (the angle random
  walk, rad/sqrt(s)); Kalibr's key.
- ``gyroscope_random_walk``: random walk of the gyro bias, rad/s^2/sqrt(Hz) (rad/s/sqrt(s));
  Kalibr's key.
- ``gyroscope_bias_instability``: rad/s.
- ``source``: where the figures come from (a calibration session, a file, the drive itself).

Measured by :mod:`imulog.pipeline.noise` (Allan deviation, IEEE 952 Annex C) per axis; each figure
here is the largest of the sensor's three axes (the conservative choice for a filter's process
noise; the per-axis figures are in the ``imulog noise`` document). Stored as JSON
(:meth:`NoiseModel.to_json`, ``format`` ``imulog.noise/1``, ``null`` for unknown), which
``imulog process --noise`` reads (:meth:`NoiseModel.load`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from imulog.pipeline.errors import PipelineError

#: ``format`` marker of the JSON file (``imulog noise -o``).
JSON_FORMAT = "imulog.noise/1"
#: The figures, in order: the four Kalibr keys and the two bias instabilities.
FIGURES = (
    "accelerometer_noise_density",
    "accelerometer_random_walk",
    "accelerometer_bias_instability",
    "gyroscope_noise_density",
    "gyroscope_random_walk",
    "gyroscope_bias_instability",
)


class NoiseModelError(PipelineError):
    """A noise model file that cannot be read or holds no usable model: names it and says why."""


@dataclass(frozen=True)
class NoiseModel:
    """One IMU's noise figures (see the module docstring for units); NaN where unknown."""

    accelerometer_noise_density: float = math.nan
    accelerometer_random_walk: float = math.nan
    accelerometer_bias_instability: float = math.nan
    gyroscope_noise_density: float = math.nan
    gyroscope_random_walk: float = math.nan
    gyroscope_bias_instability: float = math.nan
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The model as JSON-able data: ``format``, the six figures (``None`` where unknown) and
        ``source``. Kalibr's four keys are top-level, as in its ``imu.yaml``."""
        out: dict[str, Any] = {"format": JSON_FORMAT}
        for name in FIGURES:
            value = float(getattr(self, name))
            out[name] = value if math.isfinite(value) else None
        out["source"] = self.source
        return out

    @classmethod
    def from_dict(cls, data: Any, where: str | Path = "noise model") -> NoiseModel:
        """The model from :meth:`to_dict`'s data (other keys, e.g. a whole ``imulog noise``
        document, are ignored; a missing or ``null`` figure is unknown).

        Raises:
            NoiseModelError: not a mapping, a figure that is not a non-negative number, or no
                figure at all.
        """
        if not isinstance(data, dict):
            raise NoiseModelError(where, "is not a JSON object of noise figures")
        values: dict[str, float] = {}
        for name in FIGURES:
            value = data.get(name)
            if value is None:
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or value < 0
                or not math.isfinite(value)
            ):
                raise NoiseModelError(
                    where, f"{name} must be a non-negative number or null, got {value!r}"
                )
            values[name] = float(value)
        if not values:
            raise NoiseModelError(where, f"holds none of the noise figures ({', '.join(FIGURES)})")
        source = data.get("source")
        return cls(**values, source=str(source) if source else str(where))

    @classmethod
    def load(cls, path: str | Path) -> NoiseModel:
        """The model in a JSON file written by ``imulog noise -o`` (or any JSON object with the
        Kalibr key names); ``source`` is the file.

        Raises:
            NoiseModelError: the file cannot be read, is not JSON, or holds no model.
        """
        path = Path(path)
        if path.is_dir():
            raise NoiseModelError(
                path,
                "is a folder, not a noise model file (give the .json that `imulog noise -o` wrote)",
            )
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except OSError as err:
            raise NoiseModelError(path, f"cannot read ({err.strerror or err})") from err
        except (UnicodeDecodeError, ValueError) as err:
            raise NoiseModelError(path, f"is not JSON ({err})") from err
        model = cls.from_dict(data, path)
        return cls(
            **{f.name: getattr(model, f.name) for f in fields(cls) if f.name != "source"},
            source=str(path),
        )

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text (a Kalibr ``imu.yaml`` reads it too: JSON is YAML)."""
        return json.dumps(self.to_dict(), indent=2) + "\n"
