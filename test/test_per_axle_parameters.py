"""Per-axle physical parameters (issue #30, item 2): ``motor_inertia``, ``wheel_radius`` and
``axle_load`` take one value or one per joint; each axle then runs exactly as an estimator
given its own values alone."""

from __future__ import annotations

import numpy as np
import pytest
from test_kernels import bag_arrays

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.estimator import AdhesionEstimator
from adhesion_sensor.core.parameters import effective_values, load_params_file, settings_from
from adhesion_sensor.tools.replay_run import replay

JOINTS = [f"axle_{i}_motor_joint" for i in range(1, 7)]
INERTIA = [40.0, 44.0, 40.0, 34.0, 40.0, 40.0]
RADIUS = [0.625, 0.61, 0.625, 0.59, 0.625, 0.64]
LOAD = [25000.0, 24000.0, 25000.0, 26000.0, 25000.0, 25500.0]


def values(params_file, **per_axle) -> dict:
    return {**load_params_file(params_file), "joints": JOINTS, **per_axle}


@pytest.fixture(scope="module")
def six(bags):
    return bag_arrays(bags / "six_axles", seconds=6.0)


def test_each_axle_runs_as_with_its_own_values(params_file, six):
    """Column i of the per-axle estimator equals column i of an estimator given axle i's
    values for every axle: the gains, the flag's r / R_g and the watch are per axle. mu is
    compared without the encoder-matched twin (a gain set): the twin's bandwidth is one for
    all axles, the lowest the axles need."""
    theta, torque, dt = six
    per_axle = {"motor_inertia": INERTIA, "wheel_radius": RADIUS, "axle_load": LOAD}
    for twin in (True, False):
        extra = {} if twin else {"gains.lag_compensation": 1.0}
        config = settings_from(values(params_file, **per_axle, **extra)).estimator
        out = AdhesionEstimator(config, 6, 1e-3, 50).run(theta, torque, dt)
        assert out[:, kn.PEAK].any()
        for i in (1, 3, 5):
            alone = settings_from(values(params_file, motor_inertia=INERTIA[i],
                                         wheel_radius=RADIUS[i], axle_load=LOAD[i],
                                         **extra)).estimator
            ref = AdhesionEstimator(alone, 6, 1e-3, 50).run(theta, torque, dt)
            rows = [kn.MU_DOT, kn.OUT_LOAD_DOT, kn.PEAK, kn.CONVERGED, kn.DIVERGED]
            if not twin:
                rows += [kn.MU, kn.OUT_LOAD]
            for row in rows:
                assert np.array_equal(out[:, row, i], ref[:, row, i]), (twin, i, row)
            if twin:     # the shared twin: mu within the encoder noise of axle i's own
                assert np.max(np.abs(out[1000:, kn.MU, i] - ref[1000:, kn.MU, i])) < 0.01


def test_mu_on_each_axles_values_in_closed_form(params_file):
    """At constant speed T_L = T_m, so mu_i = T_m R_g / (W_i g r_i) (eqs. (3), (9))."""
    config = settings_from(values(params_file, wheel_radius=RADIUS, axle_load=LOAD)).estimator
    m = 3000
    t = np.arange(m)[:, None] * 1e-3
    out = AdhesionEstimator(config, 6, 1e-3).run(40.0 * t + np.zeros(6), np.full((m, 6), 9000.0),
                                                 np.full((m, 6), 1e-3))
    expected = 9000.0 * 2.6 / (np.array(LOAD) * 9.81 * np.array(RADIUS))
    np.testing.assert_allclose(out[-1, kn.MU], expected, rtol=1e-6)


def test_replay_and_effective_values(bags, params_file):
    settings = settings_from(values(params_file, motor_inertia=INERTIA))
    effective = effective_values(settings)
    assert isinstance(effective["gains.k2"], list) and len(effective["gains.k2"]) == 6
    assert effective["gains.k2"][1] < effective["gains.k2"][0]        # k2 = rho T / J_m
    assert isinstance(effective["observer_bandwidth"], float)
    result = replay(bags / "six_axles", settings, keep_outputs=False)
    assert result.pipeline.gate.counts == {}


@pytest.mark.parametrize(("given", "message"), [
    ({"joints": [], "wheel_radius": RADIUS}, "so set joints too"),
    ({"wheel_radius": RADIUS[:4]}, "4 values for 6 joints"),
    ({"wheel_radius": [0.6, 0.6, 0.6, 0.6, 0.6, 50.0]}, "wheel_radius=50.0 is above"),
    ({"axle_load": []}, "one number per joint"),
    ({"motor_inertia": [40, 40, 40, 40, 40, "x"]}, "motor_inertia must be a finite number"),
])
def test_bad_per_axle_values_are_refused(params_file, given, message):
    with pytest.raises(ValueError, match=message):
        settings_from(values(params_file, **given))


def test_an_estimator_for_another_axle_count_is_refused(params_file):
    config = settings_from(values(params_file, wheel_radius=RADIUS)).estimator
    with pytest.raises(ValueError, match="6 values per joint for 4 axles"):
        AdhesionEstimator(config, 4, 1e-3)


def test_survey_events_take_each_joints_values(params_file):
    from adhesion_sensor.tools.survey import event_settings
    events = event_settings(values(params_file, motor_inertia=INERTIA))
    ratio = 2.6 * np.array(INERTIA) / (25000.0 * 9.81 * 0.625)
    assert list(events.joint_accel_to_mu) == JOINTS
    np.testing.assert_allclose(list(events.joint_accel_to_mu.values()), ratio)


def test_adhesion_params_writes_per_joint_values(tmp_path):
    from adhesion_sensor.tools.params_file import main
    out = tmp_path / "p.yaml"
    assert main(["--joints", *JOINTS, "--motor-inertia", "40", "--gear-ratio", "2.6",
                 "--wheel-radius", *map(str, RADIUS), "--axle-load", "25000",
                 "--out", str(out)]) == 0
    axle = settings_from(load_params_file(out)).estimator.axle
    assert list(axle.wheel_radius) == RADIUS and axle.motor_inertia == 40.0
