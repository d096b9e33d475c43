"""Example maximum-adhesion / re-adhesion traction law on the sensor's output (pure numpy).

Per axle the command is T_cmd = min(T_demand, T_limit), rate-limited:

* while the peak flag is down and no limit is active, the command follows the driver's demand
  (rising at most ``rise_rate``);
* when the flag rises, the limit is set to (1 - ``cut_fraction``) of the command at that moment
  and the command drops to it at ``cut_rate``; while the flag stays up the limit keeps falling at
  ``descent_rate`` (the wheel has not re-adhered yet);
* once the flag clears, the limit creeps up at ``seek_rate`` to seek the peak again (the peak
  moves with the rail); when it reaches the demand the limit is dropped;
* an estimate that is not ``valid`` freezes the command (no decisions on an unconverged
  observer).

All torques at the motor shaft [N m]; rates [N m/s].
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from adhesion_sensor.core.checks import checked_number


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the re-adhesion law."""

    cut_fraction: float = 0.15     # [-] share of the torque removed when the flag rises
    cut_rate: float = 40_000.0     # [N m/s] how fast the command may fall
    descent_rate: float = 4_000.0  # [N m/s] further fall of the limit while the flag stays up
    seek_rate: float = 400.0       # [N m/s] rise of the limit after re-adhesion
    rise_rate: float = 20_000.0    # [N m/s] how fast the command may follow the demand up

    def __post_init__(self) -> None:
        for f in fields(self):
            checked_number(f.name, getattr(self, f.name), non_negative=True)
        if self.cut_fraction >= 1.0:
            raise ValueError(f"cut_fraction must be < 1, got {self.cut_fraction}")
        if self.cut_rate == 0 or self.rise_rate == 0:
            raise ValueError("cut_rate and rise_rate must be > 0")


class ReadhesionController:
    """The law above for ``n_axles`` axles."""

    def __init__(self, config: ControllerConfig, n_axles: int):
        self.config = config
        self.command = np.zeros(n_axles)
        self.limit = np.full(n_axles, np.inf)
        self.was_flagged = np.zeros(n_axles, bool)

    def update(self, demand: np.ndarray, peak: np.ndarray, valid: np.ndarray,
               dt: float) -> np.ndarray:
        """New torque command for the driver's ``demand`` and the sensor's flags."""
        c = self.config
        demand = np.asarray(demand, float)
        peak = np.asarray(peak, bool) & np.asarray(valid, bool)
        rising = peak & ~self.was_flagged
        self.limit = np.where(rising, (1.0 - c.cut_fraction) * self.command, self.limit)
        held = peak & ~rising
        self.limit = np.where(held, self.limit - c.descent_rate * dt, self.limit)
        seeking = ~peak & np.isfinite(self.limit)
        self.limit = np.where(seeking, self.limit + c.seek_rate * dt, self.limit)
        self.limit = np.where(seeking & (self.limit >= demand), np.inf, self.limit)
        target = np.minimum(demand, self.limit)
        step = np.clip(target - self.command, -c.cut_rate * dt, c.rise_rate * dt)
        self.command = np.where(np.asarray(valid, bool), self.command + step,
                                np.minimum(self.command, demand))
        self.was_flagged = peak
        return self.command.copy()


@dataclass
class ClosedLoopFigures:
    """Adhesion utilisation and slip figures of one axle run (from the simulator truth)."""

    mean_utilisation: float      # mean mu / mu_max of the current rail
    overload_utilisation: float  # the same while the demand exceeds the available adhesion
    overload_time: float         # [s] time the demand exceeds the available adhesion
    peak_creep_speed: float      # [m/s]
    time_past_peak: float        # [s] with the true slope d(mu)/dv_s < 0
    mean_tractive_mu: float      # mean mu

    def as_dict(self) -> dict:
        return dict(vars(self))


def closed_loop_figures(time: np.ndarray, mu: np.ndarray, mu_max: np.ndarray,
                        creep_speed: np.ndarray, slope: np.ndarray, demand_mu: np.ndarray,
                        skip: float = 0.5) -> ClosedLoopFigures:
    """Figures from 1-D truth arrays of one axle, ignoring the first ``skip`` seconds;
    ``demand_mu`` is the driver's demand in mu units, R_g T_demand / (W g r)."""
    t = np.asarray(time, float)
    sel = t >= t[0] + skip
    dt = np.diff(t, prepend=t[0])
    use = np.asarray(mu) / np.asarray(mu_max)
    over = sel & (np.asarray(demand_mu) >= np.asarray(mu_max))
    return ClosedLoopFigures(
        mean_utilisation=float(np.mean(use[sel])),
        overload_utilisation=float(np.mean(use[over])) if over.any() else float("nan"),
        overload_time=float(np.sum(dt[over])),
        peak_creep_speed=float(np.max(np.abs(np.asarray(creep_speed)[sel]))),
        time_past_peak=float(np.sum(dt[sel][np.asarray(slope)[sel] < 0])),
        mean_tractive_mu=float(np.mean(np.asarray(mu)[sel])))
