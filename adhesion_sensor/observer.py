"""Cascaded sliding-mode observer of load torque, adhesion and their derivatives (paper §3).

Pure numpy, vectorised over axles: one ``step`` advances every axle by its own sample
interval. Explicit state (``ObserverState``) so the node, the replay tool and offline sweeps
share one implementation.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from adhesion_sensor.gains import AxleParameters, SmoGains


def relay(error: np.ndarray, height: float, layer: float) -> np.ndarray:
    """k sgn(e) with the paper's relay approximation sgn(e) ~ e / (|e| + delta)."""
    return height * error / (np.abs(error) + layer)


def relay_inverse(value: np.ndarray, height: float, layer: float) -> np.ndarray:
    """The error e whose relay output is ``value`` (clipped just inside the relay height)."""
    v = np.clip(value, -0.999 * height, 0.999 * height)
    return layer * v / (height - np.abs(v))


@dataclass
class ObserverState:
    """Observer state of every axle (arrays of length n_axles)."""

    x1: np.ndarray          # theta estimate of the load-torque observer (14) [rad]
    x2: np.ndarray          # omega estimate (14) [rad/s]
    z1: np.ndarray          # theta estimate of the derivative observer (30) [rad]
    z2: np.ndarray          # omega estimate (30) [rad/s]
    z3: np.ndarray          # T_L estimate (30) [N m]
    load_torque: np.ndarray      # filtered equivalent control of (29) [N m]
    load_torque_dot: np.ndarray  # filtered equivalent control of (53) [N m/s]
    torque_prev: np.ndarray      # T_m of the previous sample [N m]
    terms: np.ndarray            # (5, n) switching terms v1..v5 of the previous sample

    @classmethod
    def empty(cls, n: int) -> ObserverState:
        return cls(**{f.name: np.zeros((5, n) if f.name == "terms" else n)
                      for f in fields(cls)})


@dataclass
class Estimate:
    """Per-axle output of one step."""

    mu: np.ndarray               # eq. (9) [-]
    mu_dot: np.ndarray           # eq. (10) [1/s]
    load_torque: np.ndarray      # [N m]
    load_torque_dot: np.ndarray  # [N m/s]
    motor_speed: np.ndarray      # z2 + v3: the speed the derivative observer integrates [rad/s]
    motor_accel: np.ndarray      # filtered d(omega)/dt, delayed like mu_dot [rad/s^2]
    torque_rate: np.ndarray      # |T_m - T_m delayed 3/w| / (3/w) in mu units [1/s]
    residual: np.ndarray         # output error theta - z1 [rad]
    converged: np.ndarray        # bool: settled after start-up


class ObserverBase:
    """What every estimator of this package shares: per-axle start-up (the first sample sets
    the angle, the second the speed by finite difference and the load torque to T_m), the
    convergence age, and the signals the peak flag needs (the motor acceleration delayed like
    d(mu)/dt, and the torque rate)."""

    def __init__(self, params: AxleParameters, gains: SmoGains, n_axles: int):
        self.params, self.gains, self.n = params, gains, n_axles
        z = np.zeros
        self.started, self.primed = z(n_axles, bool), z(n_axles, bool)
        self.age, self.first_theta = z(n_axles), z(n_axles)
        self.wheel_accel, self.accel_matched, self.torque_slow = z(n_axles), z(n_axles), \
            z(n_axles)
        self.settle_time = 8.0 / gains.filter_bandwidth

    @property
    def mu_per_load_torque(self) -> float:
        return self.params.mu_per_load_torque

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the state of the masked axles (all by default); they restart at their next
        sample."""
        mask = np.ones(self.n, bool) if mask is None else np.asarray(mask, bool)
        self.started[mask] = False
        self.primed[mask] = False
        self.age[mask] = 0.0

    def _start(self, theta, torque, dt, act):
        """Start-up bookkeeping; returns (new, run, h): axles (re)initialised by this sample,
        axles to advance, and their step (0 elsewhere)."""
        fresh = act & ~self.started
        if fresh.any():
            self.first_theta[fresh] = theta[fresh]
            self.torque_slow[fresh] = torque[fresh]
            self.wheel_accel[fresh] = self.accel_matched[fresh] = self.age[fresh] = 0.0
            self.started[fresh] = True
            self._on_first(fresh, theta, torque)
        second = act & self.started & ~self.primed & ~fresh
        if second.any():
            speed = (theta - self.first_theta) / np.where(second, dt, 1.0)
            self.primed[second] = True
            self._on_second(second, theta, torque, speed)
        run = act & self.primed & ~second
        return fresh | second, run, np.where(run, dt, 0.0)

    def _on_first(self, mask, theta, torque) -> None:
        raise NotImplementedError

    def _on_second(self, mask, theta, torque, speed) -> None:
        raise NotImplementedError

    def _estimate(self, torque, h, load, load_filtered, load_dot, speed, residual) -> Estimate:
        """Flag signals and the Estimate; ``load_filtered`` is the torque estimate the
        acceleration (T_m - T_L)/J_m is formed with."""
        w = self.gains.filter_bandwidth
        a = 1.0 - np.exp(-w * h)
        self.wheel_accel = self.wheel_accel + a * (
            (torque - load_filtered) / self.params.motor_inertia - self.wheel_accel)
        # d(mu)/dt lags about 3/w (derivative observer 2/w, filter 1/w); the acceleration
        # 1/w, so one more first-order lag of 2/w aligns the two for the peak flag.
        b = 1.0 - np.exp(-0.5 * w * h)
        self.accel_matched = self.accel_matched + b * (self.wheel_accel - self.accel_matched)
        c = 1.0 - np.exp(-w / 3.0 * h)
        self.torque_slow = self.torque_slow + c * (torque - self.torque_slow)
        self.age = self.age + h
        k = self.mu_per_load_torque
        return Estimate(
            mu=k * load, mu_dot=k * load_dot, load_torque=load,
            load_torque_dot=np.array(load_dot, float), motor_speed=speed,
            motor_accel=self.accel_matched.copy(),
            torque_rate=np.abs(torque - self.torque_slow) * k * w / 3.0,
            residual=residual, converged=self.primed & (self.age >= self.settle_time))


class CascadedSMO(ObserverBase):
    """Load-torque observer (14)-(16), (24), (29) cascaded with the derivative observer
    (30)-(32), (43), (48), (53); mu and d(mu)/dt by (9)-(10).

    The first sample of an axle sets the angle estimates, the second its speed (finite
    difference) and the load torque to T_m (no acceleration): from then on the observer runs.
    """

    def __init__(self, params: AxleParameters, gains: SmoGains, n_axles: int):
        super().__init__(params, gains, n_axles)
        self.state = ObserverState.empty(n_axles)

    def _on_first(self, mask, theta, torque) -> None:
        s = self.state
        s.x1[mask] = s.z1[mask] = theta[mask]
        s.x2[mask] = s.z2[mask] = 0.0
        s.z3[mask] = s.load_torque[mask] = torque[mask]
        s.load_torque_dot[mask] = 0.0
        s.terms[:, mask] = 0.0
        s.torque_prev[mask] = torque[mask]

    def _on_second(self, mask, theta, torque, speed) -> None:
        s = self.state
        s.x1[mask] = s.z1[mask] = theta[mask]
        s.x2[mask] = s.z2[mask] = speed[mask]
        s.terms[:, mask] = 0.0
        s.torque_prev[mask] = torque[mask]

    def retune(self, params: AxleParameters, gains: SmoGains) -> None:
        """Switch parameters and gains between samples without a bump (bumpless transfer).

        The equilibria of (18)-(19) and (36)-(38) tie the switching terms to the plant:
        v2 = -T_L/J_m, v1 = e2 = omega - x2, v3 = E2 = omega - z2, T_L = z3 - J_m v4. Keeping
        T_L (29), dT_L/dt (53) and those invariants, the new relays are inverted for the errors
        that reproduce them and the angle and speed estimates are moved accordingly.
        """
        s, old_g, old_j = self.state, self.gains, self.params.motor_inertia
        v1o, v2o, v3o, v4o, v5o = s.terms
        lag_old = self._lag(v1o)
        theta = s.x1 + relay_inverse(v1o, old_g.k1, old_g.delta1)   # the last measured angle
        self.params, self.gains = params, gains
        self.settle_time = 8.0 / gains.filter_bandwidth
        g, j = gains, params.motor_inertia
        v2 = np.clip(v2o * old_j / j, -0.999 * g.k2, 0.999 * g.k2)
        v1 = relay_inverse(v2, g.k2, g.delta2)
        v5 = np.clip(v5o, -0.999 * g.kappa3, 0.999 * g.kappa3)
        v4 = -relay_inverse(v5, g.kappa3, g.delta5) / j
        v3 = relay_inverse(v4, g.kappa2, g.delta4)
        live = self.primed
        s.x1 = np.where(live, theta - relay_inverse(v1, g.k1, g.delta1), s.x1)
        s.x2 = np.where(live, s.x2 + v1o - v1, s.x2)
        s.z1 = np.where(live, theta - relay_inverse(v3, g.kappa1, g.delta3), s.z1)
        s.z2 = np.where(live, s.z2 + v3o - v3, s.z2)
        s.z3 = np.where(live, s.z3 + j * v4 - old_j * v4o, s.z3)
        s.terms = np.where(live, np.stack([v1, v2, v3, v4, v5]), s.terms)
        # keep the lag-compensated output (rule 5 of gains) continuous as well
        shift = (lag_old - self._lag(v1)) * g.lag_compensation * s.load_torque_dot
        s.load_torque = np.where(live, s.load_torque + shift, s.load_torque)

    def _lag(self, v1: np.ndarray) -> np.ndarray:
        """DC group delay of the filtered load torque at the operating point v1 (gains rule 5)."""
        g = self.gains
        slope2 = g.k2 * g.delta2 / (np.abs(v1) + g.delta2) ** 2
        return 1.0 / slope2 + 1.0 / g.load_filter_bandwidth

    def step(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
             active: np.ndarray | None = None) -> Estimate:
        """Advance the ``active`` axles (all by default) by dt [s] with the measured motor angle
        theta [rad] and motor torque T_m [N m]; inactive axles keep their state."""
        s, g = self.state, self.gains
        act = np.ones(self.n, bool) if active is None else np.asarray(active, bool)
        dt = np.broadcast_to(np.asarray(dt, float), (self.n,))
        j = self.params.motor_inertia
        inv_j = 1.0 / j
        theta = np.where(act, theta, s.z1)       # inactive axles: finite placeholders, h = 0
        torque = np.where(act, torque, s.z3)
        new, run, h = self._start(theta, torque, dt, act)

        # Predict from the previous sample to this one (dt = the interval between them) with the
        # previous torque and switching terms: observers (14) and (30)-(31), forward Euler.
        v1p, v2p, v3p, v4p, v5p = s.terms
        tq = s.torque_prev
        s.x1 = s.x1 + h * (s.x2 + v1p)                           # (14)
        s.x2 = s.x2 + h * (tq * inv_j + v2p)                     # (14)
        s.z1 = s.z1 + h * (s.z2 + v3p)                           # (30)
        s.z2 = s.z2 + h * ((tq - s.z3) * inv_j + v4p)            # (30)
        s.z3 = s.z3 + h * v5p                                    # (31)

        # Correct with this sample's angle.
        # Load-torque observer: e1 (17), v1 (16), e2 by (24), v2 (16), T_L by (29).
        e1 = theta - s.x1
        v1 = relay(e1, g.k1, g.delta1)
        v2 = relay(v1, g.k2, g.delta2)
        load_raw = -j * v2
        # Derivative observer: E1 (33), v3 (32), E2 by (43), v4, E3 by (48), v5, dT_L/dt (53).
        big_e1 = theta - s.z1
        v3 = relay(big_e1, g.kappa1, g.delta3)
        v4 = relay(v3, g.kappa2, g.delta4)
        big_e3 = -j * v4
        v5 = relay(big_e3, g.kappa3, g.delta5)
        keep = run | new
        s.terms = np.where(keep, np.stack([v1, v2, v3, v4, v5]), s.terms)
        s.torque_prev = np.where(act, torque, s.torque_prev)

        # Equivalent control through a first-order filter (exact discretisation per dt).
        a = 1.0 - np.exp(-g.filter_bandwidth * h)
        a_load = 1.0 - np.exp(-g.load_filter_bandwidth * h)
        s.load_torque = s.load_torque + a_load * (load_raw - s.load_torque)
        s.load_torque_dot = s.load_torque_dot + a * (v5 - s.load_torque_dot)
        # Rule 5 of gains: add the DC group delay (1/l2' + 1/W) times dT_L/dt, with l2' the slope
        # of relay (16) at the operating point.
        load = s.load_torque + g.lag_compensation * self._lag(v1) * s.load_torque_dot
        return self._estimate(torque, h, load, s.load_torque, s.load_torque_dot,
                              s.z2 + np.where(run, v3, 0.0), theta - s.z1)
