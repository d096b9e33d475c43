"""Peak-adhesion flag: the sign of the adhesion slope d(mu)/dv_s, paper eqs. (7)-(8).

By (7), d(mu)/dv_s = (d(mu)/dt) / (dv_s/dt): the slope is negative (at or past the peak) when
mu and the creep speed move in opposite directions. The creep acceleration is estimated as the
wheel's acceleration (r / R_g) d(omega)/dt minus a slow reference of it (the train's own
acceleration, which changes slowly: a critically damped second-order tracker with no lag on
ramps, its error clipped so slip transients barely move it, frozen while the flag is up).

* raised after ``dwell`` seconds of slip-onset evidence: mu falling while the creep speed
  rises (negative slope);
* held while mu rises as the creep speed falls (recovering from beyond the peak: still
  a negative slope);
* cleared after ``dwell`` of evidence of a positive slope (mu and creep speed moving together,
  e.g. re-adhesion while decelerating), or after ``steady_clear_time`` of a steady operating point
  (a steady point beyond the peak is unstable, so a steady wheel is in the stable region);
* clearing evidence is ignored while the motor torque moves fast (its rate, in mu units, above
  ``torque_rate_blanking``; e.g. a driver's or controller's torque cut): the d(mu)/dt estimate
  lags the torque by about 3/omega_o, so during such a transient the two signs are not
  comparable;
* evidence needs |d(mu)/dt| > ``mu_rate_threshold`` and, for a falling (rising) mu, more than
  ``relative_threshold`` x the recent peak of the rising (falling) rate, decaying with
  ``envelope_time_constant``, and |creep acceleration| >
  ``creep_accel_threshold``: steady running with d(mu)/dt ~ 0 gives no evidence, so the flag does
  not chatter, and the estimate's small overshoot after a fast torque ramp (the observer's
  Butterworth dynamics overshoot a step of the rate by about 8 %) is not taken for a slip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adhesion_sensor import kernels as kn
from adhesion_sensor.observer import as_axles


@dataclass(frozen=True)
class PeakFlagConfig:
    """Thresholds and times of the peak flag."""

    mu_rate_threshold: float = 0.005       # [1/s]
    creep_accel_threshold: float = 0.3     # [m/s^2]
    dwell: float = 0.01                    # [s]
    steady_clear_time: float = 0.3         # [s]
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
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0 or (value == 0 and name in (
                    "reference_time_constant", "steady_clear_time", "envelope_time_constant",
                    "stall_time")):
                raise ValueError(f"{name} must be a finite number >= 0 (> 0 for time "
                                 f"constants), got {value!r}")


class PeakFlag:
    """Per-axle peak-adhesion flag with hysteresis (evidence thresholds) and a minimum dwell
    (``kernels.peak_axle``); ``state`` rows are ``kernels.FLAG_ROWS``."""

    def __init__(self, config: PeakFlagConfig, n_axles: int, speed_per_motor_speed: float,
                 gravity: float = 9.81):
        self.state = np.zeros((len(kn.FLAG_ROWS), n_axles))
        self.configure(config, speed_per_motor_speed, gravity)

    def configure(self, config: PeakFlagConfig, speed_per_motor_speed: float,
                  gravity: float = 9.81) -> None:
        """New thresholds, r / R_g [m/rad] and g [m/s^2], keeping the state."""
        self.config = config
        values = {**vars(config), "speed_per_motor_speed": speed_per_motor_speed,
                  "gravity": gravity}
        self.config_vector = np.array([float(values[name]) for name in kn.FLAG_CONFIG])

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
