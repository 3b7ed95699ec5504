"""Earth model: normal gravity."""

from __future__ import annotations

import numpy as np

#: Latitude (deg) and height (m) used when a session does not say where it was recorded: the paper's
#: test site, Riga.
DEFAULT_LATITUDE_DEG = 56.95
DEFAULT_HEIGHT_M = 10.0


def gravity(latitude_deg: float | np.ndarray, height_m: float | np.ndarray = 0.0) -> np.ndarray:
    """Normal gravity (m/s^2) from the International Gravity Formula (GRS80 short form).

    ``g = 9.780327 (1 + 0.0053024 sin^2(phi) - 0.0000058 sin^2(2 phi)) - 3.086e-6 h``

    This is the paper's equation 5 with its erratum fixed: the last term is ``sin^2(2 phi)``, not
    ``sin^2(phi)`` a second time. ``latitude_deg`` in degrees, ``height_m`` in metres above sea level.
    """
    phi = np.radians(np.asarray(latitude_deg, dtype=float))
    h = np.asarray(height_m, dtype=float)
    return (
        9.780327 * (1 + 0.0053024 * np.sin(phi) ** 2 - 0.0000058 * np.sin(2 * phi) ** 2)
        - 3.086e-6 * h
    )
