"""Adhesion-creep curves: closed-form peak, symmetry, rail conditions, blending."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sim.adhesion_curves import (
    EXPONENTIAL_CONDITIONS,
    POLACH_CONDITIONS,
    BlendedCurve,
    CurveParams,
    conditions,
    exponential_mu,
    exponential_peak,
)


@pytest.mark.parametrize("condition", sorted(EXPONENTIAL_CONDITIONS))
def test_exponential_peak_matches_closed_form(condition):
    c, d, a, b = EXPONENTIAL_CONDITIONS[condition]
    v_star, mu_star = exponential_peak(c, d, a, b)
    assert v_star == pytest.approx(np.log(b * d / (a * c)) / (b - a))
    grid = np.linspace(0.0, 10.0, 200_001)
    mu = exponential_mu(grid, c, d, a, b)
    assert grid[np.argmax(mu)] == pytest.approx(v_star, abs=1e-4)
    assert mu.max() == pytest.approx(mu_star, rel=1e-9)
    params = CurveParams.for_conditions("exponential", [condition])
    curve = BlendedCurve(params, params, np.ones(1))
    assert curve.slope(np.array([v_star]), 10.0)[0] == pytest.approx(0.0, abs=1e-6)
    found_v, found_mu = curve.peak(10.0)
    assert found_v[0] == pytest.approx(v_star, abs=1e-3)
    assert found_mu[0] == pytest.approx(mu_star, rel=1e-6)


def test_rail_conditions_are_ordered_dry_to_leaves():
    for model in ("exponential", "polach"):
        names = ["dry", "wet", "contaminated", "leaves"]
        assert set(names) <= set(conditions(model))
        params = CurveParams.for_conditions(model, names)
        peaks = BlendedCurve(params, params, np.ones(4)).peak(15.0)[1]
        assert np.all(np.diff(peaks) < 0), f"{model}: peaks {peaks} not decreasing"
        assert 0.25 < peaks[0] < 0.5 and 0.02 < peaks[-1] < 0.05


@pytest.mark.parametrize("model", ["exponential", "polach"])
def test_curves_are_odd_in_creep_speed(model):
    params = CurveParams.for_conditions(model, ["dry", "wet"])
    v = np.array([0.3, 2.0])
    assert np.allclose(params.mu(-v, 15.0), -params.mu(v, 15.0))
    assert np.all(params.mu(np.zeros(2), 15.0) == 0.0)


def test_polach_creep_ratio_depends_on_train_speed():
    params = CurveParams.for_conditions("polach", ["dry"])
    curve = BlendedCurve(params, params, np.ones(1))
    slow, fast = curve.slope(np.array([0.01]), 5.0), curve.slope(np.array([0.01]), 40.0)
    assert slow[0] > fast[0] > 0.0, "the initial slope falls with speed (creep ratio)"
    assert POLACH_CONDITIONS["dry"][2] == 0.55


def test_blend_is_linear_between_conditions():
    dry = CurveParams.for_conditions("exponential", ["dry"])
    wet = CurveParams.for_conditions("exponential", ["wet"])
    v = np.array([0.5])
    half = BlendedCurve(dry, wet, np.array([0.5])).mu(v, 10.0)
    assert half[0] == pytest.approx(0.5 * (dry.mu(v, 10.0)[0] + wet.mu(v, 10.0)[0]))


def test_unknown_condition_names_the_allowed_ones():
    with pytest.raises(ValueError, match="allowed: dry, wet, contaminated, leaves"):
        CurveParams.for_conditions("exponential", ["icy"])


def test_registry_formulas_are_what_the_compiled_plant_computes():
    import numpy as np

    from adhesion_sim.adhesion_curves import ADHESION_MODELS
    from adhesion_sim.plant_kernel import axle_mu
    v_s = np.array([-3.0, -0.4, 0.0, 0.3, 1.1, 6.0])
    for name, model in ADHESION_MODELS.items():
        for condition, values in model.conditions.items():
            p = np.zeros((6, 1))
            p[:len(values), 0] = values
            compiled = [axle_mu(model.kernel_id, p, 0, v, 15.0) for v in v_s]
            expected = model.formula(v_s, 15.0, np.array(values)[:, None] * np.ones(len(v_s)))
            assert np.allclose(compiled, expected, rtol=1e-12, atol=1e-15), (name, condition)


def test_steep_polach_sets_peak_at_low_creep_ratio():
    """The stiff-contact sets of issue #31: the dry peak at 0.3-2 % creep ratio from 30 m/s down
    to 1 m/s, as measured dry rail has at low speed, every peak below the sets' mu_0."""
    from adhesion_sim.adhesion_curves import POLACH_STEEP_CONDITIONS, polach_mu
    v_s = np.linspace(1e-5, 6.0, 300_001)
    for speed in (1.0, 3.0, 10.0, 30.0):
        mu = polach_mu(v_s, speed, *POLACH_STEEP_CONDITIONS["dry"])
        assert 0.003 <= v_s[np.argmax(mu)] / speed <= 0.02
        for values in POLACH_STEEP_CONDITIONS.values():
            assert polach_mu(v_s, speed, *values).max() < values[2]
