"""Cascaded SMO on closed-form plants: convergence, ramps, initial errors, axles, variable dt."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.gains import AxleParameters, design_gains
from adhesion_sensor.core.observer import CascadedSMO, relay

AXLE = AxleParameters(motor_inertia=40.0, gear_ratio=2.6, wheel_radius=0.625, axle_load=25000.0)
J = AXLE.motor_inertia


def observer(n=1, rate=1000.0):
    return CascadedSMO(AXLE, design_gains(AXLE, 1.0 / rate), n)


def run_closed_form(obs, t, theta, torque):
    out = []
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    for k in range(len(t)):
        out.append(obs.step(np.atleast_1d(theta[k]), np.atleast_1d(torque[k]),
                            np.atleast_1d(dt[k])))
    return out


def test_relay_is_the_paper_approximation():
    e = np.array([-2.0, 0.0, 1e-6, 5.0])
    assert np.allclose(relay(e, 3.0, 0.5), 3.0 * e / (np.abs(e) + 0.5))
    assert np.all(np.abs(relay(np.array([1e9, -1e9]), 3.0, 0.5)) < 3.0)


def test_constant_load_torque_and_speed_are_recovered():
    # J w' = T_m - T_L with constant T_L and constant acceleration: theta is a parabola
    t = np.arange(0, 2.0, 1e-3)
    load, accel, w0 = 2700.0, 1.5, 40.0
    torque = np.full_like(t, load + J * accel)
    theta = w0 * t + 0.5 * accel * t ** 2
    est = run_closed_form(observer(), t, theta, torque)[-1]
    assert est.load_torque[0] == pytest.approx(load, abs=0.5)
    assert est.mu[0] == pytest.approx(AXLE.mu_per_load_torque * load, abs=1e-5)
    assert est.load_torque_dot[0] == pytest.approx(0.0, abs=1.0)
    assert est.motor_speed[0] == pytest.approx(w0 + accel * t[-1], abs=2e-3)
    assert est.converged[0]


def test_load_torque_ramp_rate_is_exact_and_mu_has_no_lag():
    t = np.arange(0, 3.0, 1e-3)
    rate = 2000.0 * 2.6  # N m/s
    load = 500.0 + rate * t
    torque = load.copy()  # no acceleration: theta grows linearly
    theta = 30.0 * t
    outs = run_closed_form(observer(), t, theta, torque)
    est = outs[-1]
    assert est.load_torque_dot[0] == pytest.approx(rate, rel=1e-4)
    assert est.mu_dot[0] == pytest.approx(AXLE.mu_per_load_torque * rate, rel=1e-4)
    # lag compensation: the ramp is tracked without offset
    assert est.load_torque[0] == pytest.approx(load[-1], rel=5e-4)


def test_converges_from_wrong_initial_values():
    t = np.arange(0, 1.5, 1e-3)
    load, w0 = 3000.0, 41.0
    theta, torque = w0 * t, np.full_like(t, load)
    obs = observer()
    obs.step(np.array([theta[0]]), np.array([torque[0]]), np.array([1e-3]))
    obs.step(np.array([theta[1]]), np.array([torque[1]]), np.array([1e-3]))
    s = obs.state
    s[kn.X2] += 8.0
    s[kn.Z2] -= 6.0
    s[kn.Z3] -= 2500.0
    s[kn.X1] -= 0.05
    errors = []
    for k in range(2, len(t)):
        est = obs.step(np.array([theta[k]]), np.array([torque[k]]), np.array([1e-3]))
        errors.append(abs(est.load_torque[0] - load))
    assert errors[0] > 100.0
    assert max(errors[-200:]) < 1.0, "observer did not converge from a wrong state"
    assert abs(est.motor_speed[0] - w0) < 1e-3


def test_axles_are_independent_and_equal_to_single_runs():
    t = np.arange(0, 1.0, 1e-3)
    loads = np.array([1000.0, 2500.0, 4000.0])
    thetas = np.stack([20.0 * t, 35.0 * t + 0.2 * t ** 2, 50.0 * t], axis=1)
    torques = loads + np.array([0.0, J * 0.4, 0.0])
    multi = observer(3)
    singles = [observer(1) for _ in range(3)]
    for k in range(len(t)):
        m = multi.step(thetas[k], torques, np.full(3, 1e-3))
        for i, single in enumerate(singles):
            s = single.step(thetas[k, i:i + 1], torques[i:i + 1], np.array([1e-3]))
            assert m.mu[i] == s.mu[0] and m.mu_dot[i] == s.mu_dot[0]


def test_inactive_axles_keep_state():
    obs = observer(2)
    for k in range(300):
        obs.step(np.array([0.03 * k, 0.04 * k]), np.array([1000.0, 1000.0]), np.full(2, 1e-3))
    frozen = obs.state[kn.Z3, 1]
    for k in range(300, 400):
        obs.step(np.array([0.03 * k, np.nan]), np.array([1000.0, np.nan]), np.full(2, 1e-3),
                 active=np.array([True, False]))
    assert obs.state[kn.Z3, 1] == frozen and np.isfinite(obs.state[kn.Z3, 0])


@pytest.mark.parametrize("rate", [500.0, 20000.0])
def test_variable_sample_intervals(rate):
    rng = np.random.default_rng(3)
    h = 1.0 / rate
    t = np.cumsum(rng.uniform(0.5 * h, 1.5 * h, int(1.5 * rate)))
    load, accel = 2000.0, 0.8
    theta = 40.0 * t + 0.5 * accel * t ** 2
    torque = np.full_like(t, load + J * accel)
    obs = CascadedSMO(AXLE, design_gains(AXLE, h), 1)
    est = run_closed_form(obs, t, theta, torque)[-1]
    assert est.load_torque[0] == pytest.approx(load, abs=2.0)
