"""Gain design: conditions (21), (27), (40), (46), (51), pole placement, discrete rule."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from adhesion_sensor.core.gains import AxleParameters, check_gains, default_bandwidth, design_gains

HXD1 = AxleParameters(motor_inertia=40.0, gear_ratio=2.6, wheel_radius=0.625, axle_load=25000.0)
LIGHT = AxleParameters(motor_inertia=3.0, gear_ratio=4.8, wheel_radius=0.46, axle_load=14000.0)


def linear_matrices(g, j):
    """Continuous error dynamics inside the boundary layers (slopes l = k / delta)."""
    l1, l2 = g.k1 / g.delta1, g.k2 / g.delta2
    l3, l4, l5 = g.kappa1 / g.delta3, g.kappa2 / g.delta4, g.kappa3 / g.delta5
    a_load = np.array([[-l1, 1.0], [-l1 * l2, 0.0]])
    a_rate = np.array([[-l3, 1.0, 0.0], [-l3 * l4, 0.0, -1.0 / j], [j * l3 * l4 * l5, 0.0, 0.0]])
    return a_load, a_rate


@pytest.mark.parametrize("axle", [HXD1, LIGHT])
@pytest.mark.parametrize("rate", [500.0, 1000.0, 5000.0, 20000.0])
def test_designed_gains_satisfy_every_condition(axle, rate):
    h = 1.0 / rate
    g = design_gains(axle, h)
    assert check_gains(g, axle, h, axle.default_max_load_torque(),
                       axle.default_max_load_torque_rate()) == []
    assert g.k2 > axle.default_max_load_torque() / axle.motor_inertia          # (27)
    assert g.kappa3 > axle.default_max_load_torque_rate()                      # (51)


@pytest.mark.parametrize("rate", [500.0, 20000.0])
def test_boundary_layer_dynamics_are_butterworth(rate):
    g = design_gains(HXD1, 1.0 / rate)
    w = default_bandwidth(1.0 / rate)
    a_load, a_rate = linear_matrices(g, HXD1.motor_inertia)
    poles2 = np.sort_complex(np.linalg.eigvals(a_load))
    expected2 = np.sort_complex(2.0 * w * np.exp(1j * np.pi * np.array([3, 5]) / 4))
    assert np.allclose(poles2, expected2, rtol=1e-9)
    poles3 = np.sort_complex(np.linalg.eigvals(a_rate))
    expected3 = np.sort_complex(w * np.array([-1.0, np.exp(2j * np.pi / 3),
                                              np.exp(-2j * np.pi / 3)]))
    assert np.allclose(poles3, expected3, rtol=1e-7)


@pytest.mark.parametrize("rate", [500.0, 1000.0, 20000.0])
def test_sampled_observer_is_stable(rate):
    h = 1.0 / rate
    g = design_gains(HXD1, h)
    for a in linear_matrices(g, HXD1.motor_inertia):
        radius = max(abs(np.linalg.eigvals(np.eye(len(a)) + h * a)))
        assert radius < 1.0


def test_bandwidth_rule_limits_slow_sample_rates():
    assert default_bandwidth(1e-3) == 50.0
    assert default_bandwidth(1.0 / 100.0) == pytest.approx(20.0)
    assert max(2.83 * default_bandwidth(h) * h for h in (1e-2, 2e-3, 5e-5)) < 1.0


@pytest.mark.parametrize("change, condition", [
    ({"k2": 10.0}, "(27)"), ({"k1": 1e-3}, "(21)"), ({"kappa2": 10.0}, "(46)"),
    ({"kappa1": 1e-3}, "(40)"), ({"kappa3": 1.0}, "(51)"), ({"delta3": 1e-9}, "discrete-time"),
])
def test_violated_condition_is_named(change, condition):
    h = 1e-3
    g = dataclasses.replace(design_gains(HXD1, h), **change)
    warnings = check_gains(g, HXD1, h, HXD1.default_max_load_torque(),
                           HXD1.default_max_load_torque_rate())
    assert any(condition in w for w in warnings), warnings


def test_physical_parameters_are_validated():
    with pytest.raises(ValueError, match="gear_ratio must be a finite number > 0"):
        AxleParameters(40.0, 0.0, 0.625, 25000.0)
    with pytest.raises(ValueError, match="motor_inertia"):
        AxleParameters(float("nan"), 2.6, 0.625, 25000.0)


@pytest.mark.parametrize("value, kwargs, ok", [
    (2, {}, True), (2.5, {"positive": True}, True), (0.0, {"non_negative": True}, True),
    (0.0, {"positive": True}, False), (-1.0, {"non_negative": True}, False),
    (True, {}, False), ("3", {}, False), (float("nan"), {}, False), (float("inf"), {}, False),
])
def test_the_one_number_check(value, kwargs, ok):
    """``checks.checked_number``: every configured number of the core goes through it."""
    from adhesion_sensor.core.checks import checked_number
    if ok:
        assert checked_number("x", value, **kwargs) == float(value)
    else:
        with pytest.raises(ValueError, match="x must be a finite number"):
            checked_number("x", value, **kwargs)
