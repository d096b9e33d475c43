"""Cascaded SMO, with relays as in the paper (smooth approximation) and implicit, on
closed-form plants: convergence, ramps, initial errors, axles, variable dt; the implicit relays'
backward-Euler equations."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.gains import AxleParameters, design_gains
from adhesion_sensor.core.observer import CascadedSMO, ImplicitCascadedSMO, relay

AXLE = AxleParameters(motor_inertia=40.0, gear_ratio=2.6, wheel_radius=0.625, axle_load=25000.0)
J = AXLE.motor_inertia


BOTH = pytest.mark.parametrize("cls", [CascadedSMO, ImplicitCascadedSMO])


def observer(n=1, rate=1000.0, cls=CascadedSMO):
    return cls(AXLE, design_gains(AXLE, 1.0 / rate), n)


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


@BOTH
def test_constant_load_torque_and_speed_are_recovered(cls):
    # J w' = T_m - T_L with constant T_L and constant acceleration: theta is a parabola
    t = np.arange(0, 2.0, 1e-3)
    load, accel, w0 = 2700.0, 1.5, 40.0
    torque = np.full_like(t, load + J * accel)
    theta = w0 * t + 0.5 * accel * t ** 2
    est = run_closed_form(observer(cls=cls), t, theta, torque)[-1]
    assert est.load_torque[0] == pytest.approx(load, abs=0.5)
    assert est.mu[0] == pytest.approx(AXLE.mu_per_load_torque * load, abs=1e-5)
    assert est.load_torque_dot[0] == pytest.approx(0.0, abs=1.0)
    assert est.motor_speed[0] == pytest.approx(w0 + accel * t[-1], abs=2e-3)
    assert est.converged[0]


@BOTH
def test_load_torque_ramp_rate_is_exact_and_lags_by_the_torque_path(cls):
    t = np.arange(0, 3.0, 1e-3)
    rate = 2000.0 * 2.6  # N m/s
    load = 500.0 + rate * t
    torque = load.copy()  # no acceleration: theta grows linearly
    theta = 30.0 * t
    obs = observer(cls=cls)
    outs = run_closed_form(obs, t, theta, torque)
    est = outs[-1]
    assert est.load_torque_dot[0] == pytest.approx(rate, rel=1e-4)
    assert est.mu_dot[0] == pytest.approx(AXLE.mu_per_load_torque * rate, rel=1e-4)
    # gains rule 5: T_L follows a torque ramp with the torque path's DC delay, two lags at
    # TORQUE_PATH_FACTOR W, whatever the observer's own, load-dependent lag
    delay = 2.0 / (kn.TORQUE_PATH_FACTOR * obs.gains.load_filter_bandwidth)
    assert est.load_torque[0] == pytest.approx(load[-1] - rate * delay, abs=0.5)


@BOTH
@pytest.mark.parametrize("torque_steps", [False, True])
def test_a_load_step_is_followed_without_running_past_it(cls, torque_steps):
    """Gains rule 5: a step of T_L (a re-adhesion: T_m steady, the inertia torque steps; or a
    notch: T_m and T_L step together) is followed within 5 % of the step and settles within
    5 % in 60 ms (the former lead ran 30-50 % past)."""
    h, w0 = 1e-3, 40.0
    t = np.arange(0, 2.0, h)
    before, after = 3000.0, 5500.0
    load = np.where(t < 1.0, before, after)
    torque = load.copy() if torque_steps else np.full_like(t, before)
    accel = (torque - load) / J            # constant between samples: theta in closed form
    speed = w0 + np.concatenate([[0.0], np.cumsum(accel[:-1] * h)])
    theta = np.concatenate([[0.0], np.cumsum(speed[:-1] * h + 0.5 * accel[:-1] * h * h)])
    est = np.array([o.load_torque[0] for o in run_closed_form(observer(cls=cls), t, theta,
                                                               torque)])
    after_step = t >= 1.0
    step = after - before
    assert (est[after_step].max() - after) / step <= 0.05
    settled = np.abs(est - after) <= 0.05 * step
    assert settled[(t >= 1.06)].all()


@BOTH
def test_a_torque_step_past_the_peak_leaves_the_load_torque_alone(cls):
    """Gains rule 5, ``follow_share``: past the peak T_L is the curve's, so a step of T_m (a
    fading brake stopping a locked wheel, a cut in a deep slip) goes into the inertia torque.
    (29) alone is right there; the torque path's correction, made for a T_L that follows T_m,
    used to leave a bump of 24 % of the torque step in T_L."""
    h, w0 = 1e-3, 40.0
    t = np.arange(0, 2.0, h)
    load = np.full_like(t, 3000.0)
    torque = np.where(t < 1.0, 8000.0, 3000.0)
    accel = (torque - load) / J
    speed = w0 + np.concatenate([[0.0], np.cumsum(accel[:-1] * h)])
    theta = np.concatenate([[0.0], np.cumsum(speed[:-1] * h + 0.5 * accel[:-1] * h * h)])
    est = np.array([o.load_torque[0] for o in run_closed_form(observer(cls=cls), t, theta,
                                                               torque)])
    assert np.max(np.abs(est[(t > 0.8) & (t < 1.0)] - 3000.0)) < 1.0
    assert np.max(np.abs(est[t >= 1.0] - 3000.0)) <= 0.10 * 5000.0


@BOTH
def test_converges_from_wrong_initial_values(cls):
    t = np.arange(0, 1.5, 1e-3)
    load, w0 = 3000.0, 41.0
    theta, torque = w0 * t, np.full_like(t, load)
    obs = observer(cls=cls)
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


@BOTH
def test_axles_are_independent_and_equal_to_single_runs(cls):
    t = np.arange(0, 1.0, 1e-3)
    loads = np.array([1000.0, 2500.0, 4000.0])
    thetas = np.stack([20.0 * t, 35.0 * t + 0.2 * t ** 2, 50.0 * t], axis=1)
    torques = loads + np.array([0.0, J * 0.4, 0.0])
    multi = observer(3, cls=cls)
    singles = [observer(1, cls=cls) for _ in range(3)]
    for k in range(len(t)):
        m = multi.step(thetas[k], torques, np.full(3, 1e-3))
        for i, single in enumerate(singles):
            s = single.step(thetas[k, i:i + 1], torques[i:i + 1], np.array([1e-3]))
            assert m.mu[i] == s.mu[0] and m.mu_dot[i] == s.mu_dot[0]


@BOTH
def test_inactive_axles_keep_state(cls):
    obs = observer(2, cls=cls)
    for k in range(300):
        obs.step(np.array([0.03 * k, 0.04 * k]), np.array([1000.0, 1000.0]), np.full(2, 1e-3))
    frozen = obs.state[kn.Z3, 1]
    for k in range(300, 400):
        obs.step(np.array([0.03 * k, np.nan]), np.array([1000.0, np.nan]), np.full(2, 1e-3),
                 active=np.array([True, False]))
    assert obs.state[kn.Z3, 1] == frozen and np.isfinite(obs.state[kn.Z3, 0])


@BOTH
@pytest.mark.parametrize("rate", [500.0, 20000.0])
def test_variable_sample_intervals(rate, cls):
    rng = np.random.default_rng(3)
    h = 1.0 / rate
    t = np.cumsum(rng.uniform(0.5 * h, 1.5 * h, int(1.5 * rate)))
    load, accel = 2000.0, 0.8
    theta = 40.0 * t + 0.5 * accel * t ** 2
    torque = np.full_like(t, load + J * accel)
    obs = cls(AXLE, design_gains(AXLE, h), 1)
    est = run_closed_form(obs, t, theta, torque)[-1]
    assert est.load_torque[0] == pytest.approx(load, abs=2.0)


def test_implicit_relay_solves_the_backward_euler_relay_in_closed_form():
    """v with e' = p - h v and v in k Sgn(e'): inside the set e' = 0, outside |v| = k with the
    sign of e'; h = 0 gives 0."""
    implicit_relay = kn.implicit_relay.py_func if kn.COMPILED else kn.implicit_relay
    rng = np.random.default_rng(5)
    inside = outside = 0
    for p, h, k in zip(rng.normal(0, 1, 400), rng.uniform(1e-4, 1e-2, 400),
                       rng.uniform(1, 300, 400)):
        v = implicit_relay(p, h, k)
        e = p - h * v
        assert abs(v) <= k
        if abs(v) < k:
            inside += 1
            assert abs(e) < 1e-12 * max(1.0, abs(p))
        else:
            outside += 1
            assert np.sign(e) == np.sign(v) and e != 0.0
    assert inside > 50 and outside > 50
    assert implicit_relay(0.3, 0.0, 5.0) == 0.0


def test_implicit_smo_steps_end_where_their_backward_euler_equations_put_them():
    """Each stage of every step of ``smo_implicit_axle``, on a noisy coarse-encoder run that
    drives relays both into and out of their sets: the stage's error at the end of the step
    (e1', e2' = v1 - h (T_m/J + v2), E1', E2' = v3 - h ((T_m - z3)/J + v4), E3' = -J v4 - h v5)
    is zero inside the relay's set and has the relay's sign on its boundary."""
    rate = 1000.0
    h = 1.0 / rate
    obs = observer(cls=ImplicitCascadedSMO)
    g = obs.gains
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 1.0, h)
    quantum = 2 * np.pi / 1024
    theta = np.round((30.0 * t + 4.0 * t ** 2) / quantum) * quantum
    torque = 3000.0 + 400.0 * t + rng.normal(0.0, 60.0, len(t))
    hits = {name: [0, 0] for name in ("v1", "v2", "v3", "v4", "v5")}
    for k in range(len(t)):
        before = obs.state.copy()
        obs.step(np.array([theta[k]]), np.array([torque[k]]), np.array([h]))
        if k < 2:
            continue
        s, tq = obs.state[:, 0], before[kn.TORQUE_PREV, 0]
        errors = {"v1": theta[k] - s[kn.X1], "v2": s[kn.V1] - h * (tq / J + s[kn.V2]),
                  "v3": theta[k] - s[kn.Z1],
                  "v4": s[kn.V3] - h * ((tq - before[kn.Z3, 0]) / J + s[kn.V4]),
                  "v5": -J * s[kn.V4] - h * s[kn.V5]}
        heights = {"v1": g.k1, "v2": g.k2, "v3": g.kappa1, "v4": g.kappa2, "v5": g.kappa3}
        for name, e in errors.items():
            v, height = s[kn.V1 + int(name[1]) - 1], heights[name]
            assert abs(v) <= height
            if abs(v) < height:
                hits[name][0] += 1
                assert abs(e) < 1e-9 * max(1.0, abs(v) * h), (k, name)
            else:
                hits[name][1] += 1
                assert np.sign(e) == np.sign(v), (k, name)
    assert all(inside > 0 for inside, _ in hits.values())
    assert sum(on for _, on in hits.values()) > 0, "no relay reached its height"


def test_implicit_smo_is_exact_without_boundary_layers_or_chattering():
    """On a noise-free plant (constant T_L, constant acceleration) every implicit relay is
    inside its set from the third sample: the raw equivalent control -J_m v2 of (29) is T_L
    to rounding and v5 of (53) is zero, sample after sample (no numerical chattering); the
    paper's smooth relays reach T_L only through their boundary-layer dynamics."""
    t = np.arange(0.0, 0.5, 1e-3)
    load, accel = 2700.0, 1.5
    torque = np.full_like(t, load + J * accel)
    theta = 40.0 * t + 0.5 * accel * t ** 2
    raw = {}
    for cls in (ImplicitCascadedSMO, CascadedSMO):
        obs = observer(cls=cls)
        values = []
        for k in range(len(t)):
            obs.step(np.array([theta[k]]), np.array([torque[k]]), np.array([1e-3]))
            values.append((-J * obs.state[kn.V2, 0], obs.state[kn.V5, 0]))
        raw[cls] = np.array(values)
    implicit = raw[ImplicitCascadedSMO][4:]
    np.testing.assert_allclose(implicit[:, 0], load, rtol=1e-6)
    assert np.abs(implicit[:, 1]).max() < 1e-3 * AXLE.default_max_load_torque_rate()
    assert abs(raw[CascadedSMO][4, 0] - load) > 10.0
