"""A commissioning run for the simulator: what ``adhesion-calibrate`` needs to measure J_m and
the wheel radius (docs/locomotive.md, step 4), for any vehicle.

COAST seconds coasting from SPEED with GNSS (GNSS_NOISE RMS per axis at 10 Hz), for r; then a
slip test on a wet section, for J_m: the torque SLIP above the wet peak (taken at SLOWEST, and
with the torque that accelerates the train with the wheel), CUTS cuts of CUT of the torque for
CUT_LENGTH every CUT_PERIOD while the wheels slip, eased off. ``adhesion-make-bags
--commissioning PARAMS.yaml`` records it for the vehicle of an observer params file; the
calibration benchmark (``tools/calibration_bench.py``) for every campaign vehicle.
"""

from __future__ import annotations

import numpy as np

from adhesion_sim.adhesion_curves import BlendedCurve, CurveParams

COAST = 50.0        # [s] coasting with GNSS
SPEED = 30.0        # [m/s] at the start
GNSS_NOISE = 2.0    # [m] RMS per axis
SLIP = 1.15         # [-] slip-test torque over the wet peak (with the train's acceleration)
SLOWEST = 15.0      # [m/s] the wet peak taken at this speed (the coast ends above it)
CUTS = 12           # torque cuts in the slip test
CUT = 0.2           # [-] share of the torque each cut takes off
CUT_LENGTH = 0.25   # [s] each cut, and the slip between two cuts: every edge is more than
CUT_PERIOD = 0.5    # [s] calibration.WINDOW from the next, so each gives a J_m window


def commissioning(vehicle: dict, model: str, coast: float = COAST, speed: float = SPEED,
                  seed: int = 0) -> dict:
    """The commissioning part of a scenario mapping for ``vehicle`` (a scenario's vehicle
    section) on adhesion curve family ``model``: ``coast`` seconds coasting from ``speed``
    [m/s] with GNSS, then the slip test on a wet section (module docstring)."""
    per_mu = vehicle["axle_load"] * 9.81 * vehicle["wheel_radius"] / vehicle["gear_ratio"]
    # the wet peak at the slowest speed the coast may end at (the peak grows as the train
    # slows), and the torque that accelerates the train with the wheel (a light engine's
    # wheels otherwise stay on the stable branch): J_m (R_g / r)^2 / train mass per axle
    train = vehicle.get("train_mass_per_axle") or vehicle["axle_load"]
    carried = vehicle["motor_inertia"] * (vehicle["gear_ratio"] / vehicle["wheel_radius"]) ** 2
    slip = SLIP * peak_mu(model, "wet", SLOWEST) * per_mu * (1.0 + carried / train)
    cut = (1.0 - CUT) * slip
    t = coast
    points = [[0.0, 0.0], [t, 0.0], [t + 0.5, slip], [t + 1.0, slip]]
    t += 1.0
    for _ in range(CUTS):
        points += [[t + 0.01, cut], [t + CUT_LENGTH, cut], [t + CUT_LENGTH + 0.01, slip],
                   [t + CUT_PERIOD, slip]]
        t += CUT_PERIOD
    points += [[t + 0.3, 0.0], [t + 3.0, 0.0]]
    return {"duration": t + 3.0, "publish_from": 0.0, "initial_speed": speed,
            "gradient": 0.0, "vehicle": vehicle, "adhesion_model": model,
            "torque": {"type": "piecewise_linear",
                       "points": [[round(a, 3), round(b, 1)] for a, b in points]},
            "rail": {"initial": "dry", "blend_length": 0.5,
                     "changes": [{"condition": "wet", "at_time": coast - 0.5}]},
            "route": {"start": [48.0, 11.0], "heading": 60.0, "noise": GNSS_NOISE,
                      "rate": 10.0, "seed": seed}}


def peak_mu(model: str, condition: str, speed: float) -> float:
    """The peak mu of curve family ``model`` on rail ``condition`` at train speed ``speed``
    [m/s] (at least 1 m/s)."""
    params = CurveParams.for_conditions(model, [condition])
    return float(BlendedCurve(params, params, np.ones(1)).peak(max(speed, 1.0))[1][0])


#: the observer parameters a commissioning scenario takes for its vehicle
VEHICLE_PARAMETERS = ("motor_inertia", "gear_ratio", "wheel_radius", "axle_load",
                      "train_mass_per_axle")


def commissioning_scenario(params: dict, model: str = "polach", rate: float = 1000.0,
                           encoder_counts: int = 4096) -> dict:
    """A commissioning scenario mapping (YAML-ready, named ``commissioning``) for the vehicle
    of the flat observer parameters ``params`` (its joints, or one axle; one value per
    parameter: per-joint lists are averaged), on curve family ``model``, recorded at ``rate``
    [Hz] with an encoder of ``encoder_counts`` per motor turn and 1 % torque noise."""
    vehicle = {}
    for name in VEHICLE_PARAMETERS:
        value = params.get(name)
        if value:
            vehicle[name] = float(np.mean(value))
    joints = list(params.get("joints") or [])
    return {"name": "commissioning", "description": "commissioning run: coast with GNSS, then "
            "a slip test with torque cuts (adhesion_sim/commissioning.py)",
            **({"axles": joints} if joints else {"n_axles": 1}), "publish_rate": rate,
            **commissioning(vehicle, model),
            "sensors": {"encoder_counts": encoder_counts, "torque_noise_relative": 0.01}}
