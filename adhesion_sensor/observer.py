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
    wheel_accel: np.ndarray      # filtered motor acceleration (T_m - T_L)/J_m [rad/s^2]
    accel_matched: np.ndarray    # the same, delayed to match d(mu)/dt's lag [rad/s^2]
    torque_slow: np.ndarray      # T_m through a first-order lag of 3/w [N m]
    torque_prev: np.ndarray      # T_m of the previous sample [N m]
    terms: np.ndarray            # (5, n) switching terms v1..v5 of the previous sample
    started: np.ndarray     # bool: initialised from a first sample
    primed: np.ndarray      # bool: speed initialised from a second sample
    age: np.ndarray         # time since (re)initialisation [s]

    @classmethod
    def empty(cls, n: int) -> ObserverState:
        shapes = {"terms": (5, n)}
        flags = ("started", "primed")
        return cls(**{f.name: np.zeros(n, bool) if f.name in flags else
                      np.zeros(shapes.get(f.name, n)) for f in fields(cls)})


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


class CascadedSMO:
    """Load-torque observer (14)-(16), (24), (29) cascaded with the derivative observer
    (30)-(32), (43), (48), (53); mu and d(mu)/dt by (9)-(10).

    The first sample of an axle sets the angle estimates, the second its speed (finite
    difference) and the load torque to T_m (no acceleration): from then on the observer runs.
    """

    def __init__(self, params: AxleParameters, gains: SmoGains, n_axles: int,
                 settle_time: float | None = None):
        self.params = params
        self.gains = gains
        self.n = n_axles
        self.state = ObserverState.empty(n_axles)
        self.settle_time = settle_time if settle_time is not None else 8.0 / gains.filter_bandwidth
        self._inv_j = 1.0 / params.motor_inertia
        self._mu_per_tl = params.mu_per_load_torque

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the state of the masked axles (all by default); they restart at their next
        sample."""
        mask = np.ones(self.n, bool) if mask is None else np.asarray(mask, bool)
        self.state.started[mask] = False
        self.state.primed[mask] = False
        self.state.age[mask] = 0.0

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
        self._inv_j = 1.0 / params.motor_inertia
        self._mu_per_tl = params.mu_per_load_torque
        self.settle_time = 8.0 / gains.filter_bandwidth
        g, j = gains, params.motor_inertia
        v2 = np.clip(v2o * old_j / j, -0.999 * g.k2, 0.999 * g.k2)
        v1 = relay_inverse(v2, g.k2, g.delta2)
        v5 = np.clip(v5o, -0.999 * g.kappa3, 0.999 * g.kappa3)
        v4 = -relay_inverse(v5, g.kappa3, g.delta5) / j
        v3 = relay_inverse(v4, g.kappa2, g.delta4)
        live = s.primed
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
        j, inv_j = self.params.motor_inertia, self._inv_j
        theta = np.where(act, theta, s.z1)       # inactive axles: finite placeholders, h = 0
        torque = np.where(act, torque, s.z3)

        fresh = act & ~s.started
        if fresh.any():
            s.x1[fresh] = s.z1[fresh] = theta[fresh]
            s.x2[fresh] = s.z2[fresh] = 0.0
            s.z3[fresh] = s.load_torque[fresh] = s.torque_slow[fresh] = torque[fresh]
            s.load_torque_dot[fresh] = s.wheel_accel[fresh] = s.accel_matched[fresh] = 0.0
            s.age[fresh] = 0.0
            s.started[fresh] = True
        second = act & s.started & ~s.primed & ~fresh
        if second.any():
            speed = (theta[second] - s.x1[second]) / dt[second]
            s.x1[second] = s.z1[second] = theta[second]
            s.x2[second] = s.z2[second] = speed
            s.primed[second] = True
        new = fresh | second
        s.terms[:, new] = 0.0
        s.torque_prev = np.where(new, torque, s.torque_prev)
        run = act & s.primed & ~second

        # Predict from the previous sample to this one (dt = the interval between them) with the
        # previous torque and switching terms: observers (14) and (30)-(31), forward Euler.
        h = np.where(run, dt, 0.0)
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
        s.wheel_accel = s.wheel_accel + a * ((torque - s.load_torque) * inv_j - s.wheel_accel)
        # d(mu)/dt lags about 3/w (derivative observer 2/w, filter 1/w); the acceleration
        # 1/w, so one more first-order lag of 2/w aligns the two for the peak flag.
        b = 1.0 - np.exp(-0.5 * g.filter_bandwidth * h)
        s.accel_matched = s.accel_matched + b * (s.wheel_accel - s.accel_matched)
        c = 1.0 - np.exp(-g.filter_bandwidth / 3.0 * h)
        s.torque_slow = s.torque_slow + c * (torque - s.torque_slow)
        s.age = s.age + h

        # Rule 5 of gains: add the DC group delay (1/l2' + 1/W) times dT_L/dt, with l2' the slope
        # of relay (16) at the operating point.
        load = s.load_torque + g.lag_compensation * self._lag(v1) * s.load_torque_dot
        return Estimate(
            mu=self._mu_per_tl * load, mu_dot=self._mu_per_tl * s.load_torque_dot,
            load_torque=load, load_torque_dot=s.load_torque_dot.copy(),
            motor_speed=s.z2 + np.where(run, v3, 0.0), motor_accel=s.accel_matched.copy(),
            torque_rate=np.abs(torque - s.torque_slow) * self._mu_per_tl
            * g.filter_bandwidth / 3.0,
            residual=theta - s.z1, converged=s.primed & (s.age >= self.settle_time))

