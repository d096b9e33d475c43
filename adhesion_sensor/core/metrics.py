"""Accuracy metrics of an estimate against the simulator's truth (pure numpy).

Scoring convention (docs/accuracy.md): samples from ``skip`` seconds after the first sample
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


def axle_metrics(time: np.ndarray, mu_true: np.ndarray, mu_dot_true: np.ndarray,
                 slope_true: np.ndarray, mu_est: np.ndarray, mu_dot_est: np.ndarray,
                 flag: np.ndarray, mask: np.ndarray) -> AxleMetrics:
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


#: Truth is "clearly stable" where the slope d(mu)/dv_s is at least this [s/m] ...
STABLE_SLOPE = 0.05
#: ... and |mu| is at most this share of the current rail's peak (the last 10 % below the peak
#: are a grey zone: a flag there is early, not false).
STABLE_PEAK_SHARE = 0.9
#: A negative-slope episode counts as a slip to detect once the creep speed has moved this far
#: [m/s] past the point where the slope turned negative (issue #10: "passes the peak by more
#: than 0.2 m/s of creep").
SLIP_DEPTH = 0.2
#: Negative-slope runs separated by less than this [s] are one episode.
EPISODE_MERGE = 0.05
#: A flag rising up to this long [s] after an episode ended still detects it.
DETECTION_GRACE = 0.1
#: Stable time within this long [s] after an episode ended is scored by the clear delay, not
#: by the stable share (the README's clear bar: the flag clears within 200 ms).
CLEAR_GRACE = 0.2


@dataclass
class FlagMetrics:
    """Time-based quality of a peak flag against the truth slope of one axle (times in s).

    Scored from the first sample whose estimate is valid. *Stable* time: truth slope >=
    ``STABLE_SLOPE`` and |mu| <= ``STABLE_PEAK_SHARE`` mu_max, except the ``CLEAR_GRACE``
    after each negative-slope run (whose flag clearing the clear delay scores). *Episodes*:
    runs of negative truth slope (merged across gaps < ``EPISODE_MERGE``) in which |v_s|
    grows by more than ``SLIP_DEPTH`` past its value where the slope turned negative; each is
    *detected* when the
    flag is up at its start or rises before it ends (+ ``DETECTION_GRACE``), with delay = rise -
    start (0 if already up), else *missed*. *Dropped time*: time of a detected episode, from
    the detection to the episode's end, with the flag down (cleared while the wheel is still
    past the peak: a controller would raise |T_m| again). *Clear delay*: from the first stable
    sample after a detected episode to the first sample with the flag down (*never cleared* if
    it stays up)."""

    scored_time: float
    stable_time: float
    stable_flagged_share: float     # [-] share of stable time with the flag up
    rises: int
    false_rises: int                # rises at a stable sample
    episodes: int
    missed: int
    detection_delays: list
    clear_delays: list
    never_cleared: int              # detected episodes followed by stable time, flag never down
    dropped_time: float             # [s] flag down past the peak after detecting the episode

    @property
    def detection_delay_max(self) -> float:
        return max(self.detection_delays, default=float("nan"))

    @property
    def clear_delay_max(self) -> float:
        return max(self.clear_delays, default=float("nan"))

    def as_dict(self) -> dict:
        out = asdict(self)
        out["detection_delay_max"] = _finite_or_none(self.detection_delay_max)
        out["clear_delay_max"] = _finite_or_none(self.clear_delay_max)
        return out


def _finite_or_none(value: float):
    return value if np.isfinite(value) else None


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of the runs of True in ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))


def flag_metrics(time: np.ndarray, slope: np.ndarray, mu: np.ndarray, mu_max: np.ndarray,
                 creep_speed: np.ndarray, flag: np.ndarray, valid: np.ndarray) -> FlagMetrics:
    """Flag quality of one axle from 1-D arrays over samples: truth slope [s/m], mu, mu_max,
    creep speed [m/s]; the estimate's flag and valid. Sample weights are the stamp intervals,
    so irregular rates score by time."""
    t = np.asarray(time, float)
    slope, mu = np.asarray(slope, float), np.asarray(mu, float)
    mu_max, creep = np.asarray(mu_max, float), np.abs(np.asarray(creep_speed, float))
    flag, valid = np.asarray(flag, bool), np.asarray(valid, bool)
    n = t.size
    first_valid = int(np.argmax(valid)) if valid.any() else n
    scored = np.arange(n) >= first_valid
    flag = flag & scored
    weight = np.diff(t, append=t[-1] + (np.median(np.diff(t)) if n > 1 else 0.0))
    clearing = np.zeros(n, bool)
    runs = _runs(scored & (slope < 0))
    for _first, last in runs:
        clearing |= (t > t[last]) & (t <= t[last] + CLEAR_GRACE)
    curve_stable = scored & (slope >= STABLE_SLOPE) & (np.abs(mu) <= STABLE_PEAK_SHARE * mu_max)
    stable = curve_stable & ~clearing
    stable_time = float(weight[stable].sum())
    flagged = float(weight[stable & flag].sum())
    rise_idx = np.flatnonzero(flag & ~np.concatenate([[False], flag[:-1]]))
    episodes = []
    for first, last in runs:
        if episodes and t[first] - t[episodes[-1][1]] < EPISODE_MERGE:
            episodes[-1] = (episodes[-1][0], last)
        else:
            episodes.append((first, last))
    delays, clears, missed, counted, never_cleared, dropped = [], [], 0, 0, 0, 0.0
    for first, last in episodes:
        if creep[first:last + 1].max() - creep[first] <= SLIP_DEPTH:
            continue
        counted += 1
        window = flag & (t >= t[first]) & (t <= t[last] + DETECTION_GRACE)
        if flag[first]:
            delays.append(0.0)
        elif window.any():
            delays.append(float(t[np.argmax(window)] - t[first]))
        else:
            missed += 1
            continue
        past = (t >= t[first] + delays[-1]) & (np.arange(n) <= last) & (slope < 0)
        dropped += float(weight[past & ~flag].sum())
        after = np.flatnonzero(curve_stable & (np.arange(n) > last))
        if after.size:
            down = np.flatnonzero(~flag & (np.arange(n) >= after[0]))
            if down.size:
                clears.append(float(t[down[0]] - t[after[0]]))
            else:
                never_cleared += 1
    return FlagMetrics(
        scored_time=float(weight[scored].sum()), stable_time=stable_time,
        stable_flagged_share=flagged / stable_time if stable_time > 0 else 0.0,
        rises=int(rise_idx.size), false_rises=int(stable[rise_idx].sum()),
        episodes=counted, missed=missed, detection_delays=delays, clear_delays=clears,
        never_cleared=never_cleared, dropped_time=dropped)


#: An abrupt step of the true mu (issue #31): a change of at least STEP_MIN [-] completed within
#: STEP_TIME [s], after which the true mu stays within STEP_BAND of the step of its new value
#: for STEP_HOLD [s] (so there is a level to settle on). The estimate settles when it stays
#: within max(STEP_BAND x step, SETTLE_FLOOR) of the truth to the end of the hold.
STEP_MIN = 0.05
STEP_TIME = 0.05
STEP_HOLD = 0.15
STEP_BAND = 0.05
SETTLE_FLOOR = 0.0025


@dataclass
class StepResponse:
    """How an estimate answers one abrupt step of the true mu: ``at`` [s] the end of the true
    step, ``size`` [-] signed; ``overshoot`` [-] the largest run past the new value in the step's
    direction (from the step's start to the end of the hold: past mu at the step's end until
    then, past the truth from there) as a share of |size|;
    ``settling`` [s] from ``at`` until the estimate stays within the band (STEP_HOLD if it
    never does within the hold: a censored value)."""

    at: float
    size: float
    overshoot: float
    settling: float


def _ranges(x: np.ndarray, first: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """max - min of x over each [first[k], stop[k]) (non-empty), by a sparse table of maxima
    and minima over power-of-two lengths."""
    highs, lows = [x], [x]
    length = int(np.max(stop - first))
    while 2 ** len(highs) <= length:
        half = 2 ** (len(highs) - 1)
        highs.append(np.maximum(highs[-1][:-half], highs[-1][half:]))
        lows.append(np.minimum(lows[-1][:-half], lows[-1][half:]))
    size = stop - first
    level = np.floor(np.log2(size)).astype(int)
    out = np.empty(first.size)
    for j in np.unique(level):
        sel = level == j
        a, b = first[sel], stop[sel] - 2 ** j
        out[sel] = np.maximum(highs[j][a], highs[j][b]) - np.minimum(lows[j][a], lows[j][b])
    return out


def step_responses(time: np.ndarray, mu: np.ndarray, mu_est: np.ndarray,
                   valid: np.ndarray) -> list[StepResponse]:
    """Abrupt steps of the true ``mu`` of one axle (module constants ``STEP_*``) whose window
    the estimate covers with valid samples, and the estimate's answer to each."""
    t = np.asarray(time, float)
    mu, est = np.asarray(mu, float), np.asarray(mu_est, float)
    valid = np.asarray(valid, bool) & np.isfinite(est)
    n = t.size
    if n < 3 or not valid.any():
        return []
    back = np.searchsorted(t, t - STEP_TIME)             # the sample STEP_TIME earlier
    hold_end = np.searchsorted(t, t + STEP_HOLD, side="right")
    held = _ranges(mu, np.arange(n), hold_end)            # the range of mu over the hold
    complete = t[hold_end - 1] >= t + 0.95 * STEP_HOLD    # the recording covers the hold
    out: list[StepResponse] = []
    resume = 0
    for k in np.flatnonzero(np.abs(mu - mu[back]) >= STEP_MIN):
        if k < resume:
            continue
        start = int(back[k])
        sign = np.sign(mu[k] - mu[start])
        # the end: the first sample from which mu holds within the band of the step
        lim = int(np.searchsorted(t, t[start] + 2 * STEP_TIME, side="right"))
        size = mu[k:lim] - mu[start]
        ends = np.flatnonzero((sign * size >= STEP_MIN) & (held[k:lim] <= STEP_BAND * np.abs(
            size)) & complete[k:lim])
        if ends.size == 0:
            continue
        end = k + int(ends[0])
        hold = int(hold_end[end])
        resume = hold
        if not valid[start:hold].all():
            continue
        size = float(mu[end] - mu[start])
        # past the new value: mu at the step's end until then, the truth from there
        past = sign * (est[start:hold] - np.concatenate([np.full(end - start, mu[end]),
                                                          mu[end:hold]]))
        band = max(STEP_BAND * abs(size), SETTLE_FLOOR)
        outside = np.flatnonzero(np.abs(est[end:hold] - mu[end:hold]) > band)
        if outside.size == 0:
            settling = 0.0
        elif end + outside[-1] == hold - 1:
            settling = STEP_HOLD
        else:
            settling = float(t[end + outside[-1] + 1] - t[end])
        out.append(StepResponse(at=float(t[end]), size=size,
                                overshoot=max(float(past.max()) / abs(size), 0.0),
                                settling=settling))
    return out


class LatencyHistogram:
    """Running percentiles of a delay [s] (e.g. input stamp to estimate published) in fixed
    bins of ``resolution`` up to ``limit`` (later values count in the last bin): constant memory
    however long the node runs."""

    def __init__(self, resolution: float = 1e-5, limit: float = 0.1):
        self.resolution = resolution
        self.counts = np.zeros(round(limit / resolution) + 1, np.int64)
        self.maximum = -np.inf

    def add(self, values: np.ndarray) -> None:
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
