"""Accuracy metrics of an estimate against the simulator's truth (pure numpy).

Scoring convention (README "Accuracy"): samples from ``skip`` seconds after the first sample
on, minus the ``settle`` seconds after each abrupt rail change (the start of a blend between two
rail conditions), are scored.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class AxleMetrics:
    """Figures of one axle; times in seconds, NaN where an event did not occur."""

    samples_scored: int
    mu_rmse: float
    mu_dot_rmse: float
    mu_dot_mae: float
    mu_dot_mean_true: float
    mu_dot_relative_error: float   # mean |error| / mean |true rate|
    slope_negative_at: float       # first time the true slope d(mu)/dv_s < 0
    flag_rise_delay: float         # flag rise after slope_negative_at
    readhesion_at: float           # first time the slope is positive again after being negative
    flag_clear_delay: float        # flag clear after readhesion_at
    false_rises: int               # flag rises while the true slope was positive

    def as_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in asdict(self).items()}


def score_mask(time: np.ndarray, rail_labels: list[list[str]] | None, axle: int,
               skip: float = 0.5, settle: float = 0.2) -> np.ndarray:
    """Samples to score for one axle: after ``skip`` and outside ``settle`` after rail changes."""
    t = np.asarray(time, float)
    mask = t >= t[0] + skip
    if rail_labels is not None:
        labels = [row[axle] for row in rail_labels]
        for k in range(1, len(labels)):
            if "->" in labels[k] and "->" not in labels[k - 1]:
                mask &= ~((t >= t[k - 1]) & (t <= t[k - 1] + settle))
    return mask


def _first(t: np.ndarray, cond: np.ndarray) -> float:
    idx = np.flatnonzero(cond)
    return float(t[idx[0]]) if idx.size else float("nan")


def axle_metrics(time, mu_true, mu_dot_true, slope_true, mu_est, mu_dot_est, flag,
                 mask: np.ndarray) -> AxleMetrics:
    """Metrics of one axle from 1-D arrays over samples."""
    t = np.asarray(time, float)
    err_mu = (np.asarray(mu_est) - mu_true)[mask]
    err_rate = (np.asarray(mu_dot_est) - mu_dot_true)[mask]
    true_rate = np.asarray(mu_dot_true)[mask]
    mean_abs_true = float(np.mean(np.abs(true_rate))) if true_rate.size else float("nan")
    mae = float(np.mean(np.abs(err_rate))) if err_rate.size else float("nan")
    flag = np.asarray(flag, bool)
    scored_from = t[mask][0] if mask.any() else t[-1]
    negative = (np.asarray(slope_true) < 0) & (t >= scored_from)
    t_neg = _first(t, negative)
    rise = _first(t, flag & (t >= t_neg)) - t_neg if np.isfinite(t_neg) else float("nan")
    t_readh = float("nan")
    clear = float("nan")
    if np.isfinite(t_neg):
        after = (t > t_neg) & ~negative & (t >= scored_from)
        t_readh = _first(t, after)
        if np.isfinite(t_readh):
            clear = _first(t, ~flag & (t >= t_readh)) - t_readh
    rises = np.flatnonzero(flag[1:] & ~flag[:-1]) + 1
    false_rises = int(sum(1 for k in rises if slope_true[k] > 0 and t[k] >= scored_from))
    return AxleMetrics(
        samples_scored=int(mask.sum()),
        mu_rmse=float(np.sqrt(np.mean(err_mu ** 2))) if err_mu.size else float("nan"),
        mu_dot_rmse=float(np.sqrt(np.mean(err_rate ** 2))) if err_rate.size else float("nan"),
        mu_dot_mae=mae, mu_dot_mean_true=float(np.mean(true_rate)) if true_rate.size else
        float("nan"),
        mu_dot_relative_error=mae / mean_abs_true if mean_abs_true > 0 else float("nan"),
        slope_negative_at=t_neg, flag_rise_delay=rise, readhesion_at=t_readh,
        flag_clear_delay=clear, false_rises=false_rises)


class LatencyHistogram:
    """Running percentiles of a delay [s] (e.g. input stamp to estimate published) in fixed
    bins of ``resolution`` up to ``limit`` (later values count in the last bin): constant memory
    however long the node runs."""

    def __init__(self, resolution: float = 1e-5, limit: float = 0.1):
        self.resolution = resolution
        self.counts = np.zeros(round(limit / resolution) + 1, np.int64)
        self.maximum = -np.inf

    def add(self, values) -> None:
        """Count delays [s]; negative ones (clock skew) count as 0."""
        values = np.asarray(values, float)
        if values.size:
            bins = np.clip((values / self.resolution).astype(np.int64), 0, len(self.counts) - 1)
            self.counts += np.bincount(bins, minlength=len(self.counts))
            self.maximum = max(self.maximum, float(values.max()))

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def percentile(self, q: float) -> float:
        """Upper edge [s] of the bin holding the q-th percentile (NaN when empty)."""
        total = self.total
        if total == 0:
            return float("nan")
        index = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * total))
        return (index + 1) * self.resolution
