"""Latitude/longitude to local metres and back (pure numpy, no ROS).

A local tangent plane (equirectangular projection) about an origin: x east, y north [m] on a
sphere of the mean Earth radius. Over the few kilometres of a route section or a survey spot
its distance error stays below 0.1 %; it is not meant for whole networks (use a projected
coordinate system there).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

EARTH_RADIUS = 6_371_008.8   # [m] IUGG mean radius


def to_local(latitude: ArrayLike, longitude: ArrayLike, origin: tuple[float, float]
             ) -> tuple[np.ndarray, np.ndarray]:
    """(x east, y north) [m] of points [deg] relative to ``origin`` = (latitude, longitude)."""
    lat0, lon0 = np.radians(origin[0]), np.radians(origin[1])
    lat, lon = np.radians(np.asarray(latitude, float)), np.radians(np.asarray(longitude, float))
    return EARTH_RADIUS * np.cos(lat0) * (lon - lon0), EARTH_RADIUS * (lat - lat0)


def to_geodetic(x: ArrayLike, y: ArrayLike, origin: tuple[float, float]
                ) -> tuple[np.ndarray, np.ndarray]:
    """(latitude, longitude) [deg] of local points (x east, y north) [m]; inverse of
    ``to_local``."""
    lat0 = np.radians(origin[0])
    lat = origin[0] + np.degrees(np.asarray(y, float) / EARTH_RADIUS)
    lon = origin[1] + np.degrees(np.asarray(x, float) / (EARTH_RADIUS * np.cos(lat0)))
    return lat, lon
