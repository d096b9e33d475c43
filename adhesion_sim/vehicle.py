"""Physical parameters of the simulated locomotive (SI units, REP-103)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

GRAVITY = 9.81  # [m/s^2]


@dataclass(frozen=True)
class Vehicle:
    """Heavy-haul locomotive, HXD1-like, per axle unless stated.

    Defaults: 25 t axle load and r = 0.625 m (1250 mm wheels) as on the HXD1. The paper gives no
    gear ratio or inertia; R_g = 2.6 is chosen so that its Case 1 (T_m = 6500 N*m on dry rail)
    gives mu = R_g T_m / (W g r) = 0.110 as in its Fig. 4 (the HXD1's own ratio, about 6.2, would
    give 0.26). J_m = 40 kg*m^2 is the motor-shaft equivalent of rotor and pinion (about 15) plus
    wheelset and gear wheel (about 170 kg*m^2 reflected through R_g^2). train_mass_per_axle is
    the axle's share of the whole train (locomotive plus hauled load); Davis drag per axle share
    a + b v + c v^2 is 2 kN + 30 N/(m/s) v + 6 N/(m/s)^2 v^2, i.e. about 20 N/t at rest.
    load_transfer: weight transfer, per axle (axle 0 leads) the load it gains [kg] per kN of
    the locomotive's total adhesion force (signed: braking reverses it); empty: none. The
    values sum to 0 (weight moves between axles); ``weight_transfer`` gives Bo-Bo and Co-Co
    patterns.
    """

    axle_load: float = 25_000.0           # W [kg]
    wheel_radius: float = 0.625           # r [m]
    gear_ratio: float = 2.6               # R_g [-]
    motor_inertia: float = 40.0           # J_m [kg m^2], at the motor shaft
    train_mass_per_axle: float = 100_000.0  # M / n_axles [kg]
    davis_a: float = 2000.0               # [N] per axle share
    davis_b: float = 30.0                 # [N/(m/s)] per axle share
    davis_c: float = 6.0                  # [N/(m/s)^2] per axle share
    gravity: float = GRAVITY              # g [m/s^2]
    axle_spacing: float = 2.0             # [m] between consecutive axles along the train
    load_transfer: tuple[float, ...] = ()  # [kg/kN] per axle; () = no weight transfer

    def __post_init__(self) -> None:
        transfer = self.load_transfer
        if not isinstance(transfer, (list, tuple)) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                for x in transfer):
            raise ValueError(f"vehicle.load_transfer must be a list of finite numbers [kg per "
                             f"kN], got {transfer!r}")
        object.__setattr__(self, "load_transfer", tuple(float(x) for x in transfer))
        if abs(sum(transfer)) > 1e-6 * max(1.0, sum(abs(x) for x in transfer)):
            raise ValueError(f"vehicle.load_transfer must sum to 0 (weight moves between "
                             f"axles), got {sum(transfer):g} kg/kN")
        for f in fields(self):
            if f.name == "load_transfer":
                continue
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) \
                    or not math.isfinite(value):
                raise ValueError(f"vehicle.{f.name} must be a finite number, got {value!r}")
            if f.name.startswith("davis_") or f.name == "axle_spacing":
                if value < 0:
                    raise ValueError(f"vehicle.{f.name} must be >= 0, got {value}")
            elif value <= 0:
                raise ValueError(f"vehicle.{f.name} must be > 0, got {value}")

    @property
    def normal_force(self) -> float:
        """Axle load W g [N]."""
        return self.axle_load * self.gravity

    @property
    def mu_per_load_torque(self) -> float:
        """R_g / (W g r): mu per N*m of motor load torque, paper eq. (9) [1/(N m)]."""
        return self.gear_ratio / (self.normal_force * self.wheel_radius)

    def transfer_shares(self, n_axles: int) -> np.ndarray:
        """Per axle, the normal force it gains per N of total adhesion force [-] (g x
        load_transfer / 1000); empty without weight transfer."""
        if not self.load_transfer:
            return np.zeros(0)
        if len(self.load_transfer) != n_axles:
            raise ValueError(f"vehicle.load_transfer has {len(self.load_transfer)} values for "
                             f"{n_axles} axles")
        return np.asarray(self.load_transfer) * self.gravity / 1000.0

    def davis_drag(self, speed: float, n_axles: int) -> float:
        """Davis running resistance F_d(v_t) of the train [N], opposing the motion."""
        direction = math.tanh(speed / 0.05)  # smooth sign near standstill
        return n_axles * (direction * self.davis_a + self.davis_b * speed
                          + self.davis_c * speed * abs(speed))


def weight_transfer(arrangement: str, body: float, bogie: float) -> tuple[float, ...]:
    """load_transfer [kg/kN] of a Bo-Bo or Co-Co locomotive (axle 0 leads): in traction the
    body pitches back, each axle of the front bogie losing ``body`` and each of the rear one
    gaining it, and within each bogie the leading axle loses ``bogie``, the trailing one gains
    it (a Co-Co's middle axles neither)."""
    if arrangement == "Bo-Bo":
        pattern = (-bogie, bogie)
    elif arrangement == "Co-Co":
        pattern = (-bogie, 0.0, bogie)
    else:
        raise ValueError(f"arrangement must be Bo-Bo or Co-Co, got {arrangement!r}")
    return tuple([-body + x for x in pattern] + [body + x for x in pattern])
