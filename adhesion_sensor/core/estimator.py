"""The adhesion sensor's numeric core: cascaded SMO plus peak flag over a set of axles.

``AdhesionEstimator`` is what the observer node and the replay tool both run; it owns no ROS
types. ``EstimatorConfig.from_parameters`` turns a flat parameter mapping (the node's ROS
parameters, or a ROS 2 parameter YAML file) into a validated configuration.
"""

from __future__ import annotations

import copy
import importlib
from dataclasses import dataclass, field, fields, replace

import numpy as np

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.arrays import as_block
from adhesion_sensor.core.checks import checked_number
from adhesion_sensor.core.gains import (
    AxleParameters,
    SmoGains,
    check_gains,
    design_gains,
    matched_bandwidth,
)
from adhesion_sensor.core.kernels import CONVERGED, DIVERGED, PEAK
from adhesion_sensor.core.observer import DivergenceWatch, Estimate
from adhesion_sensor.core.peak import PeakFlag, PeakFlagConfig

GAIN_NAMES = tuple(f.name for f in fields(SmoGains))
FLAG_NAMES = tuple(f.name for f in fields(PeakFlagConfig))


@dataclass(frozen=True)
class EstimatorConfig:
    """Validated configuration of the estimator (physical parameters, bounds, gains, flag)."""

    axle: AxleParameters
    max_load_torque: float | np.ndarray        # [N m], per axle if derived per axle
    max_load_torque_rate: float | np.ndarray   # [N m/s]
    bandwidth: float = 0.0                  # [rad/s] observer bandwidth; 0 = default rule
    gain_overrides: dict = field(default_factory=dict)
    flag: PeakFlagConfig = field(default_factory=PeakFlagConfig)
    estimator: str = "smo"                  # a name of ESTIMATORS
    train_mass_per_axle: float = 0.0        # [kg] M / n_axles; 0 = unknown (light engine)

    def __post_init__(self) -> None:
        mass = checked_number("train_mass_per_axle", self.train_mass_per_axle,
                              non_negative=True, note=" (0 = unknown)")
        heaviest = float(np.max(self.axle.axle_load))
        if 0.0 < mass < heaviest:
            raise ValueError(f"train_mass_per_axle={mass} is below axle_load="
                             f"{heaviest}: the train's mass per driven axle "
                             "includes the locomotive's own (0: unknown)")

    @property
    def load_share(self) -> float | np.ndarray:
        """W / (M / n_axles) [-] (per axle with per-axle loads): the train acceleration per
        unit of every axle's |mu| g, by (6); 1 when the train mass is unknown (a light
        engine)."""
        mass = self.train_mass_per_axle
        return self.axle.axle_load / mass if mass > 0.0 else 1.0

    @classmethod
    def from_parameters(cls, values: dict) -> EstimatorConfig:
        """Build from flat parameters: motor_inertia, gear_ratio, wheel_radius, axle_load,
        gravity, load_transfer, max_load_torque, max_load_torque_rate, observer_bandwidth,
        gains.<name>, peak.<name>. Unknown names raise ValueError naming them."""
        known = {"motor_inertia", "gear_ratio", "wheel_radius", "axle_load", "gravity",
                 "load_transfer", "train_mass_per_axle", "max_load_torque", "max_load_torque_rate",
                 "observer_bandwidth", "estimator"}
        known |= {f"gains.{n}" for n in GAIN_NAMES} | {f"peak.{n}" for n in FLAG_NAMES}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown estimator parameter {unknown[0]!r}")
        missing = [n for n in ("motor_inertia", "gear_ratio", "wheel_radius", "axle_load")
                   if n not in values]
        if missing:
            raise ValueError(f"missing physical parameter(s): {', '.join(missing)}")
        axle = AxleParameters(values["motor_inertia"], values["gear_ratio"],
                              values["wheel_radius"], values["axle_load"],
                              values.get("gravity", 9.81),
                              tuple(values.get("load_transfer", ())))

        def optional(name: str) -> float:
            return checked_number(name, values.get(name, 0.0), non_negative=True,
                                  note=" (0 = default)")

        gains = {n[6:]: optional(n) for n in values if n.startswith("gains.")}
        gains = {k: v for k, v in gains.items() if v > 0}
        flag = PeakFlagConfig(**{n[5:]: float(values[n]) for n in values
                                 if n.startswith("peak.")})
        return cls(axle=axle,
                   max_load_torque=optional("max_load_torque") or
                   axle.default_max_load_torque(),
                   max_load_torque_rate=optional("max_load_torque_rate") or
                   axle.default_max_load_torque_rate(),
                   bandwidth=optional("observer_bandwidth"), gain_overrides=gains, flag=flag,
                   estimator=estimator_name(values.get("estimator", "smo")),
                   train_mass_per_axle=float(values.get("train_mass_per_axle", 0.0)))

    def gains(self, sample_period: float, bandwidth: float | None = None) -> SmoGains:
        """Default design for this sample period [s] (at ``bandwidth`` [rad/s] if given), with
        the user's overrides applied."""
        designed = design_gains(self.axle, sample_period, self.max_load_torque,
                                self.max_load_torque_rate, bandwidth or self.bandwidth or None)
        return replace(designed, **self.gain_overrides)

    @property
    def matches_encoder(self) -> bool:
        """mu from a second observer matched to the encoder (gains rule 6): when neither the
        bandwidth nor any gain is set by the user."""
        return self.bandwidth == 0.0 and not self.gain_overrides

    def gain_warnings(self, sample_period: float) -> list[str]:
        """Conditions (21), (27), (40), (46), (51) and the discrete rule that the gains break."""
        if not self.gain_overrides:
            return []
        return check_gains(self.gains(sample_period), self.axle, sample_period,
                           self.max_load_torque, self.max_load_torque_rate)


@dataclass(frozen=True)
class EstimatorEntry:
    """One selectable estimator: its ``estimator`` parameter value, where its class lives
    (imported on first use) and a one-line description for parameters and help."""

    name: str
    module: str
    cls: str
    summary: str


#: The one registry of estimators: the ``estimator`` parameter, the replay's ``--estimator``,
#: the benchmarks and the tests all read it. Every class takes (axle, gains, n_axles).
ESTIMATORS = (
    EstimatorEntry("smo", "adhesion_sensor.core.observer", "CascadedSMO",
                   "the paper's cascaded SMO"),
    EstimatorEntry("smo_implicit", "adhesion_sensor.core.observer", "ImplicitCascadedSMO",
                   "the paper's cascaded SMO, relays discretised implicitly"),
    EstimatorEntry("dob", "adhesion_sensor.core.baselines", "DisturbanceObserver",
                   "baseline: load-torque disturbance observer, eq. (13)"),
    EstimatorEntry("kalman", "adhesion_sensor.core.baselines", "KalmanObserver",
                   "baseline: Kalman filter of the same bandwidth"),
    EstimatorEntry("sto", "adhesion_sensor.core.baselines", "SuperTwistingObserver",
                   "baseline: super-twisting (Levant) observer, explicit Euler"),
    EstimatorEntry("sto_implicit", "adhesion_sensor.core.baselines",
                   "ImplicitSuperTwistingObserver",
                   "baseline: the same observer, relays discretised implicitly"),
)
ESTIMATOR_NAMES = tuple(e.name for e in ESTIMATORS)


def estimator_class(name: str) -> type:
    """The class registered under ``name`` (ValueError if none is)."""
    entry = {e.name: e for e in ESTIMATORS}.get(estimator_name(name))
    return getattr(importlib.import_module(entry.module), entry.cls)


def estimator_name(name: object) -> str:
    """A validated estimator key."""
    if name not in ESTIMATOR_NAMES:
        raise ValueError(f"estimator must be one of {', '.join(ESTIMATOR_NAMES)}, got {name!r}")
    return name


@dataclass
class AxleOutput:
    """Estimate of every axle plus the peak flag, validity and divergence resets."""

    estimate: Estimate
    peak: np.ndarray
    valid: np.ndarray
    diverged: np.ndarray       # the axle's residual diverged: it was reset on this sample

    @classmethod
    def from_rows(cls, rows: np.ndarray) -> AxleOutput:
        """From one sample of kernel output, shape (len(kernels.OUT_ROWS), n)."""
        return cls(Estimate.from_rows(rows), rows[PEAK] == 1.0, rows[CONVERGED] == 1.0,
                   rows[DIVERGED] == 1.0)


class AdhesionEstimator:
    """Cascaded SMO and peak flag for ``n_axles`` axles sampled at about ``sample_period``."""

    def __init__(self, config: EstimatorConfig, n_axles: int, sample_period: float,
                 divergence_samples: int = 0):
        config.axle.check_axles(n_axles)
        self.config = config
        self.sample_period = sample_period
        gains = config.gains(sample_period)
        self.observer = estimator_class(config.estimator)(config.axle, gains, n_axles)
        self.flag = PeakFlag(config.flag, n_axles, *_flag_physics(config, gains))
        self.n = n_axles
        self.watch = DivergenceWatch(np.zeros(n_axles), divergence_samples)
        self.steps = np.zeros((len(kn.STEP_ROWS), n_axles))
        self.blend = np.zeros((len(kn.BLEND_ROWS), n_axles))
        self.mu_bandwidth = gains.filter_bandwidth
        self.mu_observer = None
        if config.matches_encoder:
            self.mu_observer = estimator_class(config.estimator)(config.axle, gains, n_axles)
            self.mu_watch = DivergenceWatch(np.zeros(n_axles), divergence_samples)

    @property
    def encoder_step(self) -> np.ndarray:
        """Per axle, the learnt encoder step q [rad] (``kernels.encoder_steps``); NaN until it
        has been seen STEPS_TRUSTED times with at most 5 % of the angle steps off its
        lattice (a sensor that is not quantised never qualifies)."""
        w = self.steps
        trusted = (w[kn.NONZERO] >= kn.STEPS_TRUSTED) & (w[kn.OFF_LATTICE] <= 0.05 * w[kn.NONZERO])
        return np.where(trusted, w[kn.STEP], np.nan)

    @property
    def matched_is_faster(self) -> bool:
        """The encoder-matched observer runs above omega_o (a fine encoder)."""
        return self.mu_bandwidth > self.observer.gains.filter_bandwidth

    def match_encoder(self) -> None:
        """Retune the mu observer (bumpless) to w_mu of the coarsest learnt encoder step, or to
        omega_o while any axle's step is not known (gains rule 6)."""
        if self.mu_observer is None:
            return
        step = self.encoder_step
        bandwidth = self.observer.gains.filter_bandwidth if np.isnan(step).any() else \
            matched_bandwidth(self.config.axle, float(step.max()),
                              float(self.steps[kn.PERIOD].max()) or self.sample_period)
        if abs(bandwidth - self.mu_bandwidth) > 1e-3 * self.mu_bandwidth:
            self.mu_bandwidth = bandwidth
            self.mu_observer.retune(self.config.axle,
                                    self.config.gains(self.sample_period, bandwidth))

    def kernel_arrays(self) -> tuple:
        """Everything the kernels take of this estimator for one sample (the node's lane), a
        ``kernels.Estimator`` (plain): the flag's observer, flag and watch, the
        encoder-matched twin and its watch (the flag's observer and a watch that never fires
        when there is none), the encoder-step watch and the blend. Rebuilt when a
        component's arrays are replaced (a retune)."""
        mu, observer = self.mu_observer, self.observer
        twin = observer.arrays if mu is None else mu.arrays
        cached = getattr(self, "_kernel_arrays", None)
        if cached is None or not (cached[0] is observer.arrays and cached[1] is self.flag.arrays
                                  and cached[2] is twin):
            twin_watch = observer.watch_arrays(None) if mu is None else \
                mu.watch_arrays(self.mu_watch)
            cached = self._kernel_arrays = (observer.arrays, self.flag.arrays, twin, kn.plain(
                kn.Estimator(observer.arrays, self.flag.arrays, observer.watch_arrays(self.watch),
                             twin, twin_watch, self.steps, self.blend)))
        return cached[3]

    def check(self, config: EstimatorConfig) -> None:
        """ValueError if ``config`` cannot be applied to this running estimator."""
        if config.estimator != self.config.estimator:
            raise ValueError("estimator is read at start-up; restart the node to change it")
        config.axle.check_axles(self.n)
        config.axle.transfer_share(self.n)

    def retune(self, config: EstimatorConfig) -> None:
        """Apply a new configuration between samples, keeping the state (bumpless)."""
        self.check(config)
        self.config = config
        gains = config.gains(self.sample_period)
        self.observer.retune(config.axle, gains)
        self.flag.configure(config.flag, *_flag_physics(config, gains))
        if not config.matches_encoder:
            self.mu_observer = None
            self.mu_bandwidth = gains.filter_bandwidth
            return
        if self.mu_observer is None:         # starts as the flag's observer: no bump
            self.mu_observer = copy.deepcopy(self.observer)
            self.mu_watch = DivergenceWatch(self.watch.over.copy(), self.watch.samples)
        self.mu_bandwidth = 0.0              # match again for the new parameters
        self.match_encoder()

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Restart the masked axles (all by default) from their next sample."""
        mask = np.ones(self.n, bool) if mask is None else np.asarray(mask, bool)
        self.observer.reset(mask)
        self.flag.reset(mask)
        if self.mu_observer is not None:
            self.mu_observer.reset(mask)

    def step(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
             active: np.ndarray | None = None) -> AxleOutput:
        """One sample of every active axle: motor angle [rad], motor torque [N m], dt [s]."""
        shape = (1, self.n)
        rows = self.run(as_block(theta, shape), as_block(torque, shape), as_block(dt, shape),
                        None if active is None else as_block(active, shape, bool))[0]
        return AxleOutput.from_rows(rows)

    def run(self, theta: np.ndarray, torque: np.ndarray, dt: np.ndarray,
            active: np.ndarray | None = None) -> np.ndarray:
        """A block of samples, arrays of shape (m, n_axles) (motor angle [rad], motor torque
        [N m], dt [s], active); returns the outputs, shape (m, len(kernels.OUT_ROWS), n): the
        Estimate fields, the peak flag (only on converged axles), diverged. The flag and
        d(mu)/dt come from the observer at omega_o, mu and T_L from it blended with the
        encoder-matched one (gains rule 6, ``kernels.take_matched``)."""
        out = self.observer.run(theta, torque, dt, active, flag=self.flag, watch=self.watch)
        if self.mu_observer is None:
            return out
        shape = (len(out), self.n)
        theta, torque, dt = (as_block(x, shape) for x in (theta, torque, dt))
        active = np.ones(shape, bool) if active is None else as_block(active, shape, bool)
        start = 0
        while start < shape[0]:       # a learnt step applies from the sample after it
            stop, changed = kn.encoder_steps(self.steps, theta, dt, active, start)
            kn.take_matched(out[start:stop], self.mu_observer.run(
                theta[start:stop], torque[start:stop], dt[start:stop], active[start:stop],
                watch=self.mu_watch), self.blend, dt[start:stop], self.matched_is_faster)
            if changed:
                self.match_encoder()
            start = stop
        return out


def _flag_physics(config: EstimatorConfig, gains: SmoGains) -> tuple:
    """(r / R_g [m/rad], g [m/s^2], surge acceleration gain [m/s^2 per 1/s], W / train mass
    per axle [-]) of the flag, each per axle with per-axle parameters. A change of torque ramp
    leaves the estimated T_L behind by about the derivative observer's lag 3/w_o times the
    change, which (T_m - T_L)/J_m reads as a wheel acceleration: a torque surge s (in mu
    units, ``kernels.flag_signals``) fakes about (r/R_g) (3/w_o) s / (mu per N m x J_m) of
    creep acceleration."""
    axle = config.axle
    speed = axle.wheel_radius / axle.gear_ratio
    lag = 3.0 / gains.filter_bandwidth
    return (speed, axle.gravity, speed * lag / (axle.mu_per_load_torque * axle.motor_inertia),
            config.load_share)


def warm_up(config: EstimatorConfig) -> None:
    """Compile (or load from numba's cache) the kernels ``config`` runs, on a throw-away
    estimator: the first real sample then costs no compile time (about 2 s cold)."""
    est = AdhesionEstimator(config, 1, 1e-3)
    for k in range(3):
        est.step(np.array([0.04 * k]), np.zeros(1), np.full(1, 1e-3))
