"""Physical parameters of an observed axle and the default gain design of the cascaded SMO.

Rule (docs/method.md "The method and the choices the paper leaves open"):

1. The relay approximation sgn(e) ~ e / (|e| + delta) (paper, after eq. (53)) is linear with
   slope k / delta inside its boundary layer. Each stage's slope l_i = k_i / delta_i is placed so
   that the error dynamics in the layer are Butterworth filters (the least lag for their noise
   gain). The load-torque estimate differentiates the angle twice (noise ~ w^2), d(mu)/dt three
   times (noise ~ w^3), so the load-torque observer runs at twice the bandwidth, W = 2 w:
     load-torque observer (14)-(16):  s^2 + l1 s + l1 l2 = s^2 + 1.41 W s + W^2
                                      -> l1 = 1.41 W, l2 = 0.71 W
     derivative observer (30)-(32):   s^3 + l3 s^2 + l3 l4 s + l3 l4 l5 = (s + w)(s^2 + w s + w^2)
                                      -> l3 = 2 w, l4 = w, l5 = w / 2
2. The relay heights k_i satisfy the existence conditions with a margin rho (default 3):
     (27) k2 >= |T_L|max / J_m          -> k2 = rho T_Lmax / J_m
     (21) k1 >= |e2|, |e2| <= k2 / l2   -> k1 = rho k2 / l2
     (46) kappa2 >= |E3|max / J_m       -> kappa2 = rho T_Lmax / J_m
     (40) kappa1 >= |E2|, <= kappa2/l4  -> kappa1 = rho kappa2 / l4
     (51) kappa3 >= |dT_L/dt|max        -> kappa3 = rho dT_Lmax
   and delta_i = k_i / l_i. With rho = 3 the errors stay within half a boundary layer at the
   bounds, so the observer behaves as its linear design across the whole load range.
3. Discrete time: the sampled stage with the largest slope, l1 = 2.83 w, must not overshoot in
   one sample (l1 h < 1, no chatter); the default is omega_o = min(50 rad/s, 0.2 / h).
4. The equivalent control (29), (53) is the low-frequency part of the switching term
   (Utkin's equivalence principle): each is read through a first-order filter at its observer's
   bandwidth (W for (29), w for (53)).
5. Lag compensation (our addition, not in the paper): the filtered load-torque estimate (29)
   lags T_L by its DC group delay tau = 1 / l2' + 1 / W, where l2' is the slope of relay (16)
   at the current operating point (l2 inside a small error, less at high load). In the
   boundary layer the observers are linear, (29) = G T_L with T_L = T_m - J_m d(omega)/dt
   (3), so the lag splits into a lag on the measured T_m and one on the inertia torque. A
   shadow of both observers (the same relays, on a shaft that T_m drives against an equal
   load, so its angle stays 0) gives G T_m and T_m's rate through (53). The estimate is
   (29) + lag_compensation (F T_m - G T_m + tau r'), with
   - F two first-order lags at W: a torque ramp is followed with F's delay 2 / W (20 ms at
     omega_o = 50 rad/s, where G's is 24 ms and more at high load), and a torque step without
     running past it (F and G are well damped);
   - r' the steady part of the inertia torque's rate r = (53) - the shadow's (53):
     sgn(r) max(|r| - |r - r_s|, 0), r_s r through a lag of INERTIA_TEST_LAGS (30) tau. A slip
     lasting longer than about r_s's lag gets the lead; the pulse a re-adhering wheel leaves in
     r (60-100 ms) barely does.
   Both corrections are scaled by phi = min(|(53)| / (FOLLOW_FULL |the shadow's (53)|), 1)
   (``kernels.smo.follow_share``, FOLLOW_FULL 0.5): they replace the lags of a T_L that
   follows T_m (the stable branch), while past the peak T_L is the curve's and a move of T_m
   goes into the inertia torque, where (29) alone is right and F - G would leave a bump (a
   fading brake stopping a locked wheel: 0.05 in mu for 15 ms, campaign run 96). On the
   campaign this took step settling p95 from 78 to 50 ms (seed 2026) and 82 to 77 ms (held-out
   seed 11), overshoot p95 7.3 to 5.7 % and 5.7 to 5.5 %, mu RMSE p95 0.0049 to 0.0049 and
   0.0055 to 0.0049; scaling only F - G (not the lead) lost the lead's balance in slips on a
   torque ramp (seed 11 settling 108 ms), dropping F - G altogether cost mu RMSE on notches
   (p95 0.0060).
   The former lead, tau dT_L/dt, tracked every ramp without offset but ran 30-50 % of each
   abrupt step past the new value: a linear filter without lag on a ramp must overshoot a step
   (the error of its step response integrates to the DC delay, zero). INERTIA_TEST_LAGS was
   chosen among 1, 4, 10, 20, 30, 40 on the campaign (seeds 2026 and 11): the shorter lead
   more of a re-adhesion step (overshoot p95 38 % at 1), the longer leads slips later.
6. The published mu (our addition): mu differentiates the angle twice, d(mu)/dt three times, so
   they bear different bandwidths. The flag and d(mu)/dt run on omega_o above; beside it runs
   a second observer of the same design whose bandwidth w_mu is matched to the encoder: its
   quantisation q [rad] (learnt from the angles, ``kernels.encoder_steps``) gives a mu noise of
   about N(w) = (R_g / (W g r)) J_m q sqrt(h) w^2.5 (0.3-1.1 N measured on steady runs), and
   w_mu solves N(w_mu) = 0.001, within [35 rad/s, min(150 rad/s, 0.2 / h)]. The published mu
   and T_L are the slower (quieter) of the two estimates plus the lead of the faster one where
   that lead exceeds its usual size (``kernels.take_matched``): steady running gets the quiet
   estimate, a torque cut on a fine encoder the fast one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from adhesion_sensor.core.checks import checked_number

SQRT2 = math.sqrt(2.0)
DEFAULT_BANDWIDTH = 50.0       # [rad/s] omega_o when the sample rate allows
DEFAULT_MARGIN = 3.0           # rho
LOAD_BANDWIDTH_FACTOR = 2.0    # load-torque observer bandwidth / omega_o
MAX_MU = 0.6                   # mu bound behind the default max_load_torque
MAX_MU_RATE = 5.0              # [1/s] bound behind the default max_load_torque_rate
MATCHED_NOISE = 1e-3           # N(w_mu) of rule 6 [-]
MATCHED_RANGE = (35.0, 150.0)  # [rad/s] limits of w_mu (rule 6), the upper also <= 0.2 / h

#: A weight transfer may move at most this share of an axle's static load when every axle
#: runs at the mu bound MAX_MU (``AxleParameters.load_transfer``).
MAX_TRANSFER_SHARE = 0.5


#: The physical parameters that may take one value per axle (``AxleParameters``).
PER_AXLE = ("motor_inertia", "wheel_radius", "axle_load")


@dataclass(frozen=True)
class AxleParameters:
    """The four physical parameters (plus g) the observer needs, REP-103 units, and the
    optional weight transfer: per axle, the load it gains [kg] per kN of the total adhesion
    force of the observed axles (signed in the vehicle's frame, () = none; ``transfer_share``).
    J_m, r and W (``PER_AXLE``) are one value for every axle or one per axle: then a read-only
    array, and every quantity derived from them (mu per N m, the gains) is one per axle too.
    """

    motor_inertia: float | np.ndarray  # J_m [kg m^2] at the motor shaft (rotor + wheelset)
    gear_ratio: float          # R_g [-]
    wheel_radius: float | np.ndarray   # r [m]
    axle_load: float | np.ndarray      # W [kg]
    gravity: float = 9.81      # g [m/s^2]
    load_transfer: tuple[float, ...] = ()   # [kg/kN] per axle

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in PER_AXLE and isinstance(value, (list, tuple, np.ndarray)):
                if len(value) == 0:
                    raise ValueError(f"{f.name} must be a number or one number per joint, "
                                     "got an empty list")
                values = np.array([checked_number(f"{f.name} value", v, positive=True)
                                   for v in value])
                values.flags.writeable = False
                object.__setattr__(self, f.name, values)
            elif f.name != "load_transfer":
                object.__setattr__(self, f.name, checked_number(f.name, value, positive=True))
        counts = {len(getattr(self, n)) for n in PER_AXLE
                  if isinstance(getattr(self, n), np.ndarray)}
        if len(counts) > 1:
            raise ValueError(f"{', '.join(PER_AXLE)} given per joint must have as many values "
                             f"each, got {sorted(counts)}")
        transfer = self.load_transfer
        if not isinstance(transfer, (list, tuple)):
            raise ValueError(f"load_transfer must be a list of numbers [kg per kN], one per "
                             f"joint, got {transfer!r}")
        transfer = tuple(checked_number("load_transfer value", c) for c in transfer)
        object.__setattr__(self, "load_transfer", transfer)
        # at |mu| = MAX_MU on every axle the total force is n MAX_MU W g [N]: each axle may
        # move at most MAX_TRANSFER_SHARE of its load
        if transfer:
            force = len(transfer) * MAX_MU * np.mean(self.axle_load) * self.gravity
            limit = MAX_TRANSFER_SHARE * np.broadcast_to(self.axle_load, len(transfer)) \
                * 1000.0 / force
            worst = int(np.argmax(np.abs(transfer) / limit))
            if abs(transfer[worst]) > limit[worst]:
                raise ValueError(f"load_transfer {transfer[worst]:g} kg per kN would move more "
                                 f"than {MAX_TRANSFER_SHARE:.0%} of the axle's load at mu = "
                                 f"{MAX_MU} on all {len(transfer)} axles (at most "
                                 f"{limit[worst]:.3g} kg per kN)")

    @property
    def axles(self) -> int:
        """The number of per-axle values (0: one value for every axle)."""
        return next((len(getattr(self, n)) for n in PER_AXLE
                     if isinstance(getattr(self, n), np.ndarray)), 0)

    def check_axles(self, n_axles: int) -> None:
        """ValueError unless the per-axle values (if any) are ``n_axles`` each."""
        if self.axles and self.axles != n_axles:
            raise ValueError(f"{', '.join(PER_AXLE)} have {self.axles} values per joint for "
                             f"{n_axles} axles: give one, or one per joint in joints order")

    def axle(self, i: int) -> AxleParameters:
        """Axle i's parameters, one value each (the same for every i without per-axle ones)."""
        return replace(self, load_transfer=(), **{
            n: float(getattr(self, n)[i]) for n in PER_AXLE
            if isinstance(getattr(self, n), np.ndarray)})

    @property
    def mu_per_load_torque(self) -> float | np.ndarray:
        """R_g / (W g r), paper eqs. (9)-(10) [1/(N m)]."""
        return self.gear_ratio / (self.axle_load * self.gravity * self.wheel_radius)

    def default_max_load_torque(self) -> float | np.ndarray:
        """|T_L| bound for mu = 0.6, beyond any rail [N m]."""
        return MAX_MU / self.mu_per_load_torque

    def default_max_load_torque_rate(self) -> float | np.ndarray:
        """|dT_L/dt| bound for |d(mu)/dt| = 5 /s, faster than a slip onset [N m/s]."""
        return MAX_MU_RATE / self.mu_per_load_torque

    def transfer_share(self, n_axles: int) -> np.ndarray:
        """Per axle, c / (1000 W) [1/N]: the share of the total adhesion force F [N] by which
        its normal load W g (1 + c F / (1000 W)) changes (``kernels.weight_transfer``); zeros
        without a weight transfer. ValueError unless load_transfer has ``n_axles`` values."""
        if not self.load_transfer:
            return np.zeros(n_axles)
        if len(self.load_transfer) != n_axles:
            raise ValueError(f"load_transfer has {len(self.load_transfer)} values for "
                             f"{n_axles} axles: give one per joint, in joints order")
        return np.asarray(self.load_transfer) / (1000.0 * self.axle_load)


@dataclass(frozen=True)
class SmoGains:
    """Relay heights k, kappa and boundary layers delta of eqs. (16), (32); filter bandwidth.
    A gain derived from per-axle parameters is one value per axle (an array)."""

    k1: float            # [rad/s]
    k2: float            # [rad/s^2]
    kappa1: float        # [rad/s]
    kappa2: float        # [rad/s^2]
    kappa3: float        # [N m/s]
    delta1: float        # [rad]
    delta2: float        # [rad/s]
    delta3: float        # [rad]
    delta4: float        # [rad/s]
    delta5: float        # [N m]
    filter_bandwidth: float  # [rad/s] omega_o: derivative observer and its filter
    load_filter_bandwidth: float  # [rad/s] load-torque observer and its filter (2 omega_o)
    lag_compensation: float  # [-] share of the rule-5 correction applied (1 = full, 0 = off)

    def __post_init__(self) -> None:
        for f in fields(self):
            for value in np.ravel(getattr(self, f.name)):
                checked_number(f"gain {f.name}", value.item() if isinstance(value, np.generic)
                               else value, positive=f.name != "lag_compensation",
                               non_negative=True)

    def axle(self, i: int) -> SmoGains:
        """Axle i's gains, one value each."""
        return replace(self, **{f.name: float(getattr(self, f.name)[i])
                                for f in fields(self) if np.ndim(getattr(self, f.name))})


def default_bandwidth(sample_period: float) -> float:
    """omega_o [rad/s]: 50 rad/s, lowered to 0.2 / h at slow sample rates (rule 3)."""
    return min(DEFAULT_BANDWIDTH, 0.2 / sample_period)


def matched_bandwidth(params: AxleParameters, encoder_step: float,
                      sample_period: float) -> float:
    """w_mu [rad/s] of rule 6 for an encoder step q [rad] at sample period h [s]; with
    per-axle parameters that of the noisiest axle (the lowest), as one observer serves all."""
    noise_per_bandwidth = (params.mu_per_load_torque * params.motor_inertia * encoder_step
                           * math.sqrt(sample_period))          # N(w) / w^2.5
    low, high = MATCHED_RANGE
    return min(max(float(np.min(MATCHED_NOISE / noise_per_bandwidth)) ** 0.4, low), high,
               0.2 / sample_period)


def _or_default(value, default):
    """``value`` unless it is None or 0 (the parameters' 'designed' marker)."""
    return default if value is None or (np.ndim(value) == 0 and value == 0) else value


def design_gains(params: AxleParameters, sample_period: float,
                 max_load_torque: float | None = None,
                 max_load_torque_rate: float | None = None,
                 bandwidth: float | None = None, margin: float = DEFAULT_MARGIN) -> SmoGains:
    """Default gains from the physical parameters and the sample period h [s] (module rule)."""
    if not sample_period > 0:
        raise ValueError(f"sample period must be > 0, got {sample_period}")
    if margin <= 1.0:
        raise ValueError(f"gain margin must be > 1, got {margin}")
    t_max = _or_default(max_load_torque, params.default_max_load_torque())
    rate_max = _or_default(max_load_torque_rate, params.default_max_load_torque_rate())
    w = bandwidth or default_bandwidth(sample_period)
    j = params.motor_inertia
    w_load = LOAD_BANDWIDTH_FACTOR * w
    l1, l2, l3, l4, l5 = SQRT2 * w_load, w_load / SQRT2, 2.0 * w, w, 0.5 * w
    k2 = margin * t_max / j
    k1 = margin * k2 / l2
    kappa2 = margin * t_max / j
    kappa1 = margin * kappa2 / l4
    kappa3 = margin * rate_max
    return SmoGains(k1=k1, k2=k2, kappa1=kappa1, kappa2=kappa2, kappa3=kappa3,
                    delta1=k1 / l1, delta2=k2 / l2, delta3=kappa1 / l3, delta4=kappa2 / l4,
                    delta5=kappa3 / l5, filter_bandwidth=w, load_filter_bandwidth=w_load,
                    lag_compensation=1.0)


def check_gains(gains: SmoGains, params: AxleParameters, sample_period: float,
                max_load_torque: float | np.ndarray,
                max_load_torque_rate: float | np.ndarray) -> list[str]:
    """Warnings, each naming the violated condition, for user-chosen gains; with per-axle
    parameters each axle's, prefixed by its index in joints."""
    if params.axles:
        return [f"axle {i}: {warning}" for i in range(params.axles)
                for warning in check_gains(
                    gains.axle(i), params.axle(i), sample_period,
                    float(np.broadcast_to(max_load_torque, params.axles)[i]),
                    float(np.broadcast_to(max_load_torque_rate, params.axles)[i]))]
    j = params.motor_inertia
    g = gains
    out = []
    if g.k2 <= max_load_torque / j:
        out.append(f"condition (27) k2 >= |T_L|max/J_m violated: k2={g.k2:.4g} <= "
                   f"{max_load_torque / j:.4g}; the load-torque estimate saturates")
    if g.k1 <= g.delta2:
        out.append(f"condition (21) k1 >= |e2| violated: k1={g.k1:.4g} cannot reach the "
                   f"speed errors of the boundary layer delta2={g.delta2:.4g}")
    if g.kappa2 <= max_load_torque / j:
        out.append(f"condition (46) kappa2 >= |E3|/J_m violated: kappa2={g.kappa2:.4g} <= "
                   f"{max_load_torque / j:.4g}")
    if g.kappa1 <= g.delta4:
        out.append(f"condition (40) kappa1 >= |E2| violated: kappa1={g.kappa1:.4g} <= "
                   f"delta4={g.delta4:.4g}")
    if g.kappa3 <= max_load_torque_rate:
        out.append(f"condition (51) kappa3 >= |dT_L/dt|max violated: kappa3={g.kappa3:.4g} "
                   f"<= {max_load_torque_rate:.4g}")
    for name, k, d in (("1", g.k1, g.delta1), ("2", g.k2, g.delta2), ("3", g.kappa1, g.delta3),
                       ("4", g.kappa2, g.delta4), ("5", g.kappa3, g.delta5)):
        if k / d * sample_period >= 1.0:
            out.append(f"discrete-time rule violated: stage {name} slope k/delta = {k / d:.4g} "
                       f"1/s times the sample period {sample_period:.3g} s is >= 1; the sampled "
                       f"observer chatters or diverges (raise delta{name})")
    return out
