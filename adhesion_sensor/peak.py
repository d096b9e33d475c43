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


@dataclass(frozen=True)
class PeakFlagConfig:
    """Thresholds and times of the peak flag."""

    mu_rate_threshold: float = 0.005       # [1/s]
    creep_accel_threshold: float = 0.3     # [m/s^2]
    dwell: float = 0.01                    # [s]
    steady_clear_time: float = 0.3         # [s]
    reference_time_constant: float = 1.0   # [s] 1/bandwidth of the acceleration reference
    torque_rate_blanking: float = 0.2      # [1/s] torque rate R_g dT_m/dt / (W g r)
    relative_threshold: float = 0.0        # [-] share of the recent |d(mu)/dt| peak (0: off)
    envelope_time_constant: float = 0.3    # [s] decay of that peak

    def __post_init__(self) -> None:
        for name in ("mu_rate_threshold", "creep_accel_threshold", "dwell", "steady_clear_time",
                     "reference_time_constant", "torque_rate_blanking", "relative_threshold",
                     "envelope_time_constant"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0 or (value == 0 and name in (
                    "reference_time_constant", "steady_clear_time", "envelope_time_constant")):
                raise ValueError(f"{name} must be a finite number >= 0 (> 0 for time "
                                 f"constants), got {value!r}")


class PeakFlag:
    """Per-axle peak-adhesion flag with hysteresis (evidence thresholds) and a minimum dwell."""

    def __init__(self, config: PeakFlagConfig, n_axles: int, speed_per_motor_speed: float):
        self.config = config
        self.k = speed_per_motor_speed    # r / R_g [m/rad]
        self.flag = np.zeros(n_axles, bool)
        self.reference = np.zeros(n_axles)
        self.reference_rate = np.zeros(n_axles)
        self.envelope = np.zeros((2, n_axles))   # recent peaks of +d(mu)/dt and -d(mu)/dt
        self.started = np.zeros(n_axles, bool)
        self.raise_time = np.zeros(n_axles)
        self.clear_time = np.zeros(n_axles)
        self.steady_time = np.zeros(n_axles)

    def reset(self, mask: np.ndarray) -> None:
        """Forget the masked axles' history (flag down)."""
        for arr in (self.flag, self.started):
            arr[mask] = False
        for arr in (self.raise_time, self.clear_time, self.steady_time):
            arr[mask] = 0.0
        self.envelope[:, mask] = 0.0

    def update(self, mu_dot: np.ndarray, motor_accel: np.ndarray, torque_rate: np.ndarray,
               dt: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Advance the active axles by dt [s] with the estimated d(mu)/dt [1/s], motor
        acceleration [rad/s^2] and torque rate in mu units [1/s]; returns the flags."""
        c = self.config
        accel = self.k * motor_accel
        fresh = active & ~self.started
        self.reference[fresh] = 0.0
        self.reference_rate[fresh] = 0.0
        self.started |= active
        creep_accel = accel - self.reference
        h = np.where(active, dt, 0.0)
        signed = np.stack([np.maximum(mu_dot, 0.0), np.maximum(-mu_dot, 0.0)]) * active
        self.envelope = np.maximum(signed,
                                   self.envelope * np.exp(-h / c.envelope_time_constant))
        down_threshold, up_threshold = np.maximum(c.mu_rate_threshold,
                                                  c.relative_threshold * self.envelope)
        rising = creep_accel > c.creep_accel_threshold
        falling = creep_accel < -c.creep_accel_threshold
        mu_up = mu_dot > up_threshold
        mu_down = mu_dot < -down_threshold
        onset = mu_down & rising
        negative = onset | (mu_up & falling)
        positive = ((mu_up & rising) | (mu_down & falling)) & (
            torque_rate < c.torque_rate_blanking)
        steady = ~(rising | falling) & (np.abs(mu_dot) < c.mu_rate_threshold)
        self.raise_time = np.where(onset, self.raise_time + h, 0.0)
        self.clear_time = np.where(positive & ~negative, self.clear_time + h, 0.0)
        self.steady_time = np.where(steady, self.steady_time + h, 0.0)
        up = active & ~self.flag & (self.raise_time >= c.dwell) & (self.raise_time > 0)
        down = active & self.flag & (((self.clear_time >= c.dwell) & (self.clear_time > 0))
                                     | (self.steady_time >= c.steady_clear_time))
        self.flag = (self.flag | up) & ~down
        follow = active & ~self.flag
        w = 1.0 / c.reference_time_constant
        # Clipped error: a slip transient moves the reference by little, while a change of
        # the train's acceleration is followed. It starts at 0 (a train at rest or cruising).
        limit = 5.0 * c.creep_accel_threshold
        error = np.clip(accel - self.reference, -limit, limit)
        hf = np.where(follow, h, 0.0)
        self.reference = self.reference + hf * (self.reference_rate + 2.0 * w * error)
        self.reference_rate = self.reference_rate + hf * w * w * error
        return self.flag.copy()
