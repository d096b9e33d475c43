"""Flag-quality metrics read "bad" on deliberately broken flags (issue #10)."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core.metrics import CLEAR_GRACE, flag_metrics


def slip_case(rate: float = 1000.0):
    """Truth of a synthetic run: stable until 2 s, past the peak (slope < 0, creep growing by
    1.5 m/s) from 2 s to 3 s, stable again from 3.1 s; a perfect flag rises 40 ms after 2 s and
    clears 50 ms after 3.1 s."""
    t = np.arange(0.0, 5.0, 1.0 / rate)
    slope = np.where((t >= 2.0) & (t < 3.0), -0.2, np.where((t >= 3.0) & (t < 3.1), 0.01, 0.8))
    creep = np.where((t >= 2.0) & (t < 3.0), 1.0 + 1.5 * (t - 2.0), 0.3)
    mu = np.full_like(t, 0.1)
    mu_max = np.full_like(t, 0.3)
    flag = (t >= 2.04) & (t < 3.15)
    valid = t >= 0.2
    return t, slope, mu, mu_max, creep, flag, valid


def test_a_good_flag_scores_well():
    t, slope, mu, mu_max, creep, flag, valid = slip_case()
    m = flag_metrics(t, slope, mu, mu_max, creep, flag, valid)
    assert m.episodes == 1 and m.missed == 0 and m.never_cleared == 0
    assert m.detection_delays == [pytest.approx(0.04, abs=1.5e-3)]
    assert m.clear_delays == [pytest.approx(0.05, abs=1.5e-3)]
    # its 50 ms clear latency lies inside CLEAR_GRACE: scored by the clear delay only
    assert m.stable_flagged_share == 0.0
    assert m.rises == 1 and m.false_rises == 0


def test_a_flag_that_clears_late_is_seen_in_the_stable_share():
    t, slope, mu, mu_max, creep, _, valid = slip_case()
    late_clear = (t >= 2.04) & (t < 3.5)
    m = flag_metrics(t, slope, mu, mu_max, creep, late_clear, valid)
    assert m.clear_delays == [pytest.approx(0.4, abs=1.5e-3)]
    stable_time = 5.0 - 0.2 - 1.0 - CLEAR_GRACE - 0.0   # 0.2..2 s and 3.2..5 s
    assert m.stable_time == pytest.approx(stable_time, abs=2e-3)
    assert m.stable_flagged_share == pytest.approx((3.5 - 3.2) / stable_time, abs=2e-3)


def test_flag_always_on_reads_bad():
    t, slope, mu, mu_max, creep, flag, valid = slip_case()
    m = flag_metrics(t, slope, mu, mu_max, creep, np.ones_like(flag), valid)
    assert m.stable_flagged_share == pytest.approx(1.0)
    assert m.false_rises == 1          # it rose (at the first valid sample) in stable running
    assert m.never_cleared == 1


def test_flag_always_off_reads_missed():
    t, slope, mu, mu_max, creep, flag, valid = slip_case()
    m = flag_metrics(t, slope, mu, mu_max, creep, np.zeros_like(flag), valid)
    assert m.episodes == 1 and m.missed == 1 and m.detection_delays == []
    assert m.stable_flagged_share == 0.0


def test_delayed_flag_reads_its_delay():
    t, slope, mu, mu_max, creep, flag, valid = slip_case()
    late = np.roll(flag, 300)          # 300 ms late
    m = flag_metrics(t, slope, mu, mu_max, creep, late, valid)
    assert m.detection_delays == [pytest.approx(0.34, abs=1.5e-3)]
    assert m.clear_delays == [pytest.approx(0.35, abs=1.5e-3)]
    too_late = np.roll(flag, 1200)     # rises after the episode and its grace: missed
    assert flag_metrics(t, slope, mu, mu_max, creep, too_late, valid).missed == 1


def test_a_flag_that_drops_out_past_the_peak_reads_its_dropped_time():
    t, slope, mu, mu_max, creep, flag, valid = slip_case()
    assert flag_metrics(t, slope, mu, mu_max, creep, flag, valid).dropped_time == 0.0
    dropout = flag & ~((t >= 2.3) & (t < 2.7))     # cleared 0.4 s while still past the peak
    m = flag_metrics(t, slope, mu, mu_max, creep, dropout, valid)
    assert m.missed == 0 and m.detection_delays == [pytest.approx(0.04, abs=1.5e-3)]
    assert m.dropped_time == pytest.approx(0.4, abs=2e-3)
    flicker = flag & ~((t >= 2.5) & (t < 2.501))   # one sample down
    assert flag_metrics(t, slope, mu, mu_max, creep, flicker, valid).dropped_time == \
        pytest.approx(0.001, abs=1e-4)


def test_shallow_excursions_past_the_peak_are_not_slips_to_detect():
    t, slope, mu, mu_max, creep, flag, valid = slip_case()
    creep = np.where((t >= 2.0) & (t < 3.0), 1.0 + 0.1 * (t - 2.0), 0.3)
    m = flag_metrics(t, slope, mu, mu_max, creep, np.zeros_like(flag), valid)
    assert m.episodes == 0 and m.missed == 0


def test_flag_before_valid_is_not_scored_and_time_weights_irregular_stamps():
    t, slope, mu, mu_max, creep, flag, valid = slip_case()
    early = flag | (t < 0.2)
    assert flag_metrics(t, slope, mu, mu_max, creep, early, valid).false_rises == 0
    rng = np.random.default_rng(3)
    keep = np.sort(rng.choice(t.size, t.size // 2, replace=False))
    late = (t >= 2.04) & (t < 3.5)
    m = flag_metrics(*(x[keep] for x in (t, slope, mu, mu_max, creep, late, valid)))
    assert m.stable_flagged_share == pytest.approx(0.3 / 3.6, abs=3e-3)
