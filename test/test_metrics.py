"""Metrics: the node's latency histogram (percentiles within one bin of numpy's, constant memory)
and the step-response metric of issue #31 (checked on broken estimates)."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core.metrics import LatencyHistogram, step_responses


def test_percentiles_match_numpy_within_one_bin():
    rng = np.random.default_rng(5)
    delays = rng.gamma(2.0, 2e-4, 50_000)
    hist = LatencyHistogram(resolution=1e-5, limit=0.1)
    for chunk in np.array_split(delays, 37):
        hist.add(chunk)
    assert hist.total == len(delays)
    for q in (50, 99):
        assert hist.percentile(q) == pytest.approx(np.percentile(delays, q), abs=1e-5)
    assert hist.maximum == delays.max()


def test_out_of_range_delays_are_kept_in_the_end_bins():
    hist = LatencyHistogram(resolution=1e-3, limit=0.01)
    assert np.isnan(hist.percentile(50))
    hist.add([-0.5, 5.0, 5.0])
    assert hist.total == 3
    assert hist.percentile(10) == pytest.approx(1e-3)       # negative (clock skew) -> bin 0
    assert hist.percentile(99) == pytest.approx(0.011)      # beyond the limit -> last bin
    assert len(hist.counts) == 11


def _step_case():
    t = np.arange(0.0, 2.0, 1e-3)
    return t, np.where(t < 1.0, 0.30, 0.18)


def test_step_metric_reads_an_exact_estimate_as_perfect():
    t, mu = _step_case()
    (step,) = step_responses(t, mu, mu, np.ones(t.size, bool))
    assert step.at == pytest.approx(1.0) and step.size == pytest.approx(-0.12)
    assert step.overshoot == 0.0 and step.settling == 0.0


def test_step_metric_sees_a_delayed_estimate_and_one_that_rings():
    """The broken estimates the metric exists for: one 40 ms late settles 40 ms late; one
    through an underdamped second-order lag (zeta 0.36: 30 % overshoot) runs 30 % past."""
    t, mu = _step_case()
    valid = np.ones(t.size, bool)
    (late,) = step_responses(t, mu, np.interp(t - 0.04, t, mu), valid)
    assert late.overshoot == 0.0 and late.settling == pytest.approx(0.04, abs=1.5e-3)
    zeta, wn, h = 0.358, 60.0, 1e-3
    ringing, y, speed = np.empty_like(mu), mu[0], 0.0
    for k in range(t.size):
        ringing[k] = y
        speed += h * (wn ** 2 * (mu[k] - y) - 2 * zeta * wn * speed)
        y += h * speed
    (step,) = step_responses(t, mu, ringing, valid)
    assert step.overshoot == pytest.approx(0.30, abs=0.02)
    assert step.settling > 0.1


def test_step_metric_ignores_ramps_and_uncovered_steps():
    t = np.arange(0.0, 2.0, 1e-3)
    ramp = 0.1 + 0.2 * t                       # 0.2 /s: 0.01 per STEP_TIME, no step
    assert step_responses(t, ramp, ramp, np.ones(t.size, bool)) == []
    _, mu = _step_case()
    invalid = np.ones(t.size, bool)
    invalid[990:1010] = False                  # the estimate is not valid over the step
    assert step_responses(t, mu, mu, invalid) == []
