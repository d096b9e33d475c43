"""Adhesion events of one bag and low-adhesion spots of a fleet (pure numpy, no ROS).

Two kinds of event per joint, both sign-symmetric (traction and braking alike):

* ``flag``: an episode of the peak flag (docs/flag.md): the axle at or past the
  adhesion peak, so its |mu| is the adhesion the rail offered there;
* ``low_mu``: a span where the valid estimate has |mu| below a threshold while the motor asked
  for more: the demanded adhesion mu_d = mu + R_g J_m d(omega)/dt / (W g r) (paper eqs. (3) and
  (9): T_m = T_L + J_m d(omega)/dt) exceeds |mu| by a margin. A coasting axle or a light notch
  (low |mu| because little was asked) is no event.

Both are found incrementally, block by block, so a bag of any length needs constant memory.
Spots: events with a position, clustered over bags by single linkage within a radius.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from adhesion_sensor.core.geodesy import to_geodetic, to_local

EVENT_COLUMNS = ("bag", "joint", "kind", "start", "end", "duration", "min_mu", "mean_mu",
                 "latitude", "longitude", "spot")


@dataclass(frozen=True)
class EventSettings:
    """Thresholds of the events (docs/replay.md "Fleet survey")."""

    low_mu: float = 0.1              # [-] |mu| below this is low adhesion
    demand_margin: float = 0.005     # [-] mu_d must exceed |mu| by this for a low_mu span
    min_flag_duration: float = 0.05  # [s] shorter events are counted (``short``), not listed;
    min_low_mu_duration: float = 0.1  # longer than the observer's transient after a notch
    accel_to_mu: float = 0.0         # [s^2/rad] R_g J_m / (W g r): mu per rad/s^2 of motor
    #                                  acceleration (from the observer's physical parameters)
    joint_accel_to_mu: dict = field(default_factory=dict)   # the same per joint, where the
    #                                  physical parameters are given per joint


@dataclass
class Event:
    """One adhesion event of one joint: stamps [s], the least and the mean |mu| in it (the
    mean is what the rail offered: the least also sees the observer's transients)."""

    joint: str
    kind: str
    start: float
    end: float
    min_mu: float
    mean_mu: float


@dataclass
class _Span:
    """A condition tracked across blocks: the open span's start, least and summed |mu|."""

    start: float | None = None
    min_mu: float = np.inf
    sum_mu: float = 0.0
    count: int = 0
    last: float = 0.0

    def feed(self, t: np.ndarray, on: np.ndarray, mag: np.ndarray) -> list[tuple]:
        """Closed spans (start, end, least |mu|, mean |mu|) of this block; ``end`` is the stamp
        of the first sample without the condition. A span still open at the block's end
        carries over."""
        closed = []
        if not len(t):
            return closed
        change = np.flatnonzero(np.diff(on.astype(np.int8))) + 1
        bounds = np.concatenate([[0], change, [len(t)]])
        for a, b in itertools.pairwise(bounds):
            if on[a]:
                if self.start is None:
                    self.start, self.min_mu = float(t[a]), np.inf
                    self.sum_mu, self.count = 0.0, 0
                self.min_mu = min(self.min_mu, float(mag[a:b].min()))
                self.sum_mu += float(mag[a:b].sum())
                self.count += int(b - a)
            elif self.start is not None:
                closed.append((self.start, float(t[a]), self.min_mu, self.sum_mu / self.count))
                self.start = None
        self.last = float(t[-1])
        return closed

    def close(self) -> list[tuple]:
        """The span open at the end of the bag, ending at the last sample."""
        if self.start is None:
            return []
        span = (self.start, self.last, self.min_mu, self.sum_mu / self.count)
        self.start = None
        return [span]


@dataclass
class _JointStats:
    samples: int = 0
    valid: int = 0
    flagged_time: float = 0.0
    sum_mu: float = 0.0
    min_mu: float = np.inf
    last_stamp: float | None = None
    last_flag: bool = False
    flag: _Span = field(default_factory=_Span)
    low: _Span = field(default_factory=_Span)


class EventTracker:
    """Events and per-joint statistics of one bag, fed block by block in stamp order."""

    def __init__(self, settings: EventSettings):
        self.settings = settings
        self.joints: dict[str, _JointStats] = {}
        self.events: list[Event] = []
        self.short = {"flag": 0, "low_mu": 0}

    def feed(self, joint: str, stamp: np.ndarray, mu: np.ndarray, peak: np.ndarray,
             valid: np.ndarray, motor_accel: np.ndarray) -> None:
        """Samples of one joint: stamps [s], mu [-], flag, validity, motor acceleration
        [rad/s^2] (the estimate's)."""
        s = self.settings
        st = self.joints.setdefault(joint, _JointStats())
        mag = np.abs(mu)
        flagged = peak & valid
        demand = np.abs(mu + s.joint_accel_to_mu.get(joint, s.accel_to_mu) * motor_accel)
        low = valid & (mag < s.low_mu) & (demand > mag + s.demand_margin)
        # flagged time: each sample's flag holds until the next sample of the joint
        t = np.concatenate([[st.last_stamp], stamp]) if st.last_stamp is not None else stamp
        f = np.concatenate([[st.last_flag], flagged]) if st.last_stamp is not None else flagged
        st.flagged_time += float(np.sum(np.diff(t) * f[:-1]))
        st.samples += len(stamp)
        st.valid += int(valid.sum())
        if valid.any():
            st.sum_mu += float(mag[valid].sum())
            st.min_mu = min(st.min_mu, float(mag[valid].min()))
        if len(stamp):
            st.last_stamp, st.last_flag = float(stamp[-1]), bool(flagged[-1])
        self._add(joint, "flag", st.flag.feed(stamp, flagged, mag))
        self._add(joint, "low_mu", st.low.feed(stamp, low, mag))

    def _add(self, joint: str, kind: str, spans: list[tuple]) -> None:
        for start, end, min_mu, mean_mu in spans:
            shortest = self.settings.min_flag_duration if kind == "flag" \
                else self.settings.min_low_mu_duration
            if end - start < shortest:
                self.short[kind] += 1
                continue
            self.events.append(Event(joint, kind, start, end, min_mu, mean_mu))

    def finish(self) -> list[Event]:
        """Close the spans still open; every event of the bag in start order."""
        for joint, st in self.joints.items():
            self._add(joint, "flag", st.flag.close())
            self._add(joint, "low_mu", st.low.close())
        return sorted(self.events, key=lambda e: (e.start, e.joint, e.kind))

    def statistics(self) -> dict[str, dict]:
        """Per joint: samples, flagged time [s], least and mean |mu| of the valid samples."""
        return {j: {"samples": st.samples, "flagged_time": st.flagged_time,
                    "min_mu": st.min_mu if st.valid else None,
                    "mean_mu": st.sum_mu / st.valid if st.valid else None}
                for j, st in self.joints.items()}


def positions_at(stamps: np.ndarray, fix_stamps: np.ndarray, latitude: np.ndarray,
                 longitude: np.ndarray, max_gap: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """(latitude, longitude) [deg] at ``stamps`` [s], interpolated between GNSS fixes; NaN
    where the nearest fix is more than ``max_gap`` [s] away (no position known)."""
    stamps = np.asarray(stamps, float)
    if not len(fix_stamps):
        nan = np.full(len(stamps), np.nan)
        return nan, nan.copy()
    lat = np.interp(stamps, fix_stamps, latitude)
    lon = np.interp(stamps, fix_stamps, longitude)
    after = np.searchsorted(fix_stamps, stamps)
    last = len(fix_stamps) - 1
    nearest = np.minimum(np.abs(stamps - fix_stamps[np.clip(after - 1, 0, last)]),
                         np.abs(fix_stamps[np.clip(after, 0, last)] - stamps))
    far = nearest > max_gap
    lat[far], lon[far] = np.nan, np.nan
    return lat, lon


@dataclass
class Spot:
    """A place where events cluster: centre [deg], members, and the worst adhesion there (the
    least of its events' mean |mu|)."""

    latitude: float
    longitude: float
    events: int
    bags: int
    worst_mu: float
    kinds: dict[str, int]
    members: np.ndarray   # indices into the events given to ``cluster_spots``


def cluster_spots(latitude: np.ndarray, longitude: np.ndarray, event_mu: np.ndarray,
                  bags: list[str], kinds: list[str], radius: float = 20.0) -> list[Spot]:
    """Single-linkage clusters of event positions: two events closer than ``radius`` [m] are in
    one spot. The centre is the median of the members' positions. Events without a position
    (NaN) belong to no spot."""
    latitude, longitude = np.asarray(latitude, float), np.asarray(longitude, float)
    placed = np.flatnonzero(np.isfinite(latitude) & np.isfinite(longitude))
    if not len(placed):
        return []
    origin = (float(np.median(latitude[placed])), float(np.median(longitude[placed])))
    x, y = to_local(latitude[placed], longitude[placed], origin)
    parent = np.arange(len(placed))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    order = np.argsort(x)
    xs = x[order]
    for a in range(len(order)):
        b = a + 1
        while b < len(order) and xs[b] - xs[a] < radius:
            i, j = order[a], order[b]
            if np.hypot(x[i] - x[j], y[i] - y[j]) < radius:
                parent[root(i)] = root(j)
            b += 1
    groups: dict[int, list[int]] = {}
    for i in range(len(placed)):
        groups.setdefault(root(i), []).append(i)
    spots = []
    for members in groups.values():
        idx = placed[members]
        lat, lon = to_geodetic(np.median(x[members]), np.median(y[members]), origin)
        counted: dict[str, int] = {}
        for k in idx:
            counted[kinds[k]] = counted.get(kinds[k], 0) + 1
        spots.append(Spot(float(lat), float(lon), len(idx), len({bags[k] for k in idx}),
                          float(np.min(np.asarray(event_mu, float)[idx])), counted, idx))
    return sorted(spots, key=lambda s: (s.latitude, s.longitude))
