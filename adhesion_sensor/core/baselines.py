"""Baseline estimators on the same interface as the cascaded SMO, for comparison.

All take (theta [rad], T_m [N m], dt [s]) per axle and give the SMO's outputs; they use the same
physical parameters, bandwidths and start-up as the SMO (``ObserverBase``), so the benchmark
compares methods, not tuning effort. Each runs in the one compiled loop of every estimator
(``kernels.estimator_run``; its step in ``kernels.baselines``):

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

import math

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.observer import ObserverBase

ENCODER_BITS = 16            # assumed encoder resolution of the Kalman filter's noise model
STO_GAINS = (2.0, 2.12, 1.1)  # Levant's non-recursive 2nd-order differentiator gains
KALMAN_BANDWIDTH_FACTOR = 1.0  # Kalman filter bandwidth / omega_o


class DisturbanceObserver(ObserverBase):
    """Reduced-order disturbance observer, paper eq. (13) (dT_L/dt assumed zero;
    ``kernels.dob_axle``)."""

    ROWS = kn.DOB_ROWS
    KIND = kn.DOB


class KalmanObserver(ObserverBase):
    """Kalman filter on x = (theta, omega, T_L, dT_L/dt), measurement theta
    (``kernels.kalman_axle``): the variance of a 16-bit encoder's quantisation, jerk noise for
    a bandwidth of about 2 KALMAN_BANDWIDTH_FACTOR omega_o."""

    ROWS = kn.KALMAN_ROWS
    KIND = kn.KALMAN

    def own_gains(self) -> dict[str, float]:
        return {"encoder_variance": (2.0 * math.pi / 2 ** ENCODER_BITS) ** 2 / 12.0,
                "kalman_bandwidth": KALMAN_BANDWIDTH_FACTOR * self.gains.filter_bandwidth}


class SuperTwistingObserver(ObserverBase):
    """Third-order super-twisting (Levant differentiator) observer of the motor equation (3),
    explicit Euler (``kernels.sto_axle``)."""

    ROWS = kn.STO_ROWS
    KIND = kn.STO

    @property
    def lipschitz(self) -> float:
        """L = |dT_L/dt|max / J_m [rad/s^3], |dT_L/dt|max taken as kappa3 / 3."""
        return self.gains.kappa3 / self.params.motor_inertia / 3.0

    def own_gains(self) -> dict[str, float]:
        """Levant's (l0 L^(1/3), l1 L^(2/3), l2 L)."""
        l0, l1, l2 = STO_GAINS
        big_l = self.lipschitz
        return {"sto_gain0": l0 * big_l ** (1 / 3), "sto_gain1": l1 * big_l ** (2 / 3),
                "sto_gain2": l2 * big_l}


class ImplicitSuperTwistingObserver(SuperTwistingObserver):
    """The same differentiator observer as ``sto`` with its relays discretised implicitly
    (backward Euler with the set-valued sign, solved in closed form per step: the 'implicit'
    scheme of Mojallizadeh, Brogliato & Acary 2021 for Levant's differentiator, in the spirit
    of Brogliato, Polyakov & Efimov 2020 for the super-twisting algorithm;
    ``kernels.sto_axle``, ``kernels.implicit_root``). Same gains, start-up and output filters
    as ``sto``."""

    KIND = kn.STO_IMPLICIT
