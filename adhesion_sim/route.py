"""Where the train is: a route polyline and the GNSS receiver that reports positions on it.

The plant integrates the train's position along the track (``Plant.position`` [m], 0 at the
start of the run). A scenario's ``route`` places that track on the ground: the run starts
``start_distance`` metres along a polyline of (latitude, longitude) points, or along a straight
line from ``start`` with ``heading`` [deg, clockwise from north]. The receiver reports the
position of the leading axle at ``rate`` [Hz] with Gaussian horizontal noise ``noise`` [m],
as sensor_msgs/NavSatFix (docs/simulator.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adhesion_sensor.core.geodesy import to_geodetic, to_local

STRAIGHT_LENGTH = 1e6   # [m] extent of a route given as start and heading


@dataclass(frozen=True)
class Route:
    """A polyline of (latitude, longitude) [deg] points and where the run starts on it."""

    points: tuple[tuple[float, float], ...]
    start_distance: float = 0.0   # [m] along the polyline at plant position 0
    altitude: float = 0.0         # [m] above the WGS 84 ellipsoid, reported as is
    rate: float = 10.0            # [Hz] GNSS fixes per second
    noise: float = 0.0            # [m] RMS horizontal error of each fix
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.points) < 2:
            raise ValueError("route needs at least two points")
        x, y = self._local()
        legs = np.hypot(np.diff(x), np.diff(y))
        if np.any(legs <= 0.0):
            raise ValueError("route points must be distinct in a row")
        object.__setattr__(self, "_xy", (x, y))
        object.__setattr__(self, "_chainage", np.concatenate([[0.0], np.cumsum(legs)]))

    @classmethod
    def straight(cls, start: tuple[float, float], heading: float, **kwargs) -> Route:
        """A straight route from ``start`` (latitude, longitude) [deg] along ``heading`` [deg
        clockwise from north]."""
        h = math.radians(heading)
        lat, lon = to_geodetic(STRAIGHT_LENGTH * math.sin(h), STRAIGHT_LENGTH * math.cos(h),
                               start)
        return cls((tuple(start), (float(lat), float(lon))), **kwargs)

    @property
    def origin(self) -> tuple[float, float]:
        return self.points[0]

    @property
    def length(self) -> float:
        """[m] along the polyline."""
        return float(self._chainage[-1])

    def _local(self) -> tuple[np.ndarray, np.ndarray]:
        lat, lon = np.array(self.points, float).T
        return to_local(lat, lon, self.points[0])

    def at(self, distance) -> tuple[np.ndarray, np.ndarray]:
        """(latitude, longitude) [deg] at ``distance`` [m] along the polyline (clamped to its
        ends)."""
        x, y = self._xy
        d = np.clip(np.asarray(distance, float), 0.0, self.length)
        return to_geodetic(np.interp(d, self._chainage, x), np.interp(d, self._chainage, y),
                           self.origin)


class Gnss:
    """A receiver on the leading axle: ``fix(time, position)`` gives (latitude, longitude,
    altitude) when a fix is due at that sample time [s], else None."""

    def __init__(self, route: Route):
        self.route = route
        self.period = 1.0 / route.rate
        self.next_time = 0.0
        self.rng = np.random.default_rng(route.seed)

    def fix(self, time: float, position: float) -> tuple[float, float, float] | None:
        if time < self.next_time - 1e-9:
            return None
        self.next_time = (math.floor(time / self.period + 1e-9) + 1) * self.period
        lat, lon = self.route.at(self.route.start_distance + position)
        if self.route.noise:
            east, north = self.route.noise * self.rng.standard_normal(2)
            x, y = to_local(lat, lon, self.route.origin)
            lat, lon = to_geodetic(x + east, y + north, self.route.origin)
        return float(lat), float(lon), self.route.altitude
