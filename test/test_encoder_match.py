"""The encoder-matched mu (gains rule 6): the encoder step learnt from the angles
(``kernels.encoder_steps``), the bandwidth rule (``gains.matched_bandwidth``), the blend of the
two observers (``kernels.take_matched``), and what it buys: a quieter mu on a coarse encoder,
less lag on a fine one, the flag and d(mu)/dt untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.estimator import AdhesionEstimator, EstimatorConfig
from adhesion_sensor.core.gains import MATCHED_NOISE, MATCHED_RANGE, matched_bandwidth

PHYSICAL = {"motor_inertia": 20.0, "gear_ratio": 5.0, "wheel_radius": 0.55,
            "axle_load": 22000.0}


def config(**extra) -> EstimatorConfig:
    return EstimatorConfig.from_parameters({**PHYSICAL, **extra})


def lattice(theta: np.ndarray, counts: int) -> np.ndarray:
    q = 2 * math.pi / counts
    return np.floor(theta / q) * q


def cut(rate: float, counts: int, seconds: float = 2.0):
    """(theta, torque) at ``rate`` of a torque cut 8000 -> 2000 N m over 20 ms at 1 s, the load
    torque following with a 60-ms lag, from 60 rad/s; integrated at 20 kHz, angles on an
    encoder of ``counts``; and the true mu."""
    fine = 20000.0
    t = np.arange(int(seconds * fine)) / fine
    torque = 8000.0 - 6000.0 * np.clip((t - 1.0) / 0.02, 0.0, 1.0)
    load = np.empty_like(t)
    load[0] = 8000.0
    for k in range(1, len(t)):
        load[k] = load[k - 1] + (torque[k] - load[k - 1]) / (0.06 * fine)
    speed = 60.0 + np.cumsum((torque - load) / PHYSICAL["motor_inertia"]) / fine
    theta = np.cumsum(speed) / fine
    every = int(fine / rate)
    mu = load * config().axle.mu_per_load_torque
    return (lattice(theta[::every], counts)[:, None], torque[::every, None], mu[::every],
            t[::every])


def run(cfg: EstimatorConfig, theta, torque, rate):
    est = AdhesionEstimator(cfg, theta.shape[1], 1e-3)
    return est, est.run(theta, torque, np.full(theta.shape, 1.0 / rate))


def test_the_encoder_step_is_learnt_from_the_lattice_and_only_from_one():
    rate, m = 1000.0, 600
    t = np.arange(m) / rate
    ramp = 40.0 * t + 3.0 * t ** 2
    w = np.zeros((len(kn.STEP_ROWS), 3))
    theta = np.column_stack([lattice(ramp, 1024), lattice(ramp + 0.1, 65536),
                             ramp + 1e-4 * np.random.default_rng(1).standard_normal(m)])
    stop = 0
    while stop < m:
        stop, _ = kn.encoder_steps(w, theta, np.full(theta.shape, 1 / rate),
                                   np.ones(theta.shape, bool), stop)
    est = AdhesionEstimator(config(), 3, 1e-3)
    est.steps = w
    assert est.encoder_step[:2] == pytest.approx([2 * math.pi / 1024, 2 * math.pi / 65536])
    assert np.isnan(est.encoder_step[2]), "angles off any lattice give no step"
    assert w[kn.PERIOD] == pytest.approx(np.full(3, 1e-3))
    still = AdhesionEstimator(config(), 1, 1e-3)
    still.run(np.full((200, 1), 1.5), np.zeros((200, 1)), np.full((200, 1), 1e-3))
    assert np.isnan(still.encoder_step[0]) and still.mu_bandwidth == 50.0


def test_the_matched_bandwidth_solves_the_noise_rule_within_its_limits():
    axle = config().axle
    h, q = 1e-3, 2 * math.pi / 4096
    w = matched_bandwidth(axle, q, h)
    assert MATCHED_RANGE[0] < w < MATCHED_RANGE[1]
    noise = axle.mu_per_load_torque * axle.motor_inertia * q * math.sqrt(h) * w ** 2.5
    assert noise == pytest.approx(MATCHED_NOISE)
    assert matched_bandwidth(axle, q / 4, h) > w > matched_bandwidth(axle, 4 * q, h)
    assert matched_bandwidth(axle, 1e-9, h) == MATCHED_RANGE[1]
    assert matched_bandwidth(axle, 1.0, h) == MATCHED_RANGE[0]
    assert matched_bandwidth(axle, 1e-9, 1 / 500.0) == 100.0        # 0.2 / h


@pytest.mark.parametrize("rate, counts", [(1000.0, 1024), (5000.0, 4096), (2000.0, 65536)])
def test_mu_noise_on_a_steady_run_is_about_the_rule_and_the_blend_keeps_the_quieter(rate,
                                                                                   counts):
    """Constant speed and torque: an observer at w_mu has a mu noise within the factor the
    rule states of N = 0.001 (or below it where w_mu is at its upper limit); the published mu
    (the blend, ``kernels.take_matched``) is as quiet as the quieter of the two observers."""
    m = int(6 * rate)
    theta = lattice(60.0 * np.arange(m) / rate + 0.123, counts)[:, None]
    torque = np.full((m, 1), 3000.0)
    est, out = run(config(), theta, torque, rate)
    assert est.mu_bandwidth != 50.0
    _, at_matched = run(config(observer_bandwidth=est.mu_bandwidth), theta, torque, rate)
    _, at_omega_o = run(config(observer_bandwidth=50.0), theta, torque, rate)
    noise = at_matched[m // 2:, kn.MU, 0].std()
    at_limit = est.mu_bandwidth == min(MATCHED_RANGE[1], 0.2 * rate)
    assert noise < 2.0 * MATCHED_NOISE and (at_limit or noise > 0.2 * MATCHED_NOISE)
    published = out[m // 2:, kn.MU, 0].std()
    assert published <= 1.1 * min(noise, at_omega_o[m // 2:, kn.MU, 0].std())


def test_after_a_standstill_start_the_blend_still_keeps_the_quieter():
    """Standing still the encoder step is not known and both observers are the same; the blend
    learns the noise of their difference only once they part (a noise level learnt as 0 from
    identical observers had left the published mu on the faster, noisier one for good)."""
    rate, m = 1000.0, 7000
    speed = np.clip(np.arange(m) / rate - 1.0, 0.0, 0.5) * 120.0          # 0 -> 60 rad/s
    theta = lattice(np.cumsum(speed) / rate + 0.123, 65536)[:, None]
    torque = np.full((m, 1), 3000.0)
    est, out = run(config(), theta, torque, rate)
    assert est.mu_bandwidth > 50.0 and est.matched_is_faster
    _, at_omega_o = run(config(observer_bandwidth=50.0), theta, torque, rate)
    _, at_matched = run(config(observer_bandwidth=est.mu_bandwidth), theta, torque, rate)
    steady = slice(3 * m // 5, m)
    quiet, loud = (x[steady, kn.MU, 0].std() for x in (at_omega_o, at_matched))
    assert loud > 1.5 * quiet
    assert out[steady, kn.MU, 0].std() <= 1.1 * quiet


def blended(slow, fast, rate):
    """``kernels.take_matched`` of two converged estimates of mu, the matched one faster."""
    m, rows = len(slow), len(kn.OUT_ROWS)
    out, matched = np.zeros((m, rows, 1)), np.zeros((m, rows, 1))
    out[:, kn.MU, 0], matched[:, kn.MU, 0] = slow, fast
    out[:, kn.CONVERGED] = matched[:, kn.CONVERGED] = 1.0
    kn.take_matched(out, matched, np.zeros((len(kn.BLEND_ROWS), 1)), np.full((m, 1), 1 / rate),
                    True)
    return out[:, kn.MU, 0]


def test_the_blend_takes_a_lead_that_stands_out_of_the_noise_and_nothing_else():
    """Steady: the quiet estimate. A lead of the fast one of 3 RMS of the noise of their
    difference, built up over 50 ms (within the raw band: the low-passed test takes it), and
    a sudden one of 10 RMS (the raw test takes it at once): the fast one."""
    rate, m = 1000.0, 4000
    rng = np.random.default_rng(5)
    slow = 0.1 + rng.normal(0.0, 2e-4, m)
    noise = rng.normal(0.0, 3e-4, m)
    sigma = np.hypot(2e-4, 3e-4)                   # RMS of the difference
    lead = np.zeros(m)
    lead[2000:2200] = 3.0 * sigma * np.minimum(np.arange(200) / 50.0, 1.0)
    lead[3000:3100] = 10.0 * sigma
    fast = slow + noise + lead
    published = blended(slow, fast, rate)
    steady = slice(1000, 2000)
    assert np.abs(published[steady] - slow[steady]).mean() < 0.1 * sigma
    for window in (slice(2080, 2200), slice(3002, 3100)):
        assert np.abs(published[window] - fast[window]).mean() < 0.25 * sigma, window


def test_the_flag_and_mu_dot_stay_those_of_the_omega_o_observer():
    theta, torque, _, _ = cut(1000.0, 65536)
    _, matched = run(config(), theta, torque, 1000.0)
    fixed_est, fixed = run(config(observer_bandwidth=50.0), theta, torque, 1000.0)
    assert fixed_est.mu_observer is None
    for row in (kn.MU_DOT, kn.PEAK, kn.CONVERGED, kn.ACCEL, kn.RESIDUAL):
        np.testing.assert_array_equal(matched[:, row], fixed[:, row])
    assert not np.array_equal(matched[:, kn.MU], fixed[:, kn.MU])


def test_a_fine_encoder_follows_a_torque_cut_closer_and_a_coarse_one_is_quieter():
    rate = 2000.0
    theta, torque, mu, t = cut(rate, 65536)
    window = (t > 1.0) & (t < 1.4)
    _, fixed = run(config(observer_bandwidth=50.0), theta, torque, rate)
    est, matched = run(config(), theta, torque, rate)
    assert est.mu_bandwidth > 100.0

    def rms(out):
        return np.sqrt(np.mean((out[window, kn.MU, 0] - mu[window]) ** 2))

    assert rms(matched) < 0.6 * rms(fixed)
    coarse = lattice(60.0 * np.arange(12000) / rate, 1024)[:, None]
    big = config(motor_inertia=60.0)
    quiet_est, quiet = run(big, coarse, np.full((12000, 1), 3000.0), rate)
    _, loud = run(EstimatorConfig.from_parameters({**PHYSICAL, "motor_inertia": 60.0,
                                                   "observer_bandwidth": 50.0}),
                  coarse, np.full((12000, 1), 3000.0), rate)
    assert quiet_est.mu_bandwidth < 50.0
    assert quiet[6000:, kn.MU, 0].std() < 0.7 * loud[6000:, kn.MU, 0].std()
