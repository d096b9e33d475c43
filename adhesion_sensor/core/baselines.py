"""Baseline estimators on the same interface as the cascaded SMO (pure numpy), for comparison.

All take (theta [rad], T_m [N m], dt [s]) per axle and return an ``Estimate``; they use the same
physical parameters, bandwidths and start-up as the SMO (``ObserverBase``), so the benchmark
compares methods, not tuning effort:

* ``dob``: the reduced-order load-torque disturbance observer assuming dT_L/dt = 0 (paper eq.
  (13), Takaoka/Ohishi style): speed by differencing the encoder, T_L = F(s) (T_m - J_m s omega)
  with a second-order filter at W = 2 omega_o, d(mu)/dt by differencing that estimate (filtered
  at omega_o).
* ``kalman``: a Kalman filter on (theta, omega, T_L, dT_L/dt) with an integrated random-walk
  load model; measurement noise of a 16-bit encoder, process noise set for a bandwidth of
  omega_o (the bandwidth of the SMO's derivative observer).
* ``sto``: a third-order super-twisting (Levant robust exact differentiator) observer on the
  motor equation with Lipschitz constant L = |dT_L/dt|max / J_m and Levant's gains (2, 2.12,
  1.1); T_L = -J_m z2 and dT_L/dt from its switching term through the same filter as the SMO.
  Explicit Euler, as it is usually coded.
* ``sto_implicit``: the same observer with the relays discretised implicitly
  (``ImplicitSuperTwistingObserver``): the fair sliding-mode baseline at the sample rate.
"""

from __future__ import annotations

import numpy as np

from adhesion_sensor.core.gains import AxleParameters, SmoGains
from adhesion_sensor.core.observer import Estimate, ObserverBase

ENCODER_BITS = 16            # assumed encoder resolution of the Kalman filter's noise model
STO_GAINS = (2.0, 2.12, 1.1)  # Levant's non-recursive 2nd-order differentiator gains
KALMAN_BANDWIDTH_FACTOR = 1.0  # Kalman filter bandwidth / omega_o


class DisturbanceObserver(ObserverBase):
    """Reduced-order disturbance observer, paper eq. (13) (dT_L/dt assumed zero)."""

    def __init__(self, params: AxleParameters, gains: SmoGains, n_axles: int):
        super().__init__(params, gains, n_axles)
        z = np.zeros
        self.last_theta, self.speed, self.inner, self.load = z(n_axles), z(n_axles), \
            z(n_axles), z(n_axles)
        self.load_prev, self.load_dot = z(n_axles), z(n_axles)

    def retune(self, params: AxleParameters, gains: SmoGains) -> None:
        self.params, self.gains = params, gains

    def _on_first(self, mask, theta, torque) -> None:
        self.last_theta[mask] = theta[mask]
        self.load[mask] = self.load_prev[mask] = torque[mask]
        self.load_dot[mask] = 0.0

    def _on_second(self, mask, theta, torque, speed) -> None:
        self.speed[mask] = speed[mask]
        self.last_theta[mask] = theta[mask]
        w = self.gains.load_filter_bandwidth
        self.inner[mask] = torque[mask] + w * self.params.motor_inertia * speed[mask]

    def step(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
             active: np.ndarray | None = None) -> Estimate:
        act, theta, torque, dt = self._inputs(theta, torque, dt, active, self.last_theta,
                                              self.load)
        run, h = self._start(theta, torque, dt, act)
        j, w = self.params.motor_inertia, self.gains.load_filter_bandwidth
        speed = np.where(run, (theta - self.last_theta) / np.where(run, dt, 1.0), self.speed)
        self.last_theta = np.where(act, theta, self.last_theta)
        self.speed = speed
        a = 1.0 - np.exp(-w * h)
        # T_L = w/(s+w) (T_m - J s omega): filter T_m + w J omega, subtract w J omega; then a
        # second first-order stage at w.
        self.inner = self.inner + a * (torque + w * j * speed - self.inner)
        raw = self.inner - w * j * speed
        self.load_prev = np.where(run, self.load, self.load_prev)
        self.load = self.load + a * (raw - self.load)
        rate = (self.load - self.load_prev) / np.where(run, dt, 1.0)
        b = 1.0 - np.exp(-self.gains.filter_bandwidth * h)
        self.load_dot = self.load_dot + b * (np.where(run, rate, 0.0) - self.load_dot)
        return self._estimate(torque, h, self.load.copy(), self.load, self.load_dot,
                              speed.copy(), np.zeros(self.n), act)


class KalmanObserver(ObserverBase):
    """Kalman filter on x = (theta, omega, T_L, dT_L/dt), measurement theta."""

    def __init__(self, params: AxleParameters, gains: SmoGains, n_axles: int):
        super().__init__(params, gains, n_axles)
        self.x = np.zeros((n_axles, 4))
        self.p = np.zeros((n_axles, 4, 4))
        self.torque_prev = np.zeros(n_axles)
        self._cache: dict = {}
        self.retune(params, gains)

    def retune(self, params: AxleParameters, gains: SmoGains) -> None:
        self.params, self.gains = params, gains
        self.r = (2.0 * np.pi / 2 ** ENCODER_BITS) ** 2 / 12.0
        self._cache.clear()

    def _model(self, dt: float):
        """Discrete (F, B, Q) for step dt (Van Loan), cached."""
        key = round(dt, 9)
        if key not in self._cache:
            j = self.params.motor_inertia
            a = np.zeros((4, 4))
            a[0, 1], a[1, 2], a[2, 3] = 1.0, -1.0 / j, 1.0
            f = np.eye(4) + a * dt + a @ a * dt ** 2 / 2 + a @ a @ a * dt ** 3 / 6
            b = np.array([dt ** 2 / (2 * j), dt / j, 0.0, 0.0])
            # jerk noise density chosen so the filter's bandwidth is about 2 omega_o
            wc = KALMAN_BANDWIDTH_FACTOR * self.gains.filter_bandwidth
            q = j ** 2 * self.r * dt * wc ** 8
            big = np.zeros((8, 8))
            big[:4, :4], big[4:, 4:] = -a, a.T
            big[3, 7] = q
            m = _expm(big * dt)
            qd = m[4:, 4:].T @ m[:4, 4:]
            self._cache[key] = (f, b, 0.5 * (qd + qd.T))
        return self._cache[key]

    def _on_first(self, mask, theta, torque) -> None:
        self.x[mask] = 0.0
        self.x[mask, 0] = theta[mask]
        self.x[mask, 2] = torque[mask]
        self.torque_prev[mask] = torque[mask]

    def _on_second(self, mask, theta, torque, speed) -> None:
        self.x[mask, 0], self.x[mask, 1] = theta[mask], speed[mask]
        p0 = np.diag([self.r, 10.0, (0.1 / self.mu_per_load_torque) ** 2,
                      (1.0 / self.mu_per_load_torque) ** 2])
        self.p[mask] = p0
        self.torque_prev[mask] = torque[mask]

    def step(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
             active: np.ndarray | None = None) -> Estimate:
        act, theta, torque, dt = self._inputs(theta, torque, dt, active, self.x[:, 0],
                                              self.x[:, 2])
        run, h = self._start(theta, torque, dt, act)
        for i in np.flatnonzero(run):
            f, b, q = self._model(float(dt[i]))
            x = f @ self.x[i] + b * self.torque_prev[i]
            p = f @ self.p[i] @ f.T + q
            s = p[0, 0] + self.r
            k = p[:, 0] / s
            x = x + k * (theta[i] - x[0])
            self.p[i] = p - np.outer(k, p[0])
            self.x[i] = x
        self.torque_prev = np.where(act, torque, self.torque_prev)
        load = self.x[:, 2].copy()
        return self._estimate(torque, h, load, load, self.x[:, 3].copy(), self.x[:, 1].copy(),
                              theta - self.x[:, 0], act)


class SuperTwistingObserver(ObserverBase):
    """Third-order super-twisting (Levant differentiator) observer of the motor equation (3)."""

    def __init__(self, params: AxleParameters, gains: SmoGains, n_axles: int):
        super().__init__(params, gains, n_axles)
        z = np.zeros
        self.z0, self.z1, self.z2, self.rate = z(n_axles), z(n_axles), z(n_axles), z(n_axles)
        self.load = z(n_axles)
        self.lipschitz = gains.kappa3 / params.motor_inertia / 3.0   # |dT_L/dt|max / J_m

    def retune(self, params: AxleParameters, gains: SmoGains) -> None:
        self.params, self.gains = params, gains
        self.lipschitz = gains.kappa3 / params.motor_inertia / 3.0

    def _on_first(self, mask, theta, torque) -> None:
        self.z0[mask] = theta[mask]
        self.z1[mask] = 0.0
        self.z2[mask] = -torque[mask] / self.params.motor_inertia
        self.load[mask] = torque[mask]
        self.rate[mask] = 0.0

    def _on_second(self, mask, theta, torque, speed) -> None:
        self.z0[mask], self.z1[mask] = theta[mask], speed[mask]

    def step(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
             active: np.ndarray | None = None) -> Estimate:
        act, theta, torque, dt = self._inputs(theta, torque, dt, active, self.z0, self.load)
        h = self._start(theta, torque, dt, act)[1]
        j = self.params.motor_inertia
        a0, a1, a2 = self.relay_gains()
        e = theta - self.z0
        sign = np.sign(e)
        v0 = a0 * np.abs(e) ** (2 / 3) * sign
        v1 = a1 * np.abs(e) ** (1 / 3) * sign
        v2 = a2 * sign
        self.z0 = self.z0 + h * (self.z1 + v0)
        self.z1 = self.z1 + h * (torque / j + self.z2 + v1)
        self.z2 = self.z2 + h * v2
        return self._output(torque, h, v2, e, act)


    def relay_gains(self) -> tuple[float, float, float]:
        """Levant's (l0 L^(1/3), l1 L^(2/3), l2 L) with L = |dT_L/dt|max / J_m."""
        l0, l1, l2 = STO_GAINS
        big_l = self.lipschitz
        return l0 * big_l ** (1 / 3), l1 * big_l ** (2 / 3), l2 * big_l

    def _output(self, torque, h, v2, e, act) -> Estimate:
        """T_L = -J_m z2 and dT_L/dt = -J_m v2 through the SMO's filters; the Estimate."""
        j = self.params.motor_inertia
        a = 1.0 - np.exp(-self.gains.load_filter_bandwidth * h)
        b = 1.0 - np.exp(-self.gains.filter_bandwidth * h)
        self.load = self.load + a * (-j * self.z2 - self.load)
        self.rate = self.rate + b * (-j * v2 - self.rate)
        return self._estimate(torque, h, self.load.copy(), self.load, self.rate.copy(),
                              self.z1.copy(), e, act)


class ImplicitSuperTwistingObserver(SuperTwistingObserver):
    """The same differentiator observer as ``sto`` with its relays discretised implicitly
    (backward Euler with the set-valued sign, solved in closed form per step: the 'implicit'
    scheme of Mojallizadeh, Brogliato & Acary 2021 for Levant's differentiator, in the spirit
    of Brogliato, Polyakov & Efimov 2020 for the super-twisting algorithm).

    With the next error e' = theta - z0', the step z2' = z2 + h v2, z1' = z1 + h (T_m/J + z2'
    + v1), z0' = z0 + h (z1' + v0) gives e' + h v0(e') + h^2 v1(e') + h^3 v2(e') = p, p the
    error the step would have without correction. v_i = l_i L^(i+1)/3 |e'|^((2-i)/3) sgn(e'):
    if |p| <= h^3 l2 L, e' = 0 and v2 = p / h^3 (inside the sign's set: no numerical
    chattering); otherwise s = |e'|^(1/3) is the one positive root of
    s^3 + h a0 s^2 + h^2 a1 s + h^3 a2 = |p| (Newton from above, monotone). Same gains,
    start-up and output filters as ``sto``."""

    NEWTON_STEPS = 8

    def step(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
             active: np.ndarray | None = None) -> Estimate:
        act, theta, torque, dt = self._inputs(theta, torque, dt, active, self.z0, self.load)
        h = self._start(theta, torque, dt, act)[1]
        j = self.params.motor_inertia
        a0, a1, a2 = self.relay_gains()
        p = theta - self.z0 - h * self.z1 - h * h * (torque / j + self.z2)
        s = implicit_root(np.abs(p), h * a0, h * h * a1, h ** 3 * a2, self.NEWTON_STEPS)
        sign = np.sign(p)
        e = sign * s ** 3
        v0, v1 = a0 * s * s * sign, a1 * s * sign
        sliding = s == 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            v2 = np.where(sliding, np.where(h > 0, p / np.where(h > 0, h, 1.0) ** 3, 0.0),
                          a2 * sign)
        self.z2 = self.z2 + h * v2
        self.z1 = self.z1 + h * (torque / j + self.z2 + v1)
        self.z0 = self.z0 + h * (self.z1 + v0)
        return self._output(torque, h, v2, e, act)


def implicit_root(target: np.ndarray, c2: np.ndarray, c1: np.ndarray, c0: np.ndarray,
                  steps: int) -> np.ndarray:
    """The s >= 0 with s^3 + c2 s^2 + c1 s + c0 = target (coefficients >= 0), 0 where
    target <= c0 (the relay's set-valued region). With r = target - c0, each of r^(1/3),
    (r / c2)^(1/2) and r / c1 bounds the root from above; the cubic is increasing and convex
    on s >= 0, so Newton from the least bound descends monotonically onto the root."""
    r = np.maximum(target - c0, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.minimum(np.cbrt(r), np.minimum(np.sqrt(r / c2), r / c1))
    s = np.where(np.isfinite(s), s, np.cbrt(r))
    for _ in range(steps):
        f = ((s + c2) * s + c1) * s - r
        slope = (3.0 * s + 2.0 * c2) * s + c1
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(slope > 0, np.maximum(s - f / np.where(slope > 0, slope, 1.0), 0.0),
                         0.0)
    return np.where(r > 0.0, s, 0.0)


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices)."""
    norm = np.abs(m).sum(axis=1).max()
    k = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0 else 0
    a = m / 2 ** k
    out, term = np.eye(len(m)), np.eye(len(m))
    for i in range(1, 20):
        term = term @ a / i
        out = out + term
    for _ in range(k):
        out = out @ out
    return out
