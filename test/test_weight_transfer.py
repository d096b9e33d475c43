"""Weight transfer in the observer (issue #30, item 3): with ``load_transfer`` given, each
axle's mu is taken on its dynamic normal load (``kernels.weight_transfer``)."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.estimator import AdhesionEstimator
from adhesion_sensor.core.parameters import load_params_file, settings_from
from adhesion_sensor.tools.replay_report import build_metrics
from adhesion_sensor.tools.replay_run import replay
from adhesion_sim.scenario import load_scenario

JOINTS = ["a", "b", "c", "d"]
TRANSFER = [-8.0, -2.0, 2.0, 8.0]          # [kg/kN], a Bo-Bo's pattern


def estimator(params_file, transfer=TRANSFER) -> AdhesionEstimator:
    values = {**load_params_file(params_file), "joints": JOINTS, "load_transfer": transfer}
    return AdhesionEstimator(settings_from(values).estimator, 4, 1e-3)


def run_ramp(est, torque0, rate, seconds=3.0):
    """Every axle at constant speed (no acceleration: T_L = T_m) under torques ramping from
    ``torque0`` [N m] (per axle) at ``rate`` [N m/s]; the outputs of the last second."""
    m = int(seconds * 1e3)
    t = np.arange(m)[:, None] * 1e-3
    theta = 40.0 * t + np.zeros(4)
    torque = torque0 + rate * t
    out = est.run(theta, torque, np.full((m, 4), 1e-3))
    return t[-1000:, 0], torque[-1000:], out[-1000:]


def test_mu_on_the_dynamic_load_in_closed_form(params_file):
    """At constant speed T_L = T_m, so F = sum T_m R_g / r and mu_i = T_m,i R_g / (r g N_i),
    N_i = W + c_i F / 1000 (eqs. (3), (9)); without a transfer mu is on the static load."""
    cfg = load_params_file(params_file)
    k = cfg["gear_ratio"] / cfg["wheel_radius"]
    torque0 = np.array([9000.0, 11000.0, 10000.0, 12000.0])
    _, torque, out = run_ramp(estimator(params_file), torque0, 0.0)
    force = (torque[-1] * k).sum()
    load = cfg["axle_load"] + np.array(TRANSFER) * force / 1000.0
    expected = torque[-1] * k / (load * 9.81)
    np.testing.assert_allclose(out[-1, kn.MU], expected, rtol=1e-6)
    _, _, static = run_ramp(estimator(params_file, []), torque0, 0.0)
    np.testing.assert_allclose(static[-1, kn.MU], torque[-1] * k / (cfg["axle_load"] * 9.81),
                               rtol=1e-6)
    assert abs(out[-1, kn.MU, 0] / static[-1, kn.MU, 0] - 1.0) > 0.05   # the leading axle


def test_mu_dot_is_the_derivative_of_mu(params_file):
    """On a torque ramp d(mu)/dt carries the load's own change c_i dF/dt: it equals the slope
    of the published mu, not R_g / (r g N_i) dT_L/dt alone."""
    cfg = load_params_file(params_file)
    t, torque, out = run_ramp(estimator(params_file), np.full(4, 6000.0), 2000.0)
    slope = np.polyfit(t[-500:], out[-500:, kn.MU], 1)[0]
    mu_dot = out[-500:, kn.MU_DOT].mean(axis=0)
    np.testing.assert_allclose(mu_dot, slope, rtol=1e-2)
    # without the load's own change mu_i s_i dF/dt / rho_i (s_i = c_i / (1000 W), F at
    # constant speed sum T_m R_g / r) it would miss the slope by more than 5 %
    k = cfg["gear_ratio"] / cfg["wheel_radius"]
    share = np.array(TRANSFER) / (1000.0 * cfg["axle_load"])
    ratio = 1.0 + share * torque[-250].sum() * k
    without = mu_dot + out[-250, kn.MU] * share * 4 * k * 2000.0 / ratio
    assert np.all(np.abs(without[[0, 3]] / slope[[0, 3]] - 1.0) > 0.05)
    assert slope[0] > slope[3] * 1.1        # the unloading axle's mu rises faster


@pytest.mark.parametrize("est", ["smo", "kalman"])
def test_weight_transfer_bag_per_axle_mu(bags, params_file, est):
    """The bag of a Bo-Bo under 200 kN: with its coefficients given every axle's mu RMSE is
    <= 0.003 (the issue's bar 0.005); without, the end axles read 0.012-0.014 off."""
    scenario = load_scenario("weight_transfer_bobo")
    base = {**load_params_file(params_file), "estimator": est}

    def worst(values) -> tuple[float, float]:
        result = replay(bags / "weight_transfer_bobo", settings_from(values),
                        keep_outputs=False)
        rmse = [m["mu_rmse"] for m in build_metrics(result.series, result.truth).values()]
        return max(rmse), min(rmse)

    given = worst({**base, "joints": list(scenario.joints),
                   "load_transfer": list(scenario.vehicle.load_transfer)})
    static = worst(base)
    assert given[0] <= 0.003, given
    assert static[0] >= 0.01, static       # the metric sees a missing transfer


@pytest.mark.parametrize(("values", "message"), [
    ({"load_transfer": [-8.0, 8.0]}, "so set joints too"),
    ({"joints": JOINTS, "load_transfer": [-8.0, 8.0]}, "2 values for 4 joints"),
    ({"joints": JOINTS, "load_transfer": [-8.0, 8.0, float("nan"), 0.0]}, "finite number"),
    ({"joints": JOINTS, "load_transfer": "-8 8"}, "list of numbers"),
    ({"joints": JOINTS, "load_transfer": [-30.0, 0.0, 0.0, 30.0]}, "more than 50%"),
])
def test_bad_load_transfer_is_refused(params_file, values, message):
    with pytest.raises(ValueError, match=message):
        settings_from({**load_params_file(params_file), **values})


def test_no_transfer_is_the_static_estimator(bags, params_file, settings):
    """Zeros, like none, leave every output as it was (the kernel skips the step)."""
    zeros = settings_from({**load_params_file(params_file), "joints": ["axle_1_motor_joint"],
                           "load_transfer": [0.0]})
    a = replay(bags / "case1_dry_to_wet", settings, keep_outputs=False).series
    b = replay(bags / "case1_dry_to_wet", zeros, keep_outputs=False).series
    for joint in a:
        assert np.array_equal(a[joint].mu, b[joint].mu)
        assert np.array_equal(a[joint].mu_dot, b[joint].mu_dot)


def test_adhesion_params_writes_the_transfer(tmp_path, capsys):
    from adhesion_sensor.tools.params_file import main
    common = ["--joints", *JOINTS, "--motor-inertia", "40", "--gear-ratio", "2.6",
              "--wheel-radius", "0.625", "--axle-load", "25000"]
    out = tmp_path / "p.yaml"
    assert main([*common, "--load-transfer", *map(str, TRANSFER), "--out", str(out)]) == 0
    settings = settings_from(load_params_file(out))
    assert settings.estimator.axle.load_transfer == tuple(TRANSFER)
    assert main([*common, "--load-transfer", "-8", "8", "--out", str(tmp_path / "q.yaml")]) == 2
    assert "2 values for 4 joints" in capsys.readouterr().err
