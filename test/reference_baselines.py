"""Plain-numpy reference implementations of the baseline estimators (the package's code
before they were compiled, issue #27), against which ``kernels.baselines`` is tested: one
sample of every axle at a time, the start-up, flag signals, peak flag and divergence watch
called per axle from Python."""

from __future__ import annotations

import numpy as np

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.arrays import as_axles, as_block
from adhesion_sensor.core.gains import AxleParameters, SmoGains
from adhesion_sensor.core.observer import DivergenceWatch, Estimate
from adhesion_sensor.core.peak import PeakFlag


class ReferenceBase:
    """What every estimator of this package shares (``kernels.start_axle``,
    ``kernels.flag_signals``): per-axle start-up (the first sample sets the angle, the second
    the speed by finite difference and the load torque to T_m), the convergence age, and the
    signals the peak flag needs (the motor acceleration delayed like d(mu)/dt, and the torque
    rate). ``base`` holds that state, rows ``kernels.BASE_ROWS``."""

    def __init__(self, params: AxleParameters, gains: SmoGains, n_axles: int):
        self.params, self.gains, self.n = params, gains, n_axles
        self.base = np.zeros((len(kn.BASE_ROWS), n_axles))
        # the flag state the divergence watch resets when ``run`` is given no flag
        self._no_flag = np.zeros((len(kn.FLAG_ROWS), n_axles))
        self.settle_time = 8.0 / gains.filter_bandwidth

    @property
    def mu_per_load_torque(self) -> float:
        return self.params.mu_per_load_torque

    def _inputs(self, theta, torque, dt, active, held_theta, held_torque):
        """(active mask, theta, torque, dt) of one sample over the axles: an inactive axle's
        angle and torque are held at ``held_theta``, ``held_torque`` (its state stays)."""
        act = np.ones(self.n, bool) if active is None else np.asarray(active, bool)
        return (act, np.where(act, theta, held_theta), np.where(act, torque, held_torque),
                as_axles(dt, self.n))

    def _start(self, theta, torque, dt, act):
        """Start-up bookkeeping; returns (run, h): the axles to advance and their step (0
        elsewhere)."""
        phase, speed = np.zeros(self.n, np.int64), np.zeros(self.n)
        for i in np.flatnonzero(act):
            phase[i], speed[i] = kn.start_axle(self.base, i, theta[i], torque[i], dt[i])
        fresh, second, run = phase == kn.FRESH, phase == kn.SECOND, phase == kn.RUN
        if fresh.any():
            self._on_first(fresh, theta, torque)
        if second.any():
            self._on_second(second, theta, torque, speed)
        return run, np.where(run, dt, 0.0)

    def step(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
             active: np.ndarray | None = None) -> Estimate:
        """Advance the ``active`` axles by dt [s] with the measured motor angle theta [rad]
        and motor torque T_m [N m]."""
        raise NotImplementedError

    def run(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
            active: np.ndarray | None = None, flag: PeakFlag | None = None,
            watch: DivergenceWatch | None = None) -> np.ndarray:
        """A block of samples, arrays of shape (m, n_axles), as ``CascadedSMO.run``: this
        estimator's ``step`` per sample, then the compiled peak flag (``PeakFlag.update``) and
        divergence watch (``kernels.watch_axles``) that the SMO's compiled loop runs too.
        Returns the outputs, shape (m, len(kernels.OUT_ROWS), n)."""
        shape = (len(theta), self.n)
        theta, torque, dt = (as_block(x, shape) for x in (theta, torque, dt))
        active = np.ones(shape, bool) if active is None else as_block(active, shape, bool)
        out = np.empty((shape[0], len(kn.OUT_ROWS), self.n))
        over, bound, needed = (np.zeros(self.n), 0.0, 0) if watch is None else \
            (watch.over, self.gains.delta3, watch.samples)
        flag_state = self._no_flag if flag is None else flag.state
        for k in range(shape[0]):
            est = self.step(theta[k], torque[k], dt[k], active[k])
            go = active[k] & est.converged
            for i in np.flatnonzero(go if flag is not None else []):
                kn.peak_axle(flag.state, flag.config_vector, i, est.mu[i], est.mu_dot[i],
                             est.motor_accel[i], est.torque_rate[i], est.torque_surge[i],
                             torque[k, i], dt[k, i])
            peak = np.zeros(self.n, bool) if flag is None else flag.flag
            for r, name in enumerate(kn.OUT_ROWS[:kn.CONVERGED]):
                out[k, r] = getattr(est, name)
            out[k, kn.CONVERGED] = est.converged
            out[k, kn.PEAK] = peak & est.converged
            out[k, kn.DIVERGED] = 0.0
            for i in np.flatnonzero(active[k]):
                if kn.diverged(over, i, out[k, :, i], bound, needed):
                    kn.reset_start(self.base, i)
                    kn.reset_flag(flag_state, i)
                    out[k, kn.CONVERGED, i] = out[k, kn.PEAK, i] = 0.0
                    out[k, kn.DIVERGED, i] = 1.0
        return out

    def _on_first(self, mask, theta, torque) -> None:
        raise NotImplementedError

    def _on_second(self, mask, theta, torque, speed) -> None:
        raise NotImplementedError

    def _estimate(self, torque, h, load, load_filtered, load_dot, speed, residual,
                  act) -> Estimate:
        """Flag signals and the Estimate; ``load_filtered`` is the torque estimate the
        acceleration (T_m - T_L)/J_m is formed with."""
        accel, rate, surge = np.zeros(self.n), np.zeros(self.n), np.zeros(self.n)
        converged = np.zeros(self.n, bool)
        k = self.mu_per_load_torque
        for i in range(self.n):
            if act[i]:
                accel[i], rate[i], surge[i], converged[i] = kn.flag_signals(
                    self.base, i, torque[i], h[i], load_filtered[i], 0.0,
                    self.params.motor_inertia, self.gains.filter_bandwidth, self.settle_time,
                    k)
            else:
                accel[i] = self.base[kn.ACCEL_MATCHED, i]
                converged[i] = kn.converged_axle(self.base, i, self.settle_time)
        return Estimate(mu=k * load, mu_dot=k * load_dot, load_torque=load,
                        load_torque_dot=np.array(load_dot, float), motor_speed=speed,
                        motor_accel=accel, torque_rate=rate, torque_surge=surge,
                        residual=residual,
                        converged=converged)


ENCODER_BITS = 16            # assumed encoder resolution of the Kalman filter's noise model
STO_GAINS = (2.0, 2.12, 1.1)  # Levant's non-recursive 2nd-order differentiator gains
KALMAN_BANDWIDTH_FACTOR = 1.0  # Kalman filter bandwidth / omega_o


class DisturbanceObserver(ReferenceBase):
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
        self.load[mask] = self.load_prev[mask] = self.inner[mask] = torque[mask]
        self.load_dot[mask] = self.speed[mask] = 0.0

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


class KalmanObserver(ReferenceBase):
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


class SuperTwistingObserver(ReferenceBase):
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
