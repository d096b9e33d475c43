"""The replay's report: error and flag metrics against the simulator's truth, report.json
content, the paper-style plot, and the series of a live recording."""

from __future__ import annotations

import math
import textwrap
import traceback
from pathlib import Path

import numpy as np

from adhesion_sensor.core.metrics import axle_metrics, flag_metrics, score_mask
from adhesion_sensor.core.parameter_watch import inertia_message
from adhesion_sensor.core.parameters import ObserverSettings
from adhesion_sensor.core.pipeline import describe
from adhesion_sensor.core.plausibility import Finding, encoder_finding
from adhesion_sensor.io.bagio import (
    ESTIMATE_TOPIC,
    JOINT_STATES_TOPIC,
    TRUTH_TOPIC,
    read_topics,
    stamp_seconds,
)
from adhesion_sensor.io.replay_outputs import process_context
from adhesion_sensor.tools.replay_run import ReplayResult, Series, truth_row

SIGNIFICANT_DIGITS = 9   # figures of report.json and the summary (float noise removed)


def truth_series(truth: dict, joint: str, stamps: np.ndarray) -> dict | None:
    """Truth arrays of ``joint`` at those ``stamps`` that have a truth sample (their mask under
    'matched'); None when none has."""
    if not truth:
        return None
    rows, matched = [], np.zeros(len(stamps), bool)
    for k, t in enumerate(stamps):
        row = truth.get(round(t * 1e9))
        if row is not None and joint in row[0]:
            rows.append((row, row[0].index(joint)))
            matched[k] = True
    if not rows:
        return None
    return {
        "matched": matched,
        "mu": np.array([r[1][i] for r, i in rows]),
        "mu_dot": np.array([r[2][i] for r, i in rows]),
        "slope": np.array([r[3][i] for r, i in rows]),
        "labels": [[r[4][i]] for r, i in rows],
        "motor_speed": np.array([r[5][i] for r, i in rows]),
        "motor_angle": np.array([r[6][i] for r, i in rows]),
        "creep_speed": np.array([r[7][i] for r, i in rows]),
        "mu_max": np.array([r[8][i] for r, i in rows]),
    }


def build_metrics(series: dict[str, Series], truth: dict) -> dict:
    """Per-axle error metrics of ``series`` against the simulator's truth (when present)."""
    metrics = {}
    for joint, s in series.items():
        t = np.array(s.stamp)
        tr = truth_series(truth, joint, t) if t.size else None
        if tr is None:
            continue
        m, t = tr["matched"], t[tr["matched"]]
        metrics[joint] = axle_metrics(
            t, tr["mu"], tr["mu_dot"], tr["slope"], np.array(s.mu)[m], np.array(s.mu_dot)[m],
            np.array(s.peak)[m], score_mask(t, tr["labels"], 0)).as_dict()
        metrics[joint]["samples_without_truth"] = int((~m).sum())
        metrics[joint]["flag"] = flag_metrics(
            t, tr["slope"], tr["mu"], tr["mu_max"], tr["creep_speed"], np.array(s.peak)[m],
            np.array(s.valid)[m]).as_dict()
    return metrics


def findings(result: ReplayResult) -> list[dict]:
    """What the recording says against the parameters, per joint: the encoder's counts
    (``encoder_finding``) and J_m (``InertiaScan``, the node's rule)."""
    estimator, joints = result.pipeline.estimator, result.pipeline.gate.joints
    if estimator is None:
        return []
    found = [f for j, q in zip(joints, estimator.encoder_step)
             for f in encoder_finding(j, float(q))]
    scan = result.inertia
    for i, joint in enumerate(joints if scan is not None else []):
        estimate, contradicted = scan.verdict(i)
        if contradicted:
            words = inertia_message(float(scan.inertia[i]), estimate)
            found.append(Finding("motor_inertia", joint,
                                 f"{words} ({estimate.windows} torque steps)"))
    return [vars(f) for f in found]


def build_report(result: ReplayResult, bag: str | Path, settings: ObserverSettings) -> dict:
    """Summary, rejection counts and (with truth) per-axle error metrics."""
    gate = result.pipeline.gate
    durations = [s.stamp[-1] - s.stamp[0] for s in result.series.values() if s.stamp]
    return {
        "bag": str(bag),
        "messages": result.messages,
        "estimates_published": result.pipeline.published,
        "joints": gate.joints,
        "duration": max(durations, default=0.0),
        "rejections": dict(result.pipeline.counts),
        "rejection_reasons": {k: describe(k) for k in result.pipeline.counts},
        "resets": {j: {"count": h.resets, "last_stamp": h.last_reset_stamp,
                       "last_reason": h.last_reset_reason}
                   for j, h in result.pipeline.health.items() if h.resets},
        "unknown_joints": sorted(gate.unknown_names),
        "replay_seconds": round(result.seconds, 3),
        "messages_per_second": round(result.messages / result.seconds, 1)
        if result.seconds > 0 else None,
        "gains": {name: np.asarray(value).tolist() for name, value in
                  vars(result.pipeline.estimator.observer.gains).items()}
        if result.pipeline.estimator else None,
        # gains rule 6: the bandwidth mu came at in the end, from the learnt encoder steps
        "mu_bandwidth": result.pipeline.estimator.mu_bandwidth
        if result.pipeline.estimator else None,
        "encoder_step": {j: None if math.isnan(q) else float(q) for j, q in
                         zip(gate.joints, result.pipeline.estimator.encoder_step)}
        if result.pipeline.estimator else None,
        "gain_warnings": settings.estimator.gain_warnings(settings.nominal_period),
        # the learnt encoder steps: angles not in radians of the motor shaft, or too coarse
        # for the peak flag (plausibility.MIN_ENCODER_COUNTS)
        "findings": findings(result),
        "metrics": build_metrics(result.series, result.truth),
    }


def read_live_bag(bag: str | Path, estimate_topic: str = ESTIMATE_TOPIC,
                  truth_topic: str = TRUTH_TOPIC, joint_topic: str = JOINT_STATES_TOPIC
                  ) -> tuple[dict[str, Series], dict]:
    """Series of the AdhesionEstimate messages recorded from a live node, plus the truth."""
    series: dict[str, Series] = {}
    truth: dict[int, tuple] = {}
    angles: dict[int, dict] = {}
    for item in read_topics(bag, [estimate_topic, truth_topic, joint_topic]):
        msg = item.message
        key = round(stamp_seconds(msg.header.stamp) * 1e9)
        if item.topic == truth_topic:
            truth[key] = truth_row(msg)
        elif item.topic == joint_topic:
            angles[key] = dict(zip(msg.name, msg.position))
        else:
            for k, joint in enumerate(msg.joint_names):
                s = series.setdefault(joint, Series())
                s.stamp.append(key * 1e-9)
                s.mu.append(msg.mu[k])
                s.mu_dot.append(msg.mu_dot[k])
                s.motor_speed.append(msg.motor_speed[k])
                s.peak.append(bool(msg.peak[k]))
                s.valid.append(bool(msg.valid[k]))
                s.theta.append(angles.get(key, {}).get(joint, np.nan))
    return series, truth


PLOT_BUCKETS = 1500     # time buckets per line (about 4 per pixel column at the saved size)


def envelope(t: np.ndarray, y: np.ndarray, buckets: int = PLOT_BUCKETS
             ) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to the minimum and the maximum of each of ``buckets`` equal runs of
    samples, drawn at the run's start: the picture of every sample at the plot's resolution
    (spikes kept), with at most 2 x ``buckets`` points; NaN only where a run is all NaN."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    if len(t) <= 2 * buckets:
        return t, y
    starts = np.linspace(0, len(t), buckets, endpoint=False).astype(int)
    low, high = np.fmin.reduceat(y, starts), np.fmax.reduceat(y, starts)
    return np.repeat(t[starts], 2), np.column_stack([low, high]).reshape(-1)


def plot_panels(series: dict[str, Series], truth: dict, max_axles: int = 6) -> list[dict]:
    """What the paper-style plot (Figs. 4-11) draws, as small arrays: per axle (the first
    ``max_axles``) its joint, four rows of lines (mu, d(mu)/dt, theta, omega; each line
    (t, y, style, width, label), truth first) and the peak flag, all as ``envelope`` (a 20 kHz
    half hour would otherwise draw tens of millions of points for the same picture)."""
    panels = []
    starts = [s.stamp[0] for s in series.values() if s.stamp]
    start = min(starts) if starts else 0.0        # the bag's first estimated stamp [s]
    for joint in list(series)[:max_axles]:
        s = series[joint]
        stamps = np.array(s.stamp)
        t = stamps - start                        # drawn from the bag's start
        rows: list[list[tuple]] = [[], [], [], []]
        tr = truth_series(truth, joint, stamps)
        if tr is not None:
            tt = t[tr["matched"]]
            for row, name in zip(rows, ("mu", "mu_dot", "motor_angle", "motor_speed")):
                row.append((*envelope(tt, tr[name]), "r-", 1.5, "actual"))
        for row, values, style, label in zip(
                rows, (s.mu, s.mu_dot, s.theta, s.motor_speed), ("k--", "k--", "b:", "k--"),
                ("observed", "observed", "measured", "observed")):
            row.append((*envelope(t, values), style, 1.0, label))
        panels.append({"joint": joint, "rows": rows, "start": start,
                       "flag": envelope(t, np.array(s.peak, float))})
    return panels


def draw_panels(path: Path | str, panels: list[dict], title: str) -> None:
    """Draw ``plot_panels`` into the PNG ``path``, on a bare Figure with the Agg canvas
    (pyplot's import and figure manager cost a third more time than the drawing needs)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not panels:          # nothing estimated: say so rather than draw empty axes
        fig = Figure(figsize=(7, 1.6))
        FigureCanvasAgg(fig)
        fig.text(0.5, 0.6, title, ha="center", fontsize=10)
        fig.text(0.5, 0.3, "no sample of the observed joints was estimated: see the "
                 "rejections in report.json", ha="center", fontsize=9)
        fig.savefig(path, dpi=90, pil_kwargs={"compress_level": 1})
        return
    fig = Figure(figsize=(4.2 * len(panels) + 1, 10))
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, len(panels), squeeze=False, sharex="col")
    for col, panel in enumerate(panels):
        ax = axes[:, col]
        for a, lines in zip(ax, panel["rows"]):
            for t, y, style, width, label in lines:
                a.plot(t, y, style, lw=width, label=label)
        flag_t, flag = panel["flag"]
        if flag.any():
            ax[0].fill_between(flag_t, 0, 1, where=flag > 0, step="post",
                               transform=ax[0].get_xaxis_transform(), color="orange",
                               alpha=0.25, label="peak flag")
        ax[0].set_title(panel["joint"], fontsize=9)
        for a, label in zip(ax, ("mu [-]", "dmu/dt [1/s]", "theta [rad]", "omega [rad/s]")):
            a.set_ylabel(label)
            a.grid(alpha=0.3)
        ax[-1].set_xlabel(f"time from the bag's start [s] (stamp {panel['start']:.3f} s)")
    # one legend for the figure, placed below the axes, not searched for ("best" scans every
    # line's points)
    entries = {}
    for a in axes[0]:
        for handle, label in zip(*a.get_legend_handles_labels()):
            entries.setdefault(label, handle)
    fig.legend(list(entries.values()), list(entries), loc="lower center", fontsize=8,
               ncols=len(entries), frameon=False)
    width = fig.get_figwidth()
    # wrapped to the figure's width (a long bag name on one axle would be cut off)
    title = textwrap.fill(title, int(11 * width))
    fig.suptitle(title, fontsize=10)
    # fixed margins: tight_layout would draw the whole figure once more to measure it
    top = 0.95 - 0.02 * (title.count("\n") + 1)
    fig.subplots_adjust(left=0.9 / width, right=1 - 0.2 / width, top=top, bottom=0.085,
                        wspace=0.9 / 4.2, hspace=0.12)
    # zlib level 1: a third of the default's encoding time for a slightly larger file
    fig.savefig(path, dpi=90, pil_kwargs={"compress_level": 1})


def plot_report(path: Path, series: dict[str, Series], truth: dict, title: str,
                max_axles: int = 6) -> None:
    """The paper-style plot of ``series`` (and the truth) into the PNG ``path``."""
    draw_panels(path, plot_panels(series, truth, max_axles), title)


def _plot_worker(jobs) -> None:
    """The plot process: matplotlib imported at once (while the replay runs), then one
    ``draw_panels`` job from the pipe ``jobs``; replies None or the error."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: F401
        from matplotlib.figure import Figure  # noqa: F401
        job = jobs.recv()
    except EOFError:              # the replay ended without a plot
        return
    if job is None:
        return
    try:
        draw_panels(*job)
        jobs.send(None)
    except BaseException:
        jobs.send(traceback.format_exc(limit=3))


class BackgroundPlot:
    """report.png drawn by a second process (forked; spawned where fork is missing) that
    imports matplotlib while the replay runs, and draws while the estimate bag finishes:
    the plot leaves the command's critical path. ``wait`` raises OSError with the plot
    process's error if it failed."""

    def __init__(self):
        context = process_context()
        self._jobs, child = context.Pipe()
        self._process = context.Process(target=_plot_worker, args=(child,),
                                        name="adhesion-replay-plot", daemon=True)
        self._process.start()
        child.close()

    def draw(self, path: Path, panels: list[dict], title: str) -> None:
        """Hand over the plot (``plot_panels``); returns at once."""
        self._jobs.send((str(path), panels, title))

    def wait(self) -> None:
        """Until the plot is written; OSError if it could not be."""
        try:
            reason = self._jobs.recv()
        except EOFError:
            reason = f"the plot process ended with exit code {self._process.exitcode}"
        self._process.join()
        if reason is not None:
            raise OSError(f"drawing report.png failed: {reason}")

    def close(self) -> None:
        """Stop the plot process if it still runs (after a failure elsewhere)."""
        if self._process.is_alive():
            self._process.kill()
        self._process.join()
        self._jobs.close()


def rounded(value):
    """``value`` (nested dicts/lists) with every float to SIGNIFICANT_DIGITS digits."""
    if isinstance(value, float):
        return float(f"{value:.{SIGNIFICANT_DIGITS}g}")
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [rounded(v) for v in value]
    return value
