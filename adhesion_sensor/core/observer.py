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
from adhesion_sensor.core.arrays import as_block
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
    """What every estimator of this package shares: one compiled kernel
    (``kernels.estimator_run`` with this class's ``KIND``) over its state ``state`` (rows
    ``ROWS``), the shared start-up and flag signals ``base`` (rows ``kernels.BASE_ROWS``:
    the first sample sets the angle, the second the speed by finite difference and the load
    torque to T_m; the convergence age; the motor acceleration delayed like d(mu)/dt and the
    torque rate the peak flag reads), the gain vector ``gain_vector`` (``kernels.GAINS``) and
    the weight transfer ``load`` (``kernels.LOAD_ROWS``).
    """

    ROWS: tuple[str, ...] = ()
    KIND = kn.SMO

    def __init__(self, params: AxleParameters, gains: SmoGains, n_axles: int):
        self.n = n_axles
        self.base = np.zeros((len(kn.BASE_ROWS), n_axles))
        self.state = np.zeros((len(self.ROWS), n_axles))
        self._tune(params, gains)

    def _tune(self, params: AxleParameters, gains: SmoGains) -> None:
        """Take ``params`` and ``gains``; fill the gain vector (names an estimator does not
        read stay 0)."""
        self.params, self.gains = params, gains
        self.settle_time = 8.0 / gains.filter_bandwidth
        values = {**vars(gains), "motor_inertia": params.motor_inertia,
                  "settle_time": self.settle_time,
                  "mu_per_load_torque": params.mu_per_load_torque, **self.own_gains()}
        self.gain_vector = np.array([np.broadcast_to(np.asarray(values.get(name, 0.0), float),
                                                     self.n) for name in kn.GAINS])
        self.load = np.array([np.full(self.n, params.axle_load * params.gravity),
                              params.transfer_share(self.n)])
        #: what the kernels take of this estimator (``kernels.Observer``; rebuilt with the
        #: gain vector and the weight transfer)
        self.arrays = kn.plain(kn.Observer(self.KIND, self.state, self.base, self.gain_vector,
                                           self.load))

    def watch_arrays(self, watch: DivergenceWatch | None) -> tuple:
        """The divergence watch as the kernels take it (``kernels.Watch``; bound: this
        estimator's delta3; None: a watch that never fires)."""
        if watch is None:
            return tuple(kn.Watch(np.zeros(self.n), np.zeros(self.n), 0))
        return tuple(kn.Watch(watch.over, self.gain_vector[kn.G_DELTA3], watch.samples))

    def own_gains(self) -> dict[str, float]:
        """This estimator's entries of ``kernels.GAINS`` beyond the SMO gains' (by name)."""
        return {}

    def retune(self, params: AxleParameters, gains: SmoGains) -> None:
        """Switch parameters and gains between samples (the state as it is)."""
        self._tune(params, gains)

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
        kn.estimator_run(self.arrays, NO_FLAG if flag is None else flag.arrays,
                         self.watch_arrays(watch), tuple(kn.Samples(theta, torque, dt, active)),
                         out)
        return out

    def step(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
             active: np.ndarray | None = None) -> Estimate:
        """Advance the ``active`` axles (all by default) by dt [s] with the measured motor angle
        theta [rad] and motor torque T_m [N m]; inactive axles keep their state."""
        shape = (1, self.n)
        out = self.run(as_block(theta, shape), as_block(torque, shape), as_block(dt, shape),
                       None if active is None else as_block(active, shape, bool))
        return Estimate.from_rows(out[0])


class CascadedSMO(ObserverBase):
    """Load-torque observer (14)-(16), (24), (29) cascaded with the derivative observer
    (30)-(32), (43), (48), (53); mu and d(mu)/dt by (9)-(10) (``kernels.smo_axle``).

    The first sample of an axle sets the angle estimates, the second its speed (finite
    difference) and the load torque to T_m (no acceleration): from then on the observer runs.
    ``state`` rows are ``kernels.SMO_ROWS``.
    """

    ROWS = kn.SMO_ROWS
    KIND = kn.SMO

    def retune(self, params: AxleParameters, gains: SmoGains) -> None:
        """Switch parameters and gains between samples without a bump (bumpless transfer).

        The equilibria of (18)-(19) and (36)-(38) tie the switching terms to the plant:
        v2 = -T_L/J_m, v1 = e2 = omega - x2, v3 = E2 = omega - z2, T_L = z3 - J_m v4. Keeping
        T_L (29), dT_L/dt (53) and those invariants, the new relays are inverted for the errors
        that reproduce them and the angle and speed estimates are moved accordingly.
        """
        s, old_g, old_j = self.state, self.gains, self.params.motor_inertia
        theta = s[kn.X1] + relay_inverse(s[kn.V1], old_g.k1, old_g.delta1)  # the last angle
        old = s.copy()
        self._tune(params, gains)
        live = self.primed
        # the observers at their last angle, their shadow (gains rule 5) at its angle 0
        for o, angle in ((0, theta), (kn.SHADOW, 0.0)):
            for row, value in self._moved(old, o, angle, old_j).items():
                s[row + o] = np.where(live, value, s[row + o])

    def _moved(self, old: np.ndarray, o: int, theta, old_j: float) -> dict:
        """New values of the observer rows offset by o (the old state ``old``, angle theta)
        that keep T_L, dT_L/dt and the equilibria's invariants under the new gains."""
        g, j = self.gains, self.params.motor_inertia
        v1o, v2o, v3o, v4o, v5o = old[kn.V1 + o:kn.V5 + o + 1]
        v1, v2 = self._load_relays(v2o * old_j / j)
        v5 = np.clip(v5o, -0.999 * g.kappa3, 0.999 * g.kappa3)
        v4 = -relay_inverse(v5, g.kappa3, g.delta5) / j
        v3 = relay_inverse(v4, g.kappa2, g.delta4)
        return {kn.X1: theta - relay_inverse(v1, g.k1, g.delta1), kn.X2: old[kn.X2 + o] + v1o - v1,
                kn.Z1: theta - relay_inverse(v3, g.kappa1, g.delta3),
                kn.Z2: old[kn.Z2 + o] + v3o - v3, kn.Z3: old[kn.Z3 + o] + j * v4 - old_j * v4o,
                kn.V1: v1, kn.V2: v2, kn.V3: v3, kn.V4: v4, kn.V5: v5}

    def _load_relays(self, v2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(v1, v2) of the load-torque observer's relays (16) in equilibrium with v2 (clipped
        inside the relay's height)."""
        g = self.gains
        v2 = np.clip(v2, -0.999 * g.k2, 0.999 * g.k2)
        return relay_inverse(v2, g.k2, g.delta2), v2


class ImplicitCascadedSMO(CascadedSMO):
    """The same cascade, (14)-(16), (30)-(32), with every relay discretised implicitly
    (``kernels.smo_implicit_axle``, ``kernels.implicit_relay``: backward Euler with the
    set-valued sign, closed form per step; Acary & Brogliato 2010, Huber, Acary & Brogliato
    2016). Relay heights k1, k2, kappa1..3 as designed for ``CascadedSMO`` (conditions (21),
    (27), (40), (46), (51)); the boundary layers delta are not used. ``state`` rows are
    ``kernels.IMPLICIT_ROWS``."""

    ROWS = kn.IMPLICIT_ROWS
    KIND = kn.SMO_IMPLICIT

    def retune(self, params: AxleParameters, gains: SmoGains) -> None:
        """Switch parameters and gains between samples. Bumpless as it is: the state holds
        estimates only (the relays are solved afresh each step, without memory)."""
        self._tune(params, gains)


#: the kernels' flag argument when no flag is run
NO_FLAG = kn.plain(kn.Flag(np.zeros((len(kn.FLAG_ROWS), 0)),
                           np.ones((len(kn.FLAG_CONFIG), 0)), False))
