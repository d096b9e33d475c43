"""Baseline estimators: same interface as the SMO, each recovers a constant and a ramping load
on a closed-form plant, and is selectable by the ``estimator`` parameter."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core.estimator import ESTIMATOR_NAMES, AdhesionEstimator
from adhesion_sensor.core.parameters import settings_from


def settings_for(name):
    return settings_from({"motor_inertia": 40.0, "gear_ratio": 2.6, "wheel_radius": 0.625,
                          "axle_load": 25000.0, "estimator": name})


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_constant_and_ramping_load(name):
    est = AdhesionEstimator(settings_for(name).estimator, 2, 1e-3)
    t = np.arange(0, 3.0, 1e-3)
    loads = np.stack([np.full_like(t, 2500.0), 500.0 + 5200.0 * t], axis=1)
    theta = np.outer(30.0 * t, [1.0, 1.0])        # no acceleration: T_m = T_L
    for k in range(len(t)):
        out = est.step(theta[k], loads[k], np.full(2, 1e-3))
    e = out.estimate
    assert out.valid.all()
    # the super-twisting observer's discretised sign() chatters: a bias of about 2 %
    tol = 0.03 if name == "sto" else 0.01
    assert e.load_torque[0] == pytest.approx(2500.0, rel=tol)
    assert e.load_torque[1] == pytest.approx(loads[-1, 1], rel=2 * tol)
    # its filtered switching term is a poor rate estimate at 1 kHz (README accuracy table)
    assert e.load_torque_dot[1] == pytest.approx(5200.0, rel=0.5 if name == "sto" else 0.02)
    assert e.motor_speed[0] == pytest.approx(30.0, abs=0.05)


def test_one_registry_feeds_every_place_that_names_estimators():
    """The ``estimator`` parameter's description, the replay's ``--estimator`` choices and the
    estimator built all come from ``estimator.ESTIMATORS``."""
    from adhesion_sensor.core.estimator import ESTIMATORS, estimator_class
    from adhesion_sensor.core.parameters import SPEC_BY_NAME
    from adhesion_sensor.tools.replay import main

    description = SPEC_BY_NAME["estimator"].description
    for entry in ESTIMATORS:
        assert f"{entry.name}: {entry.summary}" in description
        est = AdhesionEstimator(settings_for(entry.name).estimator, 1, 1e-3)
        assert type(est.observer) is estimator_class(entry.name)
        assert type(est.observer).__name__ == entry.cls
    with pytest.raises(SystemExit) as refused:
        main(["bag", "--params-file", "p.yaml", "--out", "o", "--estimator", "magic"])
    assert refused.value.code == 2


def test_unknown_estimator_is_refused():
    with pytest.raises(ValueError, match="estimator must be one of smo, dob, kalman, sto"):
        settings_for("magic")


def test_replay_selects_estimator(bags, params_file, tmp_path):
    from adhesion_sensor.tools.replay import run_replay
    report = run_replay(bags / "case2_torque_ramp", params_file, tmp_path / "k", plot=False,
                        estimator="kalman")
    assert report["metrics"]["axle_1_motor_joint"]["mu_rmse"] < 0.003
