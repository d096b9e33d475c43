"""Cascaded sliding-mode observer of load torque, adhesion and their derivatives (paper §3).

Vectorised over axles: one ``step`` advances every axle by its own sample interval, ``run`` a
block of samples. The per-sample equations are in ``kernels`` (compiled by numba); this module
holds their state (2-D arrays, one row per variable, one column per axle) so the node, the
replay tool and offline sweeps share one implementation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.arrays import as_axles, as_block
from adhesion_sensor.core.gains import AxleParameters, SmoGains

if TYPE_CHECKING:   # annotations only
    from collections.abc import Callable

    from adhesion_sensor.core.peak import PeakFlag


def python(function: Callable) -> Callable:
    """The plain-Python form of a kernel (for numpy arrays), compiled or not."""
    return getattr(function, "py_func", function)


relay = python(kn.relay)
lag = python(kn.lag)


def relay_inverse(value: np.ndarray, height: float, layer: float) -> np.ndarray:
    """The error e whose relay output is ``value`` (clipped just inside the relay height)."""
    v = np.clip(value, -0.999 * height, 0.999 * height)
    return layer * v / (height - np.abs(v))


@dataclass
class DivergenceWatch:
    """Per axle, the samples in a row its residual theta - z1 has been beyond the relay boundary
    layer delta3; an axle reaching ``samples`` (0: off) is reset (``kernels.diverged``)."""

    over: np.ndarray
    samples: int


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
    torque_surge: np.ndarray     # signed torque transient (``kernels.flag_signals``) [1/s]
    residual: np.ndarray         # output error theta - z1 [rad]
    converged: np.ndarray        # bool: settled after start-up

    @classmethod
    def from_rows(cls, rows: np.ndarray) -> Estimate:
        """From one sample of kernel output, shape (len(kernels.OUT_ROWS), n)."""
        return cls(*rows[:kn.CONVERGED], converged=rows[kn.CONVERGED] == 1.0)


class ObserverBase:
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

    @property
    def primed(self) -> np.ndarray:
        """Axles past their second sample."""
        return self.base[kn.PRIMED] == 1.0

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the state of the masked axles (all by default); they restart at their next
        sample."""
        mask = np.ones(self.n, bool) if mask is None else np.asarray(mask, bool)
        for i in np.flatnonzero(mask):
            kn.reset_start(self.base, i)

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
        kn.start_axles(self.base, theta, torque, dt, act, phase, speed)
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
            peak = np.zeros(self.n, bool) if flag is None else flag.update(
                est.mu, est.mu_dot, est.motor_accel, est.torque_rate, est.torque_surge,
                torque[k], dt[k], active[k] & est.converged)
            for r, name in enumerate(kn.OUT_ROWS[:kn.CONVERGED]):
                out[k, r] = getattr(est, name)
            out[k, kn.CONVERGED] = est.converged
            out[k, kn.PEAK] = peak & est.converged
            kn.watch_axles(self.base, flag_state, over, out[k, kn.RESIDUAL], active[k], bound,
                           needed, out[k])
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
        kn.flag_signals_axles(self.base, torque, h, np.ascontiguousarray(load_filtered), act,
                              self.params.motor_inertia, self.gains.filter_bandwidth,
                              self.settle_time, k, accel, rate, surge, converged)
        return Estimate(mu=k * load, mu_dot=k * load_dot, load_torque=load,
                        load_torque_dot=np.array(load_dot, float), motor_speed=speed,
                        motor_accel=accel, torque_rate=rate, torque_surge=surge,
                        residual=residual,
                        converged=converged)


class CascadedSMO(ObserverBase):
    """Load-torque observer (14)-(16), (24), (29) cascaded with the derivative observer
    (30)-(32), (43), (48), (53); mu and d(mu)/dt by (9)-(10) (``kernels.smo_axle``).

    The first sample of an axle sets the angle estimates, the second its speed (finite
    difference) and the load torque to T_m (no acceleration): from then on the observer runs.
    ``state`` rows are ``kernels.SMO_ROWS``.
    """

    ROWS = kn.SMO_ROWS
    IMPLICIT = False    # relays of kernels.smo_axle; True: kernels.smo_implicit_axle

    def __init__(self, params: AxleParameters, gains: SmoGains, n_axles: int):
        super().__init__(params, gains, n_axles)
        self.state = np.zeros((len(self.ROWS), n_axles))
        self._set_gain_vector()

    def _set_gain_vector(self) -> None:
        g = self.gains
        values = {**vars(g), "motor_inertia": self.params.motor_inertia,
                  "settle_time": self.settle_time,
                  "mu_per_load_torque": self.mu_per_load_torque}
        self.gain_vector = np.array([float(values[name]) for name in kn.SMO_GAINS])

    def retune(self, params: AxleParameters, gains: SmoGains) -> None:
        """Switch parameters and gains between samples without a bump (bumpless transfer).

        The equilibria of (18)-(19) and (36)-(38) tie the switching terms to the plant:
        v2 = -T_L/J_m, v1 = e2 = omega - x2, v3 = E2 = omega - z2, T_L = z3 - J_m v4. Keeping
        T_L (29), dT_L/dt (53) and those invariants, the new relays are inverted for the errors
        that reproduce them and the angle and speed estimates are moved accordingly.
        """
        s, old_g, old_j = self.state, self.gains, self.params.motor_inertia
        v1o, v2o, v3o, v4o, v5o = s[kn.V1:kn.V5 + 1].copy()
        lag_old = lag(v1o, old_g.k2, old_g.delta2, old_g.load_filter_bandwidth)
        theta = s[kn.X1] + relay_inverse(v1o, old_g.k1, old_g.delta1)  # the last measured angle
        self.params, self.gains = params, gains
        self.settle_time = 8.0 / gains.filter_bandwidth
        self._set_gain_vector()
        g, j = gains, params.motor_inertia
        v2 = np.clip(v2o * old_j / j, -0.999 * g.k2, 0.999 * g.k2)
        v1 = relay_inverse(v2, g.k2, g.delta2)
        v5 = np.clip(v5o, -0.999 * g.kappa3, 0.999 * g.kappa3)
        v4 = -relay_inverse(v5, g.kappa3, g.delta5) / j
        v3 = relay_inverse(v4, g.kappa2, g.delta4)
        live = self.primed
        new = {kn.X1: theta - relay_inverse(v1, g.k1, g.delta1), kn.X2: s[kn.X2] + v1o - v1,
               kn.Z1: theta - relay_inverse(v3, g.kappa1, g.delta3), kn.Z2: s[kn.Z2] + v3o - v3,
               kn.Z3: s[kn.Z3] + j * v4 - old_j * v4o,
               kn.V1: v1, kn.V2: v2, kn.V3: v3, kn.V4: v4, kn.V5: v5,
               # keep the lag-compensated output (rule 5 of gains) continuous as well
               kn.LOAD: s[kn.LOAD] + (lag_old - lag(v1, g.k2, g.delta2, g.load_filter_bandwidth))
               * g.lag_compensation * s[kn.LOAD_DOT]}
        for row, value in new.items():
            s[row] = np.where(live, value, s[row])

    def run(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
            active: np.ndarray | None = None, flag: PeakFlag | None = None,
            watch: DivergenceWatch | None = None) -> np.ndarray:
        """Advance the axles over a block of samples, arrays of shape (m, n_axles): measured
        motor angle theta [rad], motor torque T_m [N m], interval from the previous sample
        dt [s], active (inactive axles keep their state). With a ``PeakFlag``, it is advanced on
        the converged axles too; with a ``DivergenceWatch``, diverged axles are reset. Returns
        the outputs, shape (m, len(kernels.OUT_ROWS), n)."""
        shape = (len(theta), self.n)
        theta, torque, dt = (as_block(x, shape) for x in (theta, torque, dt))
        active = np.ones(shape, bool) if active is None else as_block(active, shape, bool)
        out = np.empty((shape[0], len(kn.OUT_ROWS), self.n))
        f, c = (_NO_FLAG, _NO_FLAG_CONFIG) if flag is None else (flag.state, flag.config_vector)
        over, bound, needed = (np.zeros(self.n), 0.0, 0) if watch is None else \
            (watch.over, self.gains.delta3, watch.samples)
        kn.smo_run(self.state, self.base, self.gain_vector, f, c, over, bound, needed, theta,
                   torque, dt, active, flag is not None, self.IMPLICIT, out)
        return out

    def step(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
             active: np.ndarray | None = None) -> Estimate:
        """Advance the ``active`` axles (all by default) by dt [s] with the measured motor angle
        theta [rad] and motor torque T_m [N m]; inactive axles keep their state."""
        shape = (1, self.n)
        out = self.run(as_block(theta, shape), as_block(torque, shape), as_block(dt, shape),
                       None if active is None else as_block(active, shape, bool))
        return Estimate.from_rows(out[0])


class ImplicitCascadedSMO(CascadedSMO):
    """The same cascade, (14)-(16), (30)-(32), with every relay discretised implicitly
    (``kernels.smo_implicit_axle``, ``kernels.implicit_relay``: backward Euler with the
    set-valued sign, closed form per step; Acary & Brogliato 2010, Huber, Acary & Brogliato
    2016). Relay heights k1, k2, kappa1..3 as designed for ``CascadedSMO`` (conditions (21),
    (27), (40), (46), (51)); the boundary layers delta are not used. ``state`` rows are
    ``kernels.IMPLICIT_ROWS``."""

    ROWS = kn.IMPLICIT_ROWS
    IMPLICIT = True

    def retune(self, params: AxleParameters, gains: SmoGains) -> None:
        """Switch parameters and gains between samples. Bumpless as it is: the state holds
        estimates only (the relays are solved afresh each step, without memory)."""
        self.params, self.gains = params, gains
        self.settle_time = 8.0 / gains.filter_bandwidth
        self._set_gain_vector()


_NO_FLAG = np.zeros((len(kn.FLAG_ROWS), 0))
_NO_FLAG_CONFIG = np.ones(len(kn.FLAG_CONFIG))
