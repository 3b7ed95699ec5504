"""Units of the field, converted to SI in one place: the ``g`` of datasheets, the km/h of cars,
the knots of GPS receivers.

Inside imulog everything is SI (m/s^2, m/s). A conversion keeps the arithmetic of the code it
serves, because a product by the reciprocal differs from a quotient in the last bit:
:func:`kmh_to_mps` divides by :data:`KMH_PER_MPS`, :func:`mps_to_kmh` multiplies by it, and code
that multiplies by one km/h in m/s uses :data:`MPS_PER_KMH`.
"""

from __future__ import annotations

#: Standard gravity (m/s^2 per g), the unit "g" of device datasheets; the local gravity is
#: :func:`imulog.schemas.earth.gravity`.
STANDARD_GRAVITY = 9.80665
#: km/h per m/s.
KMH_PER_MPS = 3.6
#: m/s per km/h (the reciprocal of :data:`KMH_PER_MPS`): one km/h in m/s.
MPS_PER_KMH = 1 / KMH_PER_MPS
#: m per nautical mile (NMEA speeds are in knots: nautical miles per hour).
METRES_PER_NAUTICAL_MILE = 1852.0
#: m/s per knot (0.514444...).
MPS_PER_KNOT = METRES_PER_NAUTICAL_MILE / 3600.0


def kmh_to_mps(speed_kmh: float) -> float:
    """``speed_kmh`` (km/h) in m/s: divided by :data:`KMH_PER_MPS`."""
    return speed_kmh / KMH_PER_MPS


def mps_to_kmh(speed_mps: float) -> float:
    """``speed_mps`` (m/s) in km/h: multiplied by :data:`KMH_PER_MPS`."""
    return speed_mps * KMH_PER_MPS
