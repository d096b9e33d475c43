"""The observer node's live check of its parameters (its /diagnostics; pure numpy): J_m from
the torque steps of the last seconds of samples (``InertiaWatch``) and r from GNSS fixes over
low-creep running (``RadiusWatch``), both by ``calibration``'s fits."""

from __future__ import annotations

import numpy as np

from adhesion_sensor.core.calibration import (
    LOW_MU,
    WINDOW,
    Estimate,
    RadiusRuns,
    combine,
    fix_noise,
    inertia_windows,
    radius_runs,
)
from adhesion_sensor.core.geodesy import to_local
from adhesion_sensor.core.kernels.watch import ring_put

#: The node's own check of J_m (``InertiaWatch``): the share by which the data must contradict
#: it, in at least CHECK_WINDOWS windows, beyond their 95 % interval.
CHECK_TOLERANCE = 0.15
CHECK_WINDOWS = 2
CHECK_SPAN = 2.0            # [s] the longest interval between two ``InertiaWatch.update``


class InertiaWatch:
    """The live data against the J_m parameter (the observer node's /diagnostics): the last
    CHECK_SPAN + 2 WINDOW seconds of every axle's samples in a ring, searched by ``update``
    for the windows of ``inertia_windows``, whose estimates accumulate per axle."""

    def __init__(self, n_axles: int, period: float, inertia):
        capacity = int((CHECK_SPAN + 2 * WINDOW) / period) + 1
        self.t = np.zeros(capacity)
        self.ring = np.zeros((capacity, 3, n_axles))   # angle, torque, taken
        self.count = np.zeros(2, np.int64)              # head, size
        #: what ``kernels.ring_put`` takes (the node's lane writes the ring in its own call)
        self.arrays = (self.t, self.ring, self.count, True)
        self.inertia = np.broadcast_to(np.asarray(inertia, float), n_axles).copy()
        self.windows: list[list[tuple[float, float]]] = [[] for _ in range(n_axles)]
        self.last_centre = np.full(n_axles, -np.inf)

    def feed(self, stamp: float, theta: np.ndarray, torque: np.ndarray,
             taken: np.ndarray) -> None:
        """One sample: stamp [s], every axle's unwrapped angle [rad], torque [N m], and whether
        the gate took it (a window with a rejected sample is not fitted)."""
        ring_put(self.t, self.ring, self.count, stamp, theta, torque, taken)

    def ordered(self) -> tuple[np.ndarray, np.ndarray]:
        """The ring's stamps and samples in time order, from after its last time reset or
        jump back."""
        head, size = (int(x) for x in self.count)
        order = (np.arange(size) + (head - size)) % len(self.t)
        t = self.t[order]
        if np.any(np.diff(t) <= 0):      # a reset or time jump in the ring: start afresh
            keep = int(np.flatnonzero(np.diff(t) <= 0)[-1]) + 1
            order, t = order[keep:], t[keep:]
        return t, self.ring[order]

    def recent(self) -> tuple[float, float]:
        """(the largest |torque| [N m] the gate took in the ring's samples, the median rate
        [Hz] of its samples; NaN where fewer than 10 samples): what a live change of
        max_abs_torque or expected_rate is checked against
        (``AdhesionPipeline.check``)."""
        t, samples = self.ordered()
        if len(t) < 10:
            return np.nan, np.nan
        taken = samples[:, 2] == 1.0
        torque = np.abs(samples[:, 1])[taken]
        return (float(torque.max()) if torque.size else np.nan,
                float(1.0 / np.median(np.diff(t))))

    def update(self) -> tuple[np.ndarray, np.ndarray]:
        """Fit the windows centred after the last one tried per axle; returns ``ordered()``
        (``RadiusWatch.update`` reads the same samples)."""
        t, samples = self.ordered()
        if len(t) < 10:
            return t, samples
        self.last_centre[self.last_centre > t[-1]] = -np.inf    # time went back: afresh
        for i in range(samples.shape[2]):
            found, self.last_centre[i] = inertia_windows(
                t, samples[:, 0, i], samples[:, 1, i], self.last_centre[i],
                samples[:, 2, i] == 1.0)
            self.windows[i] += found
        return t, samples

    def verdict(self, i: int) -> tuple[Estimate | None, bool]:
        """``inertia_verdict`` of axle i's windows so far."""
        return inertia_verdict(self.windows[i], float(self.inertia[i]))


def inertia_verdict(windows: list[tuple[float, float]], inertia: float
                    ) -> tuple[Estimate | None, bool]:
    """(J_m [kg m^2] from ``windows``, or None without one; whether it contradicts the
    parameter ``inertia`` by more than CHECK_TOLERANCE beyond its interval in CHECK_WINDOWS
    windows or more)."""
    if not windows:
        return None, False
    estimate = combine(*zip(*windows), len(windows) * WINDOW)
    off = abs(estimate.value - inertia)
    return estimate, (estimate.windows >= CHECK_WINDOWS and off > estimate.ci95
                      and off > CHECK_TOLERANCE * inertia)


def inertia_message(inertia: float, estimate: Estimate) -> str:
    """The words of a contradicted J_m, as /diagnostics and the replay's report say them."""
    return (f"motor_inertia {inertia:g} kg m^2 contradicted: the data suggest "
            f"{estimate.value:.4g} +- {estimate.ci95:.2g}")


class InertiaScan:
    """The inertia watch over a whole recording, in blocks (the replay's report): each block's
    samples with the last 2 WINDOW seconds before them, in pieces of CHECK_SPAN seconds as the
    node's ring holds them, searched for the windows of ``inertia_windows``; ``verdict`` as the
    node's. Samples with a non-finite value or an effort beyond ``max_abs_torque`` are not
    taken; a repeated stamp is left out, and where the stamps go back the scan starts afresh
    (``feed``)."""

    def __init__(self, n_axles: int, inertia, unwrap_period: float, max_abs_torque: float):
        self.inertia = np.broadcast_to(np.asarray(inertia, float), n_axles).copy()
        self.unwrap_period, self.max_abs_torque = unwrap_period, max_abs_torque
        self.windows: list[list[tuple[float, float]]] = [[] for _ in range(n_axles)]
        self.last_centre = np.full(n_axles, -np.inf)
        #: the samples kept for the next block: stamps, unwrapped angles, torques, taken, and
        #: the last raw angle (the unwrapping's reference)
        self.tail: tuple | None = None

    def feed(self, stamp: np.ndarray, position: np.ndarray, effort: np.ndarray) -> None:
        """A block of messages of the observed layout: stamps (m,) [s], raw angles and
        efforts (m, n) [rad, N m]. Where the stamps go back (a time reset, a bag replayed in
        a loop) the scan starts afresh from there, as the node's ring does; the windows found
        so far are kept."""
        start = 0
        for back in [*(np.flatnonzero(np.diff(stamp) < 0) + 1), len(stamp)]:
            if start < back and self.tail is not None and stamp[start] < self.tail[0][-1]:
                self.tail = None
                self.last_centre[:] = -np.inf
            self._feed_rising(stamp[start:back], position[start:back], effort[start:back])
            start = back

    def _feed_rising(self, stamp: np.ndarray, position: np.ndarray,
                     effort: np.ndarray) -> None:
        """``feed`` of stamps that do not go back (a repeated stamp is left out)."""
        before = -np.inf if self.tail is None else self.tail[0][-1]
        rising = stamp > np.concatenate([[before], stamp[:-1]])
        t, raw, torque = stamp[rising], position[rising], effort[rising]
        if not len(t):
            return
        taken = np.isfinite(raw) & np.isfinite(torque) & (np.abs(torque) <= self.max_abs_torque)
        # a non-finite angle holds the last finite one (its windows are not taken)
        held = np.maximum.accumulate(np.where(np.isfinite(raw), np.arange(len(t))[:, None], 0),
                                     axis=0)
        filled = np.take_along_axis(raw, held, axis=0)
        filled = np.where(np.isfinite(filled), filled, 0.0)
        if self.tail is not None:
            t0, theta0, torque0, taken0, last_raw = self.tail
            reference = np.where(np.isfinite(last_raw), last_raw, filled[0])
            theta = self._unwrap(np.vstack([reference, filled]))[1:] - reference + theta0[-1]
            t = np.concatenate([t0, t])
            theta = np.vstack([theta0, theta])
            torque = np.vstack([torque0, torque])
            taken = np.vstack([taken0, taken])
        else:
            theta = self._unwrap(filled)
        last_raw = filled[-1]
        start = 0
        while start < len(t):
            end = int(np.searchsorted(t, t[start] + CHECK_SPAN + 2 * WINDOW))
            self._scan(t[start:end], theta[start:end], torque[start:end], taken[start:end])
            if end >= len(t):
                break
            start = int(np.searchsorted(t, t[end] - 2 * WINDOW))
        keep = int(np.searchsorted(t, t[-1] - 2 * WINDOW))
        self.tail = (t[keep:], theta[keep:], torque[keep:], taken[keep:], last_raw)

    def _unwrap(self, theta: np.ndarray) -> np.ndarray:
        if self.unwrap_period > 0.0:
            return np.unwrap(theta, period=self.unwrap_period, axis=0)
        return theta

    def _scan(self, t, theta, torque, taken) -> None:
        if len(t) < 10:
            return
        for i in range(theta.shape[1]):
            found, self.last_centre[i] = inertia_windows(
                t, theta[:, i], np.where(taken[:, i], torque[:, i], 0.0), self.last_centre[i],
                taken[:, i])
            self.windows[i] += found

    def verdict(self, i: int) -> tuple[Estimate | None, bool]:
        """``inertia_verdict`` of axle i's windows of the whole recording so far."""
        return inertia_verdict(self.windows[i], float(self.inertia[i]))


#: The node's own check of r (``RadiusWatch``): the share by which the data must contradict
#: it, beyond their 95 % interval (a worn wheel is about 6 % smaller than a new one).
RADIUS_TOLERANCE = 0.01
MAX_QUEUED_FIXES = 600      # fixes waiting for the samples to span them (a minute at 10 Hz)


class RadiusWatch:
    """The live data against the wheel_radius parameter (the observer node's /diagnostics,
    with GNSS): fixes queued by ``fix``; at each ``update`` every fix the inertia watch's ring
    spans gets each axle's angle at it, and the fix before it learns whether every sample in
    between was taken with abs(mu) < LOW_MU (eq. (9), the static load); ``radius_runs`` sums
    the low-creep chords per axle. Fixes without a position, or that the ring no longer
    spans, count as ``unused``."""

    def __init__(self, n: int, radius, gear_ratio: float, mu_per_load_torque):
        self.radius = np.broadcast_to(np.asarray(radius, float), n).copy()
        self.gear_ratio = gear_ratio
        self.mu_per_torque = np.broadcast_to(np.asarray(mu_per_load_torque, float), n).copy()
        self.queue: list[tuple[float, float, float, float]] = []
        #: matched fixes: stamp, latitude, longitude, each axle's angle, and whether the
        #: running up to the next fix was low-creep (False until that fix is matched)
        self.records: list[list] = []
        self.runs = [RadiusRuns() for _ in range(n)]
        self.joined = np.zeros(n, bool)     # a chord ended at records[0]
        self.received = self.unused = 0
        self.sigma = 0.0        # [m] the fixes' RMS error per axis

    def fix(self, stamp: float, latitude: float, longitude: float, variance: float) -> None:
        """One GNSS fix: stamp [s] (the samples' clock), position [deg], its east variance
        [m^2] (0: unknown, then taken from the fixes' scatter)."""
        self.received += 1
        if not (np.isfinite(stamp) and np.isfinite(latitude) and np.isfinite(longitude)):
            self.unused += 1
            return
        self.queue.append((stamp, latitude, longitude, variance))
        if variance > 0:
            self.sigma = max(self.sigma, float(np.sqrt(variance)))
        if len(self.queue) > MAX_QUEUED_FIXES:
            self.queue.pop(0)
            self.unused += 1

    def update(self, t: np.ndarray, ring: np.ndarray) -> None:
        """Match the queued fixes the ring spans (``t``, ``ring``: the inertia watch's samples
        in time order, as its ``update`` returns them), and add the chords they complete."""
        if len(t) < 2 or not self.queue:
            return
        if self.records and t[-1] < self.records[-1][0]:     # time went back: chords afresh
            self.records, self.joined[:] = [], False
        waiting = []
        for stamp, lat, lon, _ in sorted(self.queue):
            previous = self.records[-1][0] if self.records else -np.inf
            if stamp > t[-1]:
                waiting.append((stamp, lat, lon, _))
                continue
            if stamp < t[0] or stamp <= previous:
                self.unused += 1
                continue
            if previous >= t[0]:
                span = (t > previous) & (t <= stamp)
                self.records[-1][4] = (ring[span, 2, :] == 1.0).all(axis=0) & np.all(
                    np.abs(ring[span, 1, :]) * self.mu_per_torque < LOW_MU, axis=0)
            theta = np.array([np.interp(stamp, t, ring[:, 0, i]) for i in range(ring.shape[2])])
            self.records.append([stamp, lat, lon, theta, np.zeros(ring.shape[2], bool)])
        self.queue = waiting
        done = self.records[:-1]           # the last one's running after it is not known yet
        if len(done) < 2:
            return
        stamps, lat, lon = (np.array([r[k] for r in done]) for k in range(3))
        sigma = self.sigma or fix_noise(*to_local(lat, lon, (lat[0], lon[0])))
        spent = 0                          # the same for every axle (fix stamps only)
        for i, runs in enumerate(self.runs):
            theta = np.array([r[3][i] for r in done])
            mu = np.where([r[4][i] for r in done], 0.0, 1.0)
            found, spent, self.joined[i] = radius_runs(stamps, lat, lon, sigma, stamps, theta,
                                                       mu, bool(self.joined[i]))
            runs.add(found)
        self.records = self.records[spent:]

    def verdict(self, i: int) -> tuple[Estimate | None, bool]:
        """(axle i's r from the data so far, or None below MIN_DISTANCE; whether it
        contradicts the parameter by more than RADIUS_TOLERANCE beyond its interval)."""
        estimate = self.runs[i].estimate(self.gear_ratio)
        if estimate is None:
            return None, False
        off = abs(estimate.value - self.radius[i])
        return estimate, off > estimate.ci95 and off > RADIUS_TOLERANCE * self.radius[i]
