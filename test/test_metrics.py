"""The node's latency histogram: percentiles within one bin of numpy's, constant memory."""

from __future__ import annotations

import numpy as np
import pytest

from adhesion_sensor.core.metrics import LatencyHistogram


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
