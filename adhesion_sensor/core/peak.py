"""Peak-adhesion flag: the sign of the adhesion slope d|mu|/d|v_s|, paper eqs. (7)-(8).

By (7), d(mu)/dv_s = (d(mu)/dt) / (dv_s/dt). The flag (``kernels.peak_axle``, docs/flag.md) reads
it in the direction of the adhesion (traction and braking
alike) from the estimated d(mu)/dt and a creep acceleration: the wheel's acceleration
(T_m - T_L)/J_m r/R_g, delayed like d(mu)/dt, minus a reference of the train's acceleration
that starts from the wheel's own, rises and falls only as fast as g d|mu| allows and stays within
(|mu| + margin) g (eq. (6); |mu| of the axle that has the largest: the train is driven by all
its axles, sum W <= M). Evidence thresholds are the fixed minima or ``noise_factor``
times the noise measured on each signal. ``dwell`` spans at least
``kernels.DWELL_SAMPLES`` samples (below about 300 Hz).

* raised after ``dwell`` of slip onset (|mu| falling while the creep grows), or after
  ``stall_time`` of a stalled creep (growing while the slope bound over the last
  ``stall_time`` or so of growth stays below 0.05 s/m);
* held while |mu| recovers as the creep falls (coming back over the peak);
* cleared after ``dwell`` of re-adhesion evidence also while the torque still moves (the
  creep falling back below its value at the rise, the torque below
  ``kernels.READHESION_SHARE`` of its value then, and |mu| falling unless the torque moves;
  issue #31), or of a clearly positive slope (or of an eased torque: below
  ``kernels.EASED_SHARE`` of its value at the rise, settled, with |mu| below that share of its
  value then, the creep back below its value then and the wheel moving as a train can), or
  after ``steady_clear_time`` of steady
  running at an acceleration a train can have, but neither while the creep has grown by more
  than ``kernels.EXCURSION_LIMIT`` since the rise (a deep slide sliding steadily in the tail of
  the curve looks steady; it is past the peak until the wheel comes back);
* no evidence during ``settle_time`` after the estimate turns valid, while the torque moves
  faster than ``torque_rate_blanking`` (clearing) or while the observers' transient after a
  torque step lasts (the torque surge; a creep growing beyond ``kernels.flag.FAKE_MARGIN``
  times what the surge can fake still counts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.arrays import as_axles
from adhesion_sensor.core.checks import checked_number


@dataclass(frozen=True)
class PeakFlagConfig:
    """Thresholds and times of the peak flag."""

    mu_rate_threshold: float = 0.005       # [1/s]
    creep_accel_threshold: float = 0.3     # [m/s^2]
    dwell: float = 0.01                    # [s]
    steady_clear_time: float = 0.2         # [s]
    reference_time_constant: float = 0.05  # [s] lag of the train-acceleration reference
    torque_rate_blanking: float = 0.2      # [1/s] torque rate R_g dT_m/dt / (W g r)
    relative_threshold: float = 0.0        # [-] share of the recent |d(mu)/dt| peak (0: off)
    envelope_time_constant: float = 0.3    # [s] decay of that peak
    train_accel_margin: float = 0.03       # [-] share of g beyond |mu| g the train may reach
    direction_threshold: float = 0.02      # [-] |mu| above which its sign sets the direction
    settle_time: float = 0.3               # [s] after valid before evidence counts
    noise_factor: float = 3.0              # [-] evidence beyond this many noise levels (0: off)
    stall_time: float = 0.05               # [s] creep growing while |mu| does not: raise

    def __post_init__(self) -> None:
        for name in ("mu_rate_threshold", "creep_accel_threshold", "dwell", "steady_clear_time",
                     "reference_time_constant", "torque_rate_blanking", "relative_threshold",
                     "envelope_time_constant", "train_accel_margin", "direction_threshold",
                     "settle_time", "noise_factor", "stall_time"):
            checked_number(name, getattr(self, name), non_negative=True, positive=name in (
                "reference_time_constant", "steady_clear_time", "envelope_time_constant",
                "stall_time"))


class PeakFlag:
    """Per-axle peak-adhesion flag with hysteresis (evidence thresholds) and a minimum dwell
    (``kernels.peak_axle``); ``state`` rows are ``kernels.FLAG_ROWS``."""

    def __init__(self, config: PeakFlagConfig, n_axles: int,
                 speed_per_motor_speed: float | np.ndarray, gravity: float = 9.81,
                 surge_accel_gain: float | np.ndarray = 0.0,
                 load_share: float | np.ndarray = 1.0):
        self.state = np.zeros((len(kn.FLAG_ROWS), n_axles))
        self.configure(config, speed_per_motor_speed, gravity, surge_accel_gain, load_share)

    def configure(self, config: PeakFlagConfig, speed_per_motor_speed: float | np.ndarray,
                  gravity: float = 9.81, surge_accel_gain: float | np.ndarray = 0.0,
                  load_share: float | np.ndarray = 1.0) -> None:
        """New thresholds, r / R_g [m/rad], g [m/s^2], the creep acceleration a torque surge
        of 1 /s can fake [m/s^2 per 1/s] (``surge_accel_gain``) and the axle load's share of
        the train's mass per axle (``load_share``, 1: a light engine), keeping the state;
        each one value or one per axle."""
        self.config = config
        values = {**vars(config), "speed_per_motor_speed": speed_per_motor_speed,
                  "gravity": gravity, "surge_accel_gain": surge_accel_gain,
                  "load_share": load_share}
        n = self.state.shape[1]
        self.config_vector = np.array([np.broadcast_to(np.asarray(values[name], float), n)
                                       for name in kn.FLAG_CONFIG])
        #: what the kernels take of this flag (``kernels.Flag``; rebuilt with the
        #: configuration, FLAG_CONFIG x axles: r / R_g and the surge gain per axle)
        self.arrays = kn.plain(kn.Flag(self.state, self.config_vector, True))

    @property
    def flag(self) -> np.ndarray:
        return self.state[kn.FLAG] == 1.0

    def reset(self, mask: np.ndarray) -> None:
        """Forget the masked axles' history (flag down)."""
        for i in np.flatnonzero(mask):
            kn.reset_flag(self.state, i)

    def update(self, mu: np.ndarray, mu_dot: np.ndarray, motor_accel: np.ndarray,
               torque_rate: np.ndarray, torque_surge: np.ndarray, torque: np.ndarray,
               dt: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Advance the active axles by dt [s] with the estimated mu [-], d(mu)/dt [1/s], motor
        acceleration [rad/s^2], torque rate and surge in mu units [1/s] and the motor torque
        [N m]; returns the flags."""
        n = self.state.shape[1]
        flags = np.zeros(n, bool)
        kn.peak_axles(self.state, self.config_vector, *(as_axles(x, n) for x in (
            mu, mu_dot, motor_accel, torque_rate, torque_surge, torque, dt)),
                      as_axles(active, n, bool), flags)
        return flags
