"""The trivial baseline of the peak flag (``tools/sign_flag.py``) and its records in the
campaign, which the flag's validation scores beside the rule set."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.tools.sign_flag import sign_flag


def ramp(rates: list[tuple[float, float]], mu0: float = 0.3, h: float = 1e-3):
    """Stamps, mu and d(mu)/dt of pieces (duration [s], d(mu)/dt [1/s]) at 1 kHz."""
    rate = np.concatenate([np.full(round(d / h), r) for d, r in rates])
    t = np.arange(rate.size) * h
    return t, mu0 + np.cumsum(rate) * h, rate


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_it_rises_while_mu_falls_and_clears_once_it_stops(sign):
    """Traction and braking alike: raised 10 ms into a fall of |mu| faster than the
    threshold, held while it falls, cleared 10 ms after it stops falling."""
    t, mu, rate = ramp([(0.2, 0.0), (0.1, -0.5), (0.2, 0.0)])
    flag = sign_flag(t, sign * mu, sign * rate, np.ones(t.size, bool), 0.1)
    rise, clear = np.flatnonzero(np.diff(flag.astype(int)) == 1), \
        np.flatnonzero(np.diff(flag.astype(int)) == -1)
    assert len(rise) == len(clear) == 1
    assert t[rise[0] + 1] == pytest.approx(0.2 + 0.01, abs=2e-3)
    assert t[clear[0] + 1] == pytest.approx(0.3 + 0.01, abs=2e-3)


def test_a_fall_slower_than_the_threshold_or_shorter_than_the_dwell_does_not_raise_it():
    t, mu, rate = ramp([(0.2, 0.0), (0.2, -0.05), (0.1, 0.0), (0.005, -1.0), (0.1, 0.0)])
    assert not sign_flag(t, mu, rate, np.ones(t.size, bool), 0.1).any()


def test_it_is_down_while_the_estimate_is_not_valid_and_refuses_bad_input():
    t, mu, rate = ramp([(0.1, 0.0), (0.3, -0.5)])
    valid = t < 0.25
    flag = sign_flag(t, mu, rate, valid, 0.1)
    assert flag[t < 0.25].any() and not flag[~valid].any()
    with pytest.raises(ValueError, match="one length"):
        sign_flag(t, mu[:-1], rate, valid, 0.1)
    with pytest.raises(ValueError, match=">= 0"):
        sign_flag(t, mu, rate, valid, -0.1)


@pytest.mark.campaign
def test_a_campaign_run_scores_the_baseline_on_the_same_estimates():
    from adhesion_sensor.tools.campaign import run_one, sign_label
    rule, loose, strict = run_one(11, 3, ("smo",), sign_thresholds=(0.01, 10.0))
    assert [r["estimator"] for r in (rule, loose, strict)] == [
        "smo", sign_label("smo", 0.01), sign_label("smo", 10.0)]
    assert rule["mu_rmse"] == loose["mu_rmse"] == strict["mu_rmse"]
    assert strict["rises"] == 0, "a threshold no estimate reaches never raises it"
    assert loose["rises"] > 0
    assert set(rule["rails"].split("+")) <= {"dry", "wet", "leaves"}
