"""The campaign's random scenarios (issue #10): every run drawn from documented ranges
(``RANGES``) by (seed, index), as the plain YAML mapping ``adhesion_sim.scenario.parse_scenario``
reads."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adhesion_sim.adhesion_curves import MODELS
from adhesion_sim.commissioning import peak_mu

#: Documented ranges of the campaign (listed in results/campaign.md); uniform unless stated.
RANGES = {
    "axle_load": (16_000.0, 32_000.0),          # W [kg]
    "wheel_radius": (0.45, 0.65),               # r [m]
    "gear_ratio": (2.5, 7.0),                   # R_g [-]
    "motor_inertia": (5.0, 60.0),               # J_m [kg m^2], log-uniform
    "train_mass_per_axle": (None, 150_000.0),   # from a light engine (= W) up [kg]
    "gradient": (-0.02, 0.02),                  # [-]
    "publish_rate": (500.0, 20_000.0),          # [Hz], log-uniform
    "encoder_counts": (1024, 4096, 16384, 65536),
    "torque_noise_relative": (0.0, 0.03),       # RMS share of |T_m|
    "stamp_jitter": (0.0, 0.1),                 # RMS share of the period
    "initial_speed": (3.0, 30.0),               # [m/s] (standstill starts: 0.5 m/s)
    "easing": (0.05, 0.5),                      # [s] torque cut or brake release after a slip
    "body_transfer": (2.0, 5.0),                # [kg/kN] body pitch, per axle (issue #30)
    "bogie_transfer": (1.5, 3.5),               # [kg/kN] within a bogie: a leading axle
    #                                             unloads by 5-18 % at mu 0.35
}
#: Weight transfer of the multi-axle runs: a two-axle vehicle pitches (its leading axle loses
#: what the trailing one gains), four and six axles are Bo-Bo and Co-Co locomotives
#: (``adhesion_sim.vehicle.weight_transfer``).
ARRANGEMENTS = {4: "Bo-Bo", 6: "Co-Co"}
#: The curve families drawn: every one of ``adhesion_curves.MODELS``.
CURVES = MODELS
KINDS = ("constant", "notches", "ramp_past_peak", "braking", "cut", "rail_change")
STARTS = ("standstill", "pulling", "moving")
DURATION = 8.0                                  # [s] published time of every run


def _easing(rng) -> float:
    """[s] how long the driver or the controller takes to cut the torque (or release the brake)
    after a slip or slide: the re-adhesion episodes of issue #31."""
    return float(rng.uniform(*RANGES["easing"]))


def _stiffness(model: str, conditions: list[str], speed: float) -> float:
    """Largest slope d(mu)/dv_s [s/m] at zero creep (10 um/s) of these conditions at
    ``speed`` (the stiff Polach sets are steepest there)."""
    from adhesion_sim.adhesion_curves import BlendedCurve, CurveParams
    params = CurveParams.for_conditions(model, conditions)
    curve = BlendedCurve(params, params, np.ones(len(conditions)))
    v_s = np.full(len(conditions), 1e-5)
    return float(np.max(curve.slope(v_s, max(speed, 0.1))))


def load_transfer(seed: int, index: int, n_axles: int) -> list[float]:
    """[kg/kN] per axle of run (seed, index): none for one axle, else drawn from RANGES
    (``ARRANGEMENTS``), from a stream of its own (the run's other draws do not move)."""
    if n_axles == 1:
        return []
    rng = np.random.default_rng([seed, index, 32])
    body = float(rng.uniform(*RANGES["body_transfer"]))
    bogie = float(rng.uniform(*RANGES["bogie_transfer"]))
    if n_axles == 2:
        pattern = (-body - bogie, body + bogie)
    else:
        from adhesion_sim.vehicle import weight_transfer
        pattern = weight_transfer(ARRANGEMENTS[n_axles], body, bogie)
    return [round(x, 2) for x in pattern]


@dataclass(frozen=True)
class Overrides:
    """What a campaign draws differently from RANGES (``adhesion-benchmark campaign --rates``,
    ``--encoder-counts``); everything else is drawn as without them."""

    rates: tuple[float, float] | None = None    # [Hz] the publish rate's range (log-uniform)
    encoder_counts: int | None = None           # every run's encoder counts per turn (0: ideal)

    def __post_init__(self) -> None:
        if self.rates is not None and not (len(self.rates) == 2
                                           and 0.0 < self.rates[0] <= self.rates[1] < 1e6):
            raise ValueError(f"rates {self.rates}: need 0 < LOW <= HIGH [Hz]")
        if self.encoder_counts is not None and self.encoder_counts < 0:
            raise ValueError(f"encoder counts {self.encoder_counts}: need >= 0 (0: ideal)")

    def ranges(self) -> dict:
        """RANGES with these in place."""
        ranges = dict(RANGES)
        if self.rates is not None:
            ranges["publish_rate"] = tuple(self.rates)
        if self.encoder_counts is not None:
            ranges["encoder_counts"] = (self.encoder_counts,)
        return ranges

    def flags(self) -> str:
        """The command-line flags that ask for these."""
        return ("" if self.rates is None else " --rates {:g} {:g}".format(*self.rates)) + (
            "" if self.encoder_counts is None else f" --encoder-counts {self.encoder_counts}")


NO_OVERRIDES = Overrides()


def draw_scenario(seed: int, index: int, overrides: Overrides = NO_OVERRIDES) -> dict:
    """Scenario ``index`` of campaign ``seed`` as a scenario mapping (YAML-ready), drawn with
    ``overrides``."""
    rng = np.random.default_rng([seed, index])
    uniform = lambda key: float(rng.uniform(*RANGES[key]))  # noqa: E731
    w = uniform("axle_load")
    vehicle = {"axle_load": round(w), "wheel_radius": round(uniform("wheel_radius"), 3),
               "gear_ratio": round(uniform("gear_ratio"), 2),
               "motor_inertia": round(float(np.exp(rng.uniform(*np.log(RANGES["motor_inertia"])))),
                                      1),
               "train_mass_per_axle": round(w if rng.random() < 0.25 else
                                            float(rng.uniform(w, RANGES["train_mass_per_axle"][1]))
                                            )}
    model = str(rng.choice(CURVES))
    kind = str(rng.choice(KINDS))
    if kind == "braking" and model == "polach_steep":
        # a wheel braked towards standstill on a contact that stiff needs integration steps
        # below 1 us (the fixed-step plant): braking runs take Polach's measured sets
        model = "polach"
    start = str(rng.choice(STARTS))
    n_axles = int(rng.choice([1, 1, 1, 2, 4, 6]))
    rate = float(np.exp(rng.uniform(*np.log(overrides.ranges()["publish_rate"]))))
    rate = round(rate, -1) if rate < 5000 else round(rate, -2)
    rail = str(rng.choice(["dry", "dry", "wet", "leaves"]))
    speed = 0.5 if start == "standstill" and kind != "braking" else uniform("initial_speed")
    if kind == "braking":
        speed = max(speed, 15.0)
    warm = 2.0 if start == "pulling" else 0.0
    mu_peak = peak_mu(model, rail, speed)
    per_mu = w * 9.81 * vehicle["wheel_radius"] / vehicle["gear_ratio"]   # T_L per mu [N m]
    t0, t1 = warm, warm + DURATION
    share = float(rng.uniform(0.3, 0.8))
    level = share * mu_peak * per_mu

    def at(t):
        return round(t0 + t, 3)

    changes = []
    blend = 0.5
    if kind == "constant":
        points = [[0.0, level], [t1, level]]
    elif kind == "notches":
        levels = rng.uniform(0.2, 0.85, 4) * mu_peak * per_mu
        points = [[0.0, level]]
        for k, value in enumerate(levels):
            t = at(1.0 + 1.6 * k)
            points += [[t, points[-1][1]], [round(t + 0.05, 3), float(value)]]
        points.append([t1, points[-1][1]])
    elif kind == "ramp_past_peak":
        over = float(rng.uniform(1.05, 1.5)) * mu_peak * per_mu
        t_over = at(float(rng.uniform(1.5, 3.0)))
        t_cut = round(t_over + float(rng.uniform(0.3, 1.2)), 3)     # the driver's reaction
        points = [[0.0, level], [at(0.5), level], [t_over, over], [t_cut, over],
                  [round(t_cut + _easing(rng), 3), 0.0], [t1, 0.0]]   # cut: the rest set below
    elif kind == "braking":
        over = -float(rng.uniform(0.5, 1.5)) * mu_peak * per_mu
        t_ease = at(float(rng.uniform(1.8, 2.7)))
        points = [[0.0, -level], [at(0.5), -level], [at(1.5), over], [t_ease, over],
                  [round(t_ease + _easing(rng), 3), 0.0], [t1, 0.0]]   # eased: the rest below
    elif kind == "cut":
        t_cut = at(float(rng.uniform(1.0, 3.0)))
        t_back = round(t_cut + float(rng.uniform(0.5, 2.0)), 3)
        points = [[0.0, level], [t_cut, level], [round(t_cut + 0.05, 3), 0.0],
                  [t_back, 0.0], [round(t_back + 0.5, 3), level], [t1, level]]
    else:  # rail_change at a steady pull, abrupt or gradual, in either direction
        points = [[0.0, level], [t1, level]]
    if kind in ("rail_change", "constant", "notches", "braking") and rng.random() < 0.6:
        others = [c for c in ("dry", "wet", "leaves") if c != rail]
        blend = 0.5 if rng.random() < 0.5 else float(round(rng.uniform(5.0, 40.0), 1))
        # braking: the change comes while the brake is applied (a slide onto wet rail or
        # leaves, as wheel-slide protection meets it), before the brake is eased
        when = rng.uniform(1.0, 1.7) if kind == "braking" else rng.uniform(1.5, 4.0)
        changes.append({"condition": str(rng.choice(others)), "at_time": at(float(when))})
        if rng.random() < 0.5:
            changes.append({"condition": rail, "at_time": at(float(rng.uniform(5.0, 7.0)))})
    if start == "standstill" and kind != "braking":
        points = [[0.0, 0.0], [at(0.3), points[0][1]]] + [p for p in points if p[0] > at(0.3)]
    conditions = sorted({rail, *(c["condition"] for c in changes)})
    if kind in ("ramp_past_peak", "braking"):
        # after the slip or slide the torque rests well below every rail's peak (a wheel
        # under a brake torque beyond adhesion would otherwise be driven backwards)
        lowest = min(peak_mu(model, c, speed) for c in conditions)
        points[-2][1] = points[-1][1] = float(np.sign(level) * np.sign(points[1][1]) * 0.3
                                             * lowest * per_mu)
    counts = int(rng.choice(RANGES["encoder_counts"]))
    counts = counts if overrides.encoder_counts is None else overrides.encoder_counts
    noise = round(uniform("torque_noise_relative"), 4)
    jitter = uniform("stamp_jitter") / rate
    low_speed = max(0.1, speed - 3.0 * (t1 if kind == "braking" else 0.0))
    stiffness = (w * 9.81 * vehicle["wheel_radius"] ** 2
                 / (vehicle["gear_ratio"] ** 2 * vehicle["motor_inertia"])
                 * _stiffness(model, conditions, low_speed))
    step = min(50e-6, 1.0 / rate, 1.0 / stiffness)       # RK4 well inside its stability
    transfer = load_transfer(seed, index, n_axles)
    if transfer:
        vehicle["load_transfer"] = transfer
    return {
        "name": f"campaign_{seed}_{index}_{kind}_{model}",
        "description": f"campaign seed {seed} run {index}: {kind}, {start} start, {model} "
                       f"curve, {rail} rail",
        "duration": t1, "publish_from": warm, "n_axles": n_axles, "publish_rate": rate,
        "integration_step": float(f"{step:.3g}"), "initial_speed": round(speed, 2),
        "gradient": round(uniform("gradient"), 4), "vehicle": vehicle,
        "adhesion_model": model,
        "torque": {"type": "piecewise_linear",
                   "points": [[round(float(t), 3), round(float(v), 1)] for t, v in points]},
        "rail": {"initial": rail, "blend_length": blend, "changes": changes},
        "sensors": {"encoder_counts": counts, "torque_noise_relative": noise,
                    "stamp_jitter": float(f"{jitter:.3g}"), "seed": index},
    }
