"""Baseline estimators: same interface as the SMO, each recovers a constant and a ramping load
on a closed-form plant, and is selectable by the ``estimator`` parameter."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.estimator import ESTIMATOR_NAMES, AdhesionEstimator
from adhesion_sensor.core.parameters import settings_from


def settings_for(name):
    return settings_from({"motor_inertia": 40.0, "gear_ratio": 2.6, "wheel_radius": 0.625,
                          "axle_load": 25000.0, "estimator": name})


@pytest.mark.slow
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
    with pytest.raises(ValueError, match="estimator must be one of smo, smo_implicit, dob, "
                                         "kalman, sto, sto_implicit"):
        settings_for("magic")


@pytest.mark.ros
def test_replay_selects_estimator(bags, params_file, tmp_path):
    from adhesion_sensor.tools.replay import run_replay
    report = run_replay(bags / "case2_torque_ramp", params_file, tmp_path / "k", plot=False,
                        estimator="kalman")
    assert report["metrics"]["axle_1_motor_joint"]["mu_rmse"] < 0.003


def test_implicit_root_solves_the_cubic_and_is_zero_inside_the_relay_set():
    """``implicit_root``: in the observer's 8 Newton steps, the positive root of
    s^3 + c2 s^2 + c1 s = target - c0 to machine precision for coefficients and roots over
    many decades, and 0 where target <= c0."""
    root = np.vectorize(kn.implicit_root)
    rng = np.random.default_rng(3)
    c2, c1, c0 = (10.0 ** rng.uniform(-9, 1, 2000) for _ in range(3))
    s_true = 10.0 ** rng.uniform(-6, 1, 2000)
    r = ((s_true + c2) * s_true + c1) * s_true
    s = root(r + c0, c2, c1, c0)
    residual = ((s + c2) * s + c1) * s - (r + c0 - c0)
    assert (np.abs(residual) <= 1e-12 * (r + c0)).all()
    well_posed = r > 1e-6 * c0       # where r + c0 - c0 keeps r's digits
    np.testing.assert_allclose(s[well_posed], s_true[well_posed], rtol=1e-8)
    inside = root(c0 * rng.uniform(0, 1, 2000), c2, c1, c0)
    assert (inside == 0.0).all()


def test_implicit_super_twisting_step_satisfies_its_implicit_equation():
    """Each step of ``sto_implicit`` ends where the backward-Euler equation puts it: the
    residual it reports is theta - z0 after the step, and the discontinuous term stays inside
    the relay's height (set-valued sign: |v2| <= l2 L) on exact and on noisy data."""
    from adhesion_sensor.core.baselines import STO_GAINS, ImplicitSuperTwistingObserver
    settings = settings_for("sto_implicit")
    est = AdhesionEstimator(settings.estimator, 1, 1e-3)
    observer = est.observer
    assert isinstance(observer, ImplicitSuperTwistingObserver)
    rng = np.random.default_rng(5)
    t = np.arange(0, 1.0, 1e-3)
    theta = 30.0 * t + 20.0 * t ** 2 + 2e-4 * rng.standard_normal(len(t)) * (t > 0.5)
    torque = 2000.0 + 800.0 * t
    height = STO_GAINS[2] * observer.lipschitz
    z0, z2 = observer.state[kn.S_Z0], observer.state[kn.S_Z2]
    for k in range(len(t)):
        z2_before = z2.copy()
        out = observer.step(theta[k:k + 1], torque[k:k + 1], np.full(1, 1e-3))
        np.testing.assert_allclose(out.residual, theta[k] - z0, atol=1e-9)
        if k > 2:
            assert abs(z2[0] - z2_before[0]) <= 1e-3 * height * (1 + 1e-12)


#: samples of the reference comparison below
REFERENCE_SAMPLES = 3000
#: the baselines against their plain-numpy reference (test/reference_baselines.py): the
#: largest difference allowed, relative to each output row's largest magnitude. The compiled
#: kernels call libm's exp and pow, numpy its own SIMD loops, chosen by the CPU's features:
#: each result may differ by a few units in the last place (numpy documents <= 4 ulp), so a
#: recursion that neither grows nor damps a rounding difference can part by
#: 4 eps per sample (eps: float64's 2.2e-16), REFERENCE_SAMPLES x 4 eps = 2.7e-12 at most;
#: the DOB and the super-twisting observer are such recursions. The Kalman filter's covariance
#: spans 26 decades, so the kernel's exact discretisation and the reference's Van Loan series
#: part at about 1e-8; the implicit observer's cube root at about 1e-12.
ROUNDING = REFERENCE_SAMPLES * 4 * np.finfo(float).eps
REFERENCE_TOLERANCE = {"dob": ROUNDING, "kalman": 1e-6, "sto": ROUNDING, "sto_implicit": 1e-9}


@pytest.mark.parametrize("name", sorted(REFERENCE_TOLERANCE))
def test_compiled_baselines_equal_their_numpy_reference(name):
    """Each compiled baseline (``kernels.baselines`` in ``kernels.estimator_run``) gives the
    plain-numpy reference's outputs on a noisy, jittered three-axle block with inactive
    samples, its peak flag and divergence watch included."""
    import reference_baselines

    from adhesion_sensor.core.estimator import _flag_physics, estimator_class
    from adhesion_sensor.core.observer import DivergenceWatch
    from adhesion_sensor.core.peak import PeakFlag

    config = settings_for(name).estimator
    gains = config.gains(1e-3)
    rng = np.random.default_rng(11)
    m, n = REFERENCE_SAMPLES, 3
    t = np.arange(m)[:, None] * 1e-3
    theta = 20.0 * t + 0.5 * t ** 2 + rng.normal(0.0, 1e-4, (m, n))
    torque = 5000.0 + 3000.0 * np.sin(3.0 * t) + rng.normal(0.0, 20.0, (m, n))
    dt = 1e-3 + rng.normal(0.0, 2e-5, (m, n))
    active = rng.random((m, n)) > 0.02
    outputs = []
    compiled_class = estimator_class(name)
    for cls in (compiled_class, getattr(reference_baselines, compiled_class.__name__)):
        flag = PeakFlag(config.flag, n, *_flag_physics(config, gains))
        outputs.append(cls(config.axle, gains, n).run(theta, torque, dt, active, flag,
                                                       DivergenceWatch(np.zeros(n), 50)))
    compiled, reference = outputs
    scale = np.abs(reference).max(axis=(0, 2), keepdims=True)
    assert (np.abs(compiled - reference) <= REFERENCE_TOLERANCE[name] * scale).all()
    assert reference[:, kn.CONVERGED].mean() > 0.9


@pytest.mark.slow
def test_implicit_discretisation_removes_the_numerical_chattering_of_the_explicit_one():
    """On exact samples of a load ramping at 5200 N m/s the explicit super-twisting observer's
    rate estimate chatters (README: hundreds of % dmu/dt error at 1 kHz); the implicit one
    settles on the ramp within 0.1 %."""
    t = np.arange(0, 3.0, 1e-3)
    spread = {}
    for name in ("sto", "sto_implicit"):
        est = AdhesionEstimator(settings_for(name).estimator, 1, 1e-3)
        rates = []
        for k in range(len(t)):
            out = est.step(np.array([30.0 * t[k]]), np.array([500.0 + 5200.0 * t[k]]),
                           np.full(1, 1e-3))
            rates.append(out.estimate.load_torque_dot[0])
        tail = np.array(rates[-1000:])
        spread[name] = np.abs(tail - 5200.0).max()
    assert spread["sto_implicit"] < 5.2
    assert spread["sto"] > 50 * spread["sto_implicit"]
