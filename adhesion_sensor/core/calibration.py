"""Commissioning: the motor inertia J_m and the wheel radius r of each axle from recordings
(``adhesion-calibrate``; pure numpy).

The node's live checks of both are ``parameter_watch``; the signals' plausibility findings
``plausibility``.

**J_m** (eq. (3), J_m d(omega)/dt = T_m - T_L). At a torque step the motor acceleration jumps
by the step / J_m while T_L, a function of the creep, is continuous; J_m shows in the angle as
long as T_L does not follow the torque within the window. Over a window of WINDOW seconds
centred on a torque change of at least EXCITATION of the torque's range within
EXCITATION_TIME, T_L is modelled as linear in time tau plus its dependence on the creep,
linearised: T_L = a0 + a1 tau + beta omega, beta = (r/R_g)^2 W g dmu/dv_s (eq. (1)-(2); the
train speed's part is in a1). Eq. (3) integrated twice is then linear in its unknowns:

    theta(tau) = c0 + c1 tau + (II(T_m) - beta I(theta - theta0) - a0 tau^2/2 - a1 tau^3/6) / J_m,

I and II the single and double integrals from the window's start (trapezoids). Least squares
give 1/J_m with its standard error and the coupling kappa = beta WINDOW / J_m (the window over
T_L's time constant J_m / beta in following the creep). A window counts when
- the torque is a step, not a ramp: its 10 ms moving average departs from its own best
  quadratic over the window by at least SHAPE of the range RMS (a torque quadratic over the
  window is indistinguishable from T_L, and only its noise would then "identify" J_m);
- abs(kappa) <= COUPLING: T_L follows the creep slowly (near the adhesion peak, on its falling
  branch, or on a flat curve). On a stable branch the creep follows the torque within 1-3 ms
  and the fit reads the train's reflected mass instead;
- J_m's standard error is below MAX_RELATIVE_ERROR of it.
Windows are combined in 1/J_m, the unknown each fit is linear in, so that its error is
additive there (a mean of J_m itself, weighted by errors proportional to each window's J_m,
would favour the windows that read low). Each window's standard error of 1/J_m is widened in
quadrature by MODEL_ERROR of the windows' median (the scatter of one axle's windows beyond
their standard errors on the commissioning benchmark); the inverse-variance mean's interval
is widened by their scatter (Birge ratio) where it exceeds their errors. An axle is
calibrated when its 95 % interval is within MAX_INTERVAL.

**r** (eq. (1), v_d = omega r / R_g). With v_s small, the distance the train runs equals the
wheel's: r = R_g D / (theta_end - theta_start). D is summed from the chords between GNSS fixes
RADIUS_WINDOW seconds apart over runs in which every sample's mu from the torque (eq. (9), the
static load) stays below LOW_MU (coasting, light torque: the creep is then below about 0.2 % of
the speed). The noise of the fixes telescopes along a run, so its error is about
sigma_fix sqrt(2 runs) / D; sigma_fix is the fixes' stated position covariance, else the RMS of
their second differences / sqrt(6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adhesion_sensor.core.geodesy import to_local

WINDOW = 0.2                # [s] J_m fit window
EXCITATION = 0.05           # [-] least torque change in EXCITATION_TIME, share of |T_m| range
EXCITATION_TIME = 0.02      # [s]
SHAPE = 0.02                # [-] least RMS departure of the torque from a quadratic, of range
SMOOTHING = 0.01            # [s] moving average of the torque for SHAPE (its noise out)
COUPLING = 1.5              # [-] largest abs(kappa) = WINDOW / (T_L's time constant)
MAX_RELATIVE_ERROR = 0.2    # [-] a window's J_m standard error / J_m to be used
MODEL_ERROR = 0.02          # [-] added in quadrature to each window's relative error
MAX_INTERVAL = 0.1          # [-] largest 95 % half-width / J_m of a calibrated value
LOW_MU = 0.02               # [-] |mu| from the torque below which the creep is negligible
RADIUS_WINDOW = 5.0         # [s] between the GNSS fixes of a chord
MIN_DISTANCE = 300.0        # [m] least low-creep distance for a wheel radius
Z95 = 1.96


@dataclass(frozen=True)
class Estimate:
    """A calibrated value with its 95 % confidence half-width and what it rests on."""

    value: float
    ci95: float
    windows: int
    basis: float = 0.0      # [m] distance (r) or [s] fitted time (J_m)


def double_integral(tau: np.ndarray, values: np.ndarray) -> np.ndarray:
    """II(values) from tau[0], trapezoids."""
    once = np.concatenate([[0.0], np.cumsum(0.5 * (values[1:] + values[:-1]) * np.diff(tau))])
    return np.concatenate([[0.0], np.cumsum(0.5 * (once[1:] + once[:-1]) * np.diff(tau))])


def inertia_window(t: np.ndarray, theta: np.ndarray, torque: np.ndarray
                   ) -> tuple[float, float, float]:
    """(J_m [kg m^2], its standard error, the coupling kappa [-]) fitted over one window
    (module docstring); NaN when the window cannot give them (J_m not identified)."""
    tau = t - t[0]
    angle = theta - theta[0]
    once = np.concatenate([[0.0], np.cumsum(0.5 * (angle[1:] + angle[:-1]) * np.diff(tau))])
    design = np.column_stack([np.ones_like(tau), tau, double_integral(tau, torque), once,
                              tau ** 2 / 2, tau ** 3 / 6])
    scale = np.abs(design).max(axis=0)
    scale[scale == 0] = 1.0
    a = design / scale
    coef, _, rank, _ = np.linalg.lstsq(a, angle, rcond=None)
    nan = float("nan")
    if rank < a.shape[1] or len(tau) <= a.shape[1]:
        return nan, nan, nan
    residual = angle - a @ coef
    cov = np.linalg.inv(a.T @ a) * (residual @ residual) / (len(tau) - a.shape[1])
    inverse, sigma = coef[2] / scale[2], np.sqrt(cov[2, 2]) / scale[2]
    if inverse <= 0:
        return nan, nan, nan
    coupling = -coef[3] / scale[3] * (tau[-1] - tau[0])
    return 1.0 / inverse, sigma / inverse ** 2, float(coupling)


def excitation_shape(t: np.ndarray, torque: np.ndarray, span: float) -> float:
    """RMS departure of the torque's SMOOTHING moving average from its least-squares quadratic
    over the window, as a share of ``span`` [N m] (a step: about 0.2 of its height; a ramp,
    or noise: about 0)."""
    k = max(1, round(SMOOTHING / float(np.median(np.diff(t)))))
    if len(t) < 2 * k + 4:
        return 0.0
    smooth = np.convolve(torque, np.ones(k) / k, mode="valid")
    tau = t[k // 2:k // 2 + len(smooth)] - t[0]
    design = np.column_stack([np.ones_like(tau), tau, tau ** 2])
    coef, *_ = np.linalg.lstsq(design, smooth, rcond=None)
    return float(np.sqrt(np.mean((smooth - design @ coef) ** 2)) / span)


def torque_span(torque: np.ndarray) -> float:
    """[N m] the scale of EXCITATION and SHAPE: the torque's range or largest magnitude."""
    return max(float(np.ptp(torque)), float(np.max(np.abs(torque)))) if len(torque) else 0.0


def inertia_centres(t: np.ndarray, torque: np.ndarray) -> list[int]:
    """Sample indices at the middle of a torque change of at least EXCITATION of the torque's
    range within EXCITATION_TIME, with the WINDOW around each inside the samples, at least
    WINDOW apart."""
    span = torque_span(torque)
    if span == 0.0:
        return []
    lag = max(1, round(EXCITATION_TIME / np.median(np.diff(t))))
    half = max(lag, round(0.5 * WINDOW / np.median(np.diff(t))))
    change = np.zeros(len(torque))
    change[lag:-lag] = np.abs(torque[2 * lag:] - torque[:-2 * lag])
    centres: list[int] = []
    # greedy, largest change first; ``taken`` marks the samples within 2 half of a centre
    taken = np.zeros(len(t), bool)
    candidates = np.flatnonzero(change >= EXCITATION * span)
    for k in candidates[np.argsort(-change[candidates], kind="stable")]:
        if k < half or k + half >= len(t) or taken[k]:
            continue
        centres.append(int(k))
        taken[max(0, k - 2 * half):k + 2 * half + 1] = True
    return sorted(centres)


def combine(values: list[float], sigmas: list[float], basis: float) -> Estimate:
    """J_m [kg m^2] with a 95 % interval from windows' J_m and the standard errors of their
    fits (module docstring): the inverse-variance mean of 1/J_m, each window's error widened
    by MODEL_ERROR of the windows' median in quadrature, the interval widened by the scatter
    (Birge ratio)."""
    j, s = np.asarray(values, float), np.asarray(sigmas, float)
    inverse = 1.0 / j
    model = MODEL_ERROR * float(np.median(inverse))
    w = 1.0 / ((s / j ** 2) ** 2 + model ** 2)
    mean = float((w * inverse).sum() / w.sum())
    sigma = float(np.sqrt(1.0 / w.sum()))
    if len(j) > 1:
        birge = float(np.sqrt((w * (inverse - mean) ** 2).sum() / (len(j) - 1)))
        sigma *= max(1.0, birge)
    return Estimate(1.0 / mean, Z95 * sigma / mean ** 2, len(j), basis)


def inertia_windows(t: np.ndarray, theta: np.ndarray, torque: np.ndarray,
                    after: float = -np.inf, taken: np.ndarray | None = None
                    ) -> tuple[list[tuple[float, float]], float]:
    """(J_m, its fit's standard error) of every window of one axle's samples (stamps
    [s], unwrapped angle [rad], torque [N m]; ``taken``: False where a sample was rejected,
    whose windows are skipped) centred after ``after`` [s] that passes the module docstring's
    tests, and the stamp of the last centre tried (``after`` if none); ``combine`` the
    windows, over all recordings, into its estimate."""
    half = round(0.5 * WINDOW / float(np.median(np.diff(t))))
    span = torque_span(torque)
    out, last = [], after
    for k in inertia_centres(t, torque):
        if t[k] <= after:
            continue
        window = slice(k - half, k + half + 1)
        last = float(t[k])
        if taken is not None and not taken[window].all():
            continue
        if excitation_shape(t[window], torque[window], span) < SHAPE:
            continue
        j, sigma, coupling = inertia_window(t[window], theta[window], torque[window])
        if np.isfinite(j) and abs(coupling) <= COUPLING and sigma < MAX_RELATIVE_ERROR * j:
            out.append((j, float(sigma)))
    return out, last


def inertia_estimate(windows: list[tuple[float, float]]) -> Estimate | None:
    """J_m from ``inertia_windows``' windows (``combine``); None without one, or when its
    95 % interval is wider than MAX_INTERVAL of it."""
    if not windows:
        return None
    estimate = combine(*zip(*windows), len(windows) * WINDOW)
    return estimate if estimate.ci95 <= MAX_INTERVAL * estimate.value else None


def fix_noise(x: np.ndarray, y: np.ndarray) -> float:
    """RMS error of one fix per axis [m], from the second differences of the positions (a
    smooth track leaves only the noise: var(d2) = 6 var)."""
    if len(x) < 5:
        return 0.0
    d2 = np.concatenate([np.diff(x, 2), np.diff(y, 2)])
    return float(np.sqrt(np.mean(d2 ** 2) / 6.0))


@dataclass
class RadiusRuns:
    """What the low-creep GNSS chords of one axle add up to, over one or more recordings."""

    distance: float = 0.0   # [m] summed chords
    turned: float = 0.0     # [rad] motor angle over them
    runs: int = 0           # separate runs of contiguous chords
    variance: float = 0.0   # [m^2] of the summed distance: 2 sigma_fix^2 per run

    def add(self, other: RadiusRuns) -> None:
        self.distance += other.distance
        self.turned += other.turned
        self.runs += other.runs
        self.variance += other.variance

    def estimate(self, gear_ratio: float) -> Estimate | None:
        """r = R_g D / angle [m]; None below MIN_DISTANCE."""
        if self.distance < MIN_DISTANCE or self.turned == 0:
            return None
        radius = gear_ratio * self.distance / self.turned
        return Estimate(radius, Z95 * np.sqrt(self.variance) / self.distance * radius,
                        self.runs, self.distance)


def radius_runs(fix_t: np.ndarray, fix_lat: np.ndarray, fix_lon: np.ndarray, fix_sigma: float,
                t: np.ndarray, theta: np.ndarray, mu: np.ndarray, joined: bool = False
                ) -> tuple[RadiusRuns, int, bool]:
    """The low-creep chords of one axle in one recording: GNSS fixes (stamps [s], latitude,
    longitude [deg], their RMS error per axis [m]) and the axle's samples (stamps, unwrapped
    angle, mu from the torque on the static load); each chord measured in the tangent plane
    at its first fix. Also the index of the fix the next chord would start from (the fixes
    before it are spent) and whether a chord ended there; ``joined``: a chord ended at fix 0
    (the run goes on)."""
    out = RadiusRuns()
    if len(fix_t) < 2 or len(t) < 2:
        return out, 0, joined
    bad = np.concatenate([[0], np.cumsum(np.abs(mu) >= LOW_MU)])
    idx = np.clip(np.searchsorted(t, fix_t), 0, len(t) - 1)
    inside = (fix_t >= t[0]) & (fix_t <= t[-1])
    last_end, a = (0 if joined else None), 0
    while a < len(fix_t):
        b = int(np.searchsorted(fix_t, fix_t[a] + RADIUS_WINDOW - 1e-6))
        if b >= len(fix_t):
            break
        if inside[a] and inside[b] and bad[idx[b] + 1] == bad[idx[a]]:
            x, y = to_local(fix_lat[b], fix_lon[b], (fix_lat[a], fix_lon[a]))
            chord = float(np.hypot(x, y))
            angle = abs(float(np.interp(fix_t[b], t, theta) - np.interp(fix_t[a], t, theta)))
            if chord > 0 and angle > 0:
                out.distance += chord
                out.turned += angle
                if last_end != a:
                    out.runs += 1
                    out.variance += 2.0 * fix_sigma ** 2
                last_end = b
        a = b
    return out, a, last_end == a
