"""Accuracy on the shipped scenario bags and at 20 kHz (issue #4, item 7).

Scoring: 1 kHz samples from 0.5 s on, the 0.2 s after an abrupt rail change excluded
(``adhesion_sensor.core.metrics``). The node path is checked against the same replay sample for
sample in test_nodes.py, so these figures hold for both.
"""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core.estimator import AdhesionEstimator
from adhesion_sensor.core.metrics import axle_metrics, score_mask
from adhesion_sensor.tools.replay_report import build_metrics
from adhesion_sensor.tools.replay_run import replay
from adhesion_sim.scenario import load_scenario
from adhesion_sim.simulation import Simulation

NOISE_FREE = ["case1_dry_to_wet", "case2_torque_ramp", "ramp_past_peak", "wet_recovery",
              "six_axles"]
_CACHE: dict = {}


def replayed(bags, settings, name):
    if name not in _CACHE:
        result = replay(bags / name, settings)
        assert result.pipeline.gate.counts == {}, "shipped bags are clean"
        _CACHE[name] = (result.series, build_metrics(result.series, result.truth))
    return _CACHE[name]


def metrics_of(bags, settings, name):
    return replayed(bags, settings, name)[1]


@pytest.mark.parametrize("name", NOISE_FREE)
def test_noise_free_mu_rmse(bags, settings, name):
    for joint, m in metrics_of(bags, settings, name).items():
        assert m["mu_rmse"] <= 0.003, f"{name} {joint}: mu RMSE {m['mu_rmse']:.5f}"


def test_case2_mu_dot_error_within_5_percent(bags, settings):
    m = metrics_of(bags, settings, "case2_torque_ramp")["axle_1_motor_joint"]
    assert m["mu_dot_relative_error"] <= 0.05
    assert m["false_rises"] == 0


def test_noisy_sensors(bags, settings):
    m = metrics_of(bags, settings, "noisy_sensors")["axle_1_motor_joint"]
    assert m["mu_rmse"] <= 0.006
    assert m["mu_dot_relative_error"] <= 0.15


@pytest.mark.parametrize("name", ["case2_torque_ramp", "noisy_sensors"])
def test_flag_never_rises_in_case2(bags, settings, name):
    series = replayed(bags, settings, name)[0]
    assert len(series["axle_1_motor_joint"].peak) == 6000
    assert not any(series["axle_1_motor_joint"].peak)


@pytest.mark.parametrize("name", ["ramp_past_peak", "case1_dry_to_wet", "six_axles"])
def test_flag_rises_within_100_ms_of_negative_slope(bags, settings, name):
    for joint, m in metrics_of(bags, settings, name).items():
        assert m["slope_negative_at"] is not None, f"{joint} never passes the peak"
        assert m["flag_rise_delay"] is not None and 0.0 <= m["flag_rise_delay"] <= 0.1, (
            f"{name} {joint}: {m['flag_rise_delay']}")


def test_flag_clears_within_200_ms_of_readhesion(bags, settings):
    m = metrics_of(bags, settings, "wet_recovery")["axle_1_motor_joint"]
    assert m["flag_rise_delay"] <= 0.1
    assert m["readhesion_at"] is not None
    assert m["flag_clear_delay"] is not None and m["flag_clear_delay"] <= 0.2


def run_direct(settings, name, rate, duration=None):
    """Simulation straight into the estimator (no bag) at ``rate`` Hz."""
    sc = load_scenario(name, publish_rate=rate, duration=duration)
    est = AdhesionEstimator(settings.estimator, sc.n_axles, 1.0 / rate)
    rows = []
    for s in Simulation(sc).run():
        out = est.step(s.motor_angle, s.motor_torque, np.full(sc.n_axles, 1.0 / rate))
        rows.append((s.time, s.truth.mu[0], s.truth.mu_dot[0], s.truth.slope[0],
                     s.truth.rail_condition[0], out.estimate.mu[0], out.estimate.mu_dot[0],
                     out.peak[0]))
    t, mu, md, sl, lab, emu, emd, flag = map(list, zip(*rows))
    t = np.array(t)
    return axle_metrics(t, np.array(mu), np.array(md), np.array(sl), np.array(emu),
                        np.array(emd), np.array(flag), score_mask(t, [[x] for x in lab], 0))


@pytest.mark.slow
@pytest.mark.parametrize("name, duration", [("case2_torque_ramp", 3.0),
                                            ("case1_dry_to_wet", 3.5),
                                            ("wet_recovery", None)])
def test_same_figures_at_20_khz(settings, name, duration):
    m = run_direct(settings, name, 20_000.0, duration)
    assert m.mu_rmse <= 0.003
    if name == "case2_torque_ramp":
        assert m.mu_dot_relative_error <= 0.05 and m.false_rises == 0
    else:
        assert 0.0 <= m.flag_rise_delay <= 0.1
    if name == "wet_recovery":
        assert m.flag_clear_delay <= 0.2


def test_defaults_generalise_to_another_vehicle_and_curve():
    """A lighter locomotive (20 t, r = 0.5 m, R_g = 4.5, J_m = 8 kg m^2) on Polach's curve at
    2 kHz with an 8192-count encoder and 0.5 % torque noise: only the four physical parameters
    are given to the estimator."""
    from adhesion_sensor.core.parameters import settings_from
    from adhesion_sim.scenario import parse_scenario

    veh = {"axle_load": 20000.0, "wheel_radius": 0.5, "gear_ratio": 4.5, "motor_inertia": 8.0,
           "train_mass_per_axle": 40000.0}
    mu_per = veh["gear_ratio"] / (veh["axle_load"] * 9.81 * veh["wheel_radius"])
    sc = parse_scenario({
        "duration": 9.0, "vehicle": veh, "publish_rate": 2000.0, "adhesion_model": "polach",
        "initial_speed": 20.0, "torque": {"type": "ramp", "rate": 0.05 / mu_per},
        "sensors": {"encoder_counts": 8192, "torque_noise_relative": 0.005, "seed": 3}})
    settings = settings_from({k: veh[k] for k in ("axle_load", "wheel_radius", "gear_ratio",
                                                  "motor_inertia")})
    est = AdhesionEstimator(settings.estimator, 1, 1.0 / 2000.0)
    rows = []
    for s in Simulation(sc).run():
        out = est.step(s.motor_angle, s.motor_torque, np.full(1, 1.0 / 2000.0))
        rows.append((s.time, s.truth.mu[0], s.truth.mu_dot[0], s.truth.slope[0],
                     out.estimate.mu[0], out.estimate.mu_dot[0], out.peak[0]))
    t, mu, md, sl, emu, emd, flag = (np.array(c) for c in zip(*rows))
    m = axle_metrics(t, mu, md, sl, emu, emd, flag.astype(bool), score_mask(t, None, 0))
    assert m.mu_rmse <= 0.003
    assert m.slope_negative_at is not None and 0.0 <= m.flag_rise_delay <= 0.1


def test_axle_load_error_scales_mu_and_inertia_error_matters_only_in_acceleration(bags,
                                                                                  params_file):
    """What the parameter-error benchmark rests on: the observer's W enters mu = R_g T_L /
    (W g r) (eq. 9) as a scale, so W 10 % high reads mu 1/1.1 low; its J_m enters only through
    J_m d(omega)/dt (eq. 3), so 20 % off barely moves mu on a slow torque ramp."""
    from adhesion_sensor.core.parameters import load_params_file, settings_from

    def late_mu(**scale) -> np.ndarray:
        params = load_params_file(params_file)
        for name, factor in scale.items():
            params[name] *= factor
        result = replay(bags / "case2_torque_ramp", settings_from(params))
        s = next(iter(result.series.values()))
        return np.array(s.mu)[np.array(s.stamp) > 1.0]

    nominal = late_mu()

    def ratio(**scale) -> float:
        return float(np.median(late_mu(**scale) / nominal))

    assert ratio(axle_load=1.1) == pytest.approx(1 / 1.1, rel=1e-4)
    assert ratio(axle_load=0.9) == pytest.approx(1 / 0.9, rel=1e-4)
    assert ratio(motor_inertia=1.2) == pytest.approx(1.0, abs=5e-3)
