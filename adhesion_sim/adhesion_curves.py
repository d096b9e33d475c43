"""Adhesion-creep curves mu(v_s) with named rail conditions (pure numpy).

Four model families (three formulas), vectorised over axles (every parameter is an array
broadcast with the creep speed); the same formula functions are compiled for the plant's
integrator (``plant_kernel``):

* ``exponential``: mu(v_s) = c e^(-a |v_s|) - d e^(-b |v_s|), the curve shape of paper Fig. 2
  used throughout the adhesion-control literature. Its peak lies at the closed form
  v_s* = ln(b d / (a c)) / (b - a).
* ``polach``: Polach's creep-force model (O. Polach, "Creep forces in simulations of traction
  vehicles running on adhesion limit", Wear 258 (2005) 992-1000) reduced to longitudinal creep:
  mu = (2 f / pi) [k_A eps / (1 + (k_A eps)^2) + atan(k_S eps)], f = mu_0 [(1 - A) e^(-B w) + A],
  eps = kappa s / f, creep ratio s = v_s / v_t, slip velocity w = |v_s|.
* ``magic``: Pacejka's Magic Formula (H. B. Pacejka, E. Bakker, "The magic formula tyre model",
  Vehicle System Dynamics 21 sup. 1 (1992) 1-18) over the creep speed, a shape also used for
  wheel-rail creep-force curves in adhesion-control studies:
  mu = D sin(C atan(B w - E (B w - atan(B w)))). With E = 0 the peak D lies at
  w* = tan(pi / (2 C)) / B and a sliding wheel keeps D sin(C pi / 2).

All are odd in v_s, so negative creep (braking) gives negative adhesion.

Parameter sets (dimensionless unless stated). The exponential sets are representative values,
not a fit to one measurement: peaks 0.30 dry, 0.10 wet, 0.06 contaminated, 0.03 leaves, within
the ranges surveyed by Vollebregt, Six & Polach, Vehicle System Dynamics 59 (2021). The Polach
dry and wet sets are those Polach (2005) fitted to locomotive measurements (peaks about 0.42 and
0.23 at 15 m/s); contaminated and leaves scale mu_0 down to peaks of about 0.07 and 0.036.
The ``polach_steep`` sets are the same formula with a stiff contact (kappa 1000) and a faster
fall with slip velocity (B 3 s/m): the dry peak lies at 0.3-2 % creep ratio (0.32 % at 30 m/s,
1.7 % at 1 m/s; the others' at 0.14-2 %), as measured on dry rail at low speed, and a wheel
that re-adheres moves mu by 0.1-0.3 within milliseconds (the transients of issue #31).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Exponential model parameters (c, d [-], a, b [s/m]) per rail condition.
EXPONENTIAL_CONDITIONS: dict[str, tuple[float, float, float, float]] = {
    "dry": (0.34, 0.34, 0.10, 3.60),           # peak 0.298 at 1.02 m/s
    "wet": (0.114, 0.114, 0.10, 3.60),         # peak 0.100 at 1.02 m/s
    "contaminated": (0.07, 0.07, 0.10, 3.60),  # oily rail: peak 0.061
    "leaves": (0.035, 0.035, 0.15, 4.00),      # leaf film: peak 0.030 at 0.85 m/s
}
# c = d makes mu(0) = 0; the slow decay a = 0.1 s/m keeps a sliding friction of about half the
# peak at 7 m/s creep, as measured slip curves do, so a slipping wheel can be recovered.

#: Polach model parameters (k_A, k_S, mu_0, A, B [s/m], kappa) per rail condition.
POLACH_CONDITIONS: dict[str, tuple[float, float, float, float, float, float]] = {
    "dry": (1.00, 0.40, 0.55, 0.40, 0.60, 120.0),
    "wet": (0.30, 0.10, 0.30, 0.40, 0.20, 120.0),
    "contaminated": (0.30, 0.10, 0.08, 0.40, 0.20, 120.0),
    "leaves": (0.20, 0.08, 0.04, 0.40, 0.20, 120.0),
}

#: Stiff-contact Polach sets (k_A, k_S, mu_0, A, B [s/m], kappa): peaks 0.41-0.52 (dry),
#: 0.22-0.28 (wet), 0.07-0.08 (contaminated), 0.035-0.04 (leaves) from 30 m/s down to 1 m/s.
POLACH_STEEP_CONDITIONS: dict[str, tuple[float, float, float, float, float, float]] = {
    "dry": (1.00, 0.40, 0.55, 0.40, 3.0, 1000.0),
    "wet": (0.60, 0.20, 0.30, 0.45, 3.0, 1000.0),
    "contaminated": (0.60, 0.20, 0.08, 0.45, 3.0, 1000.0),
    "leaves": (0.60, 0.20, 0.04, 0.45, 3.0, 1000.0),
}

#: Magic Formula parameters (B [s/m], C, D, E) per rail condition: peaks 0.30 at 1.5 m/s (dry),
#: 0.12 at 1.0 m/s (wet), 0.07 at 0.66 m/s (contaminated), 0.035 at 0.48 m/s (leaves); the
#: sliding share sin(C pi / 2) falls from 0.71 (dry) to 0.31 (leaves), as leaf films do.
MAGIC_CONDITIONS: dict[str, tuple[float, float, float, float]] = {
    "dry": (1.155, 1.5, 0.30, 0.0),
    "wet": (1.5, 1.6, 0.12, 0.0),
    "contaminated": (2.0, 1.7, 0.07, 0.0),
    "leaves": (2.5, 1.8, 0.035, 0.0),
}

_DIFF_STEP = 1e-5  # [m/s] central-difference step for slopes of the blended curve


def exponential_mu(v_s, c, d, a, b):
    """mu(v_s) = sgn(v_s) (c e^(-a|v_s|) - d e^(-b|v_s|)) [-]; v_s in m/s."""
    w = np.abs(v_s)
    return np.sign(v_s) * (c * np.exp(-a * w) - d * np.exp(-b * w))


def exponential_peak(c: float, d: float, a: float, b: float) -> tuple[float, float]:
    """Closed-form peak of the exponential curve: (v_s* [m/s], mu*) with v_s* = ln(bd/ac)/(b-a)."""
    v_star = float(np.log(b * d / (a * c)) / (b - a))
    return v_star, float(exponential_mu(v_star, c, d, a, b))


def polach_mu(v_s, v_t, k_a, k_s, mu_0, big_a, big_b, kappa):
    """Polach (2005) longitudinal adhesion [-]; v_s creep speed, v_t train speed [m/s]."""
    w = np.abs(v_s)
    s = w / np.maximum(np.abs(v_t), 0.1)  # creep ratio; speed floored at 0.1 m/s near standstill
    f = mu_0 * ((1.0 - big_a) * np.exp(-big_b * w) + big_a)
    eps = kappa * s / f
    return np.sign(v_s) * (2.0 * f / np.pi) * (
        k_a * eps / (1.0 + (k_a * eps) ** 2) + np.arctan(k_s * eps))


def magic_mu(v_s, big_b, big_c, big_d, big_e):
    """Magic Formula mu = sgn(v_s) D sin(C atan(B w - E (B w - atan(B w)))), w = |v_s| [m/s]."""
    bw = big_b * np.abs(v_s)
    return np.sign(v_s) * big_d * np.sin(big_c * np.arctan(bw - big_e * (bw - np.arctan(bw))))


@dataclass(frozen=True)
class AdhesionModel:
    """One curve family of the registry: its rail conditions (parameter tuples), its formula
    mu(v_s, v_t, params), its id in the compiled plant (``plant_kernel.axle_mu``) and whether
    mu depends on the train speed at fixed creep speed."""

    name: str
    conditions: dict[str, tuple[float, ...]]
    formula: Callable[..., np.ndarray]
    kernel_id: int
    speed_dependent: bool
    summary: str


#: The adhesion-model registry: scenario validation, the simulator, the campaign and the
#: README's list all read it.
ADHESION_MODELS: dict[str, AdhesionModel] = {m.name: m for m in (
    AdhesionModel("exponential", EXPONENTIAL_CONDITIONS,
                  lambda v_s, v_t, p: exponential_mu(v_s, *p), 0, False,
                  "c e^(-a|v_s|) - d e^(-b|v_s|), paper Fig. 2"),
    AdhesionModel("polach", POLACH_CONDITIONS, lambda v_s, v_t, p: polach_mu(v_s, v_t, *p), 1,
                  True, "Polach (2005), longitudinal creep"),
    AdhesionModel("polach_steep", POLACH_STEEP_CONDITIONS,
                  lambda v_s, v_t, p: polach_mu(v_s, v_t, *p), 1, True,
                  "Polach (2005) with a stiff contact: peak at 0.3-2 % creep (low-speed dry "
                  "rail)"),
    AdhesionModel("magic", MAGIC_CONDITIONS, lambda v_s, v_t, p: magic_mu(v_s, *p), 2, False,
                  "Pacejka's Magic Formula over the creep speed"),
)}
MODELS = tuple(ADHESION_MODELS)


def adhesion_model(name: str) -> AdhesionModel:
    """The registered model ``name`` (ValueError naming the allowed ones)."""
    if name not in ADHESION_MODELS:
        raise ValueError(f"unknown adhesion model {name!r}; allowed: {', '.join(MODELS)}")
    return ADHESION_MODELS[name]


def conditions(model: str) -> tuple[str, ...]:
    """Names of the rail conditions the model knows."""
    return tuple(adhesion_model(model).conditions)


@dataclass(frozen=True)
class CurveParams:
    """Parameters of one model for every axle: an (n_params, n_axles) array."""

    model: str
    values: np.ndarray

    @classmethod
    def for_conditions(cls, model: str, names: list[str]) -> CurveParams:
        table = adhesion_model(model).conditions
        unknown = [n for n in names if n not in table]
        if unknown:
            raise ValueError(f"unknown rail condition {unknown[0]!r} for model {model!r}; "
                             f"allowed: {', '.join(table)}")
        return cls(model, np.array([table[n] for n in names], dtype=float).T)

    def mu(self, v_s: np.ndarray, v_t: float) -> np.ndarray:
        """Adhesion coefficient of each axle at creep speed v_s and train speed v_t [m/s]."""
        return ADHESION_MODELS[self.model].formula(v_s, v_t, self.values)


class BlendedCurve:
    """Per-axle blend mu = (1 - w) mu_from(v_s) + w mu_to(v_s) while a rail patch passes under
    the wheel (w from 0 to 1 over the blend length)."""

    def __init__(self, params_from: CurveParams, params_to: CurveParams, weight: np.ndarray):
        self.params_from = params_from
        self.params_to = params_to
        self.weight = weight
        self.settled = bool(np.all(weight >= 1.0))

    def mu(self, v_s: np.ndarray, v_t: float) -> np.ndarray:
        """Blended adhesion coefficient [-]."""
        if self.settled:
            return self.params_to.mu(v_s, v_t)
        w = self.weight
        return (1.0 - w) * self.params_from.mu(v_s, v_t) + w * self.params_to.mu(v_s, v_t)

    def slope(self, v_s: np.ndarray, v_t: float) -> np.ndarray:
        """d(mu)/d(v_s) [s/m] by central difference."""
        h = _DIFF_STEP
        return (self.mu(v_s + h, v_t) - self.mu(v_s - h, v_t)) / (2.0 * h)

    def d_mu_d_train_speed(self, v_s: np.ndarray, v_t: float) -> np.ndarray:
        """Partial d(mu)/d(v_t) at fixed v_s [s/m] (zero for the exponential model)."""
        if not ADHESION_MODELS[self.params_from.model].speed_dependent:
            return np.zeros_like(v_s)
        h = _DIFF_STEP
        return (self.mu(v_s, v_t + h) - self.mu(v_s, v_t - h)) / (2.0 * h)

    def d_mu_d_weight(self, v_s: np.ndarray, v_t: float) -> np.ndarray:
        """Partial d(mu)/d(w) of the blend [-]."""
        return self.params_to.mu(v_s, v_t) - self.params_from.mu(v_s, v_t)

    def peak(self, v_t: float, v_max: float = 20.0, n: int = 801
             ) -> tuple[np.ndarray, np.ndarray]:
        """Peak (v_s* [m/s], mu_max) of each axle's blended curve, by a grid search on
        0..v_max refined with one parabola step."""
        grid = np.linspace(0.0, v_max, n)[:, None]
        mus = self.mu(np.broadcast_to(grid, (n, self.weight.size)), v_t)
        i = np.clip(np.argmax(mus, axis=0), 1, n - 2)
        cols = np.arange(self.weight.size)
        y0, y1, y2 = mus[i - 1, cols], mus[i, cols], mus[i + 1, cols]
        denom = y0 - 2.0 * y1 + y2
        shift = np.where(denom < 0.0, 0.5 * (y0 - y2) / np.where(denom < 0.0, denom, 1.0), 0.0)
        v_star = grid[i, 0] + shift * (grid[1, 0] - grid[0, 0])
        return v_star, self.mu(v_star, v_t)
