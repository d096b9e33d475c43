"""Offline replay: a rosbag2 of joint_states through the same pipeline as the observer node.

``adhesion-replay BAG --params-file PARAMS.yaml --out DIR [--topic /joint_states]`` writes
DIR/estimates.csv, DIR/estimates/ (rosbag2 of AdhesionEstimate), DIR/report.json and
DIR/report.png. Output is assembled in a temporary folder beside DIR and moved into place only
when complete.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from adhesion_sensor.bagio import (
    ESTIMATE_TOPIC,
    JOINT_STATES_TOPIC,
    TRUTH_TOPIC,
    BagError,
    JointBlock,
    bag_topics,
    read_joint_state_blocks,
    read_topics,
    stamp_seconds,
)
from adhesion_sensor.estimator import ESTIMATOR_NAMES
from adhesion_sensor.kernels import CONVERGED, MU, MU_DOT, PEAK, SPEED
from adhesion_sensor.metrics import axle_metrics, flag_metrics, score_mask
from adhesion_sensor.parameters import ObserverSettings, load_params_file, settings_from
from adhesion_sensor.pipeline import AdhesionPipeline, SensorOutput, describe
from adhesion_sensor.replay_outputs import BackgroundWriter, OutputWriter

SIGNIFICANT_DIGITS = 9   # figures of report.json and the summary (float noise removed)


@dataclass
class Series:
    """Time series of one joint for metrics and plots."""

    stamp: list = field(default_factory=list)
    mu: list = field(default_factory=list)
    mu_dot: list = field(default_factory=list)
    motor_speed: list = field(default_factory=list)
    peak: list = field(default_factory=list)
    valid: list = field(default_factory=list)
    theta: list = field(default_factory=list)


@dataclass
class ReplayResult:
    """Everything one replay produced, in memory."""

    outputs: list[SensorOutput]
    series: dict[str, Series]
    truth: dict[int, tuple]
    pipeline: AdhesionPipeline
    messages: int
    seconds: float


class Progress:
    """A text progress bar on stderr (only when it is a terminal)."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.shown = max(total, 1), enabled, -1

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        pct = int(100 * done / self.total)
        if pct != self.shown:
            self.shown = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r[{bar:<25}] {pct:3d}% {done}/{self.total} messages")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def replay(bag: str | Path, settings: ObserverSettings, topic: str = JOINT_STATES_TOPIC,
           truth_topic: str = TRUTH_TOPIC, keep_outputs: bool = True,
           progress: bool = False, sink=None, max_series: int = 20_000) -> ReplayResult:
    """Run the pipeline over every JointState of ``topic`` in ``bag`` (log-time order).

    Streaming: each output goes to ``sink(output)`` as it is made; ``keep_outputs`` also keeps
    them in memory. The per-joint series (plots, metrics) keep every sample when the bag has the
    simulator's truth, otherwise at most about ``max_series`` evenly spaced samples."""
    topics = bag_topics(bag)
    if topic not in topics:
        raise BagError(f"{bag}: topic {topic} not in bag; topics: "
                       f"{', '.join(sorted(topics)) or '(none)'}")
    has_truth = truth_topic in topics
    wanted = [topic] + ([truth_topic] if has_truth else [])
    every = 1 if has_truth else max(1, -(-topics[topic] // max_series))
    run = _Run(AdhesionPipeline(settings), every, keep_outputs, sink,
               Progress(topics[topic], progress))
    truth: dict[int, tuple] = {}
    t0 = time.perf_counter()
    for item in read_joint_state_blocks(bag, topic, wanted[1:]):
        msg = item.message
        if item.topic == truth_topic:
            truth[round(stamp_seconds(msg.header.stamp) * 1e9)] = _truth_row(msg)
        elif isinstance(msg, JointBlock):
            run.block(msg)
        else:
            run.sample(msg)
    run.bar.update(run.count)
    run.bar.close()
    return ReplayResult(run.outputs, run.series, truth, run.pipeline, run.count,
                        time.perf_counter() - t0)


@dataclass
class _Run:
    """The state of one replay: outputs go to the sink, the kept list and the series."""

    pipeline: AdhesionPipeline
    every: int
    keep_outputs: bool
    sink: object
    bar: Progress
    count: int = 0
    outputs: list = field(default_factory=list)
    series: dict = field(default_factory=dict)

    def _emit(self, out: SensorOutput) -> None:
        if self.sink is not None:
            self.sink(out)
        if self.keep_outputs:
            self.outputs.append(out)

    def sample(self, sample) -> None:
        """One message, validated on its own."""
        self.count += 1
        out = self.pipeline.process(sample.stamp, sample.name, sample.position, sample.effort)
        if self.count % 1000 == 0:
            self.bar.update(self.count)
        if out is None:
            return
        self._emit(out)
        if self.count % self.every:
            return
        positions = dict(zip(sample.name, sample.position))
        e = out.output.estimate
        for k, joint in enumerate(out.joints):
            s = self.series.setdefault(joint, Series())
            s.stamp.append(sample.stamp)
            s.mu.append(e.mu[k])
            s.mu_dot.append(e.mu_dot[k])
            s.motor_speed.append(e.motor_speed[k])
            s.peak.append(bool(out.output.peak[k]))
            s.valid.append(bool(out.output.valid[k]))
            s.theta.append(positions[joint])

    def block(self, msg: JointBlock) -> None:
        """Messages of one layout: at once when the pipeline takes them as a block (the first
        message of a bag, which sets up the joints, goes alone), else one by one."""
        samples = msg.samples()
        start = 0
        if self.pipeline.estimator is None:
            self.sample(next(samples))
            start = 1
        stamp, position = msg.stamp[start:], msg.position[start:]
        block = self.pipeline.process_block(stamp, msg.name, position, msg.effort[start:]) \
            if len(stamp) else None
        if block is None:
            for sample in samples:
                self.sample(sample)
            return
        m = len(stamp)
        if self.sink is not None and hasattr(self.sink, "block") and not self.keep_outputs:
            self.sink.block(block)
        elif self.sink is not None or self.keep_outputs:
            for k in range(m):
                self._emit(block.output(k))
        kept = np.flatnonzero((self.count + 1 + np.arange(m)) % self.every == 0)
        self.count += m
        self.bar.update(self.count)
        for i, joint in enumerate(block.joints):
            _extend(self.series.setdefault(joint, Series()), stamp[kept], block.rows[kept, :, i],
                    position[kept, i])


def _extend(s: Series, stamp: np.ndarray, rows: np.ndarray, theta: np.ndarray) -> None:
    """Append samples of one joint from a block: stamps, kernel output rows (k, OUT_ROWS),
    measured angles."""
    s.stamp.extend(stamp.tolist())
    s.mu.extend(rows[:, MU].tolist())
    s.mu_dot.extend(rows[:, MU_DOT].tolist())
    s.motor_speed.extend(rows[:, SPEED].tolist())
    s.peak.extend((rows[:, PEAK] == 1.0).tolist())
    s.valid.extend((rows[:, CONVERGED] == 1.0).tolist())
    s.theta.extend(theta.tolist())


def _truth_row(msg) -> tuple:
    return (list(msg.joint_names), msg.mu, msg.mu_dot, msg.slope, list(msg.rail_condition),
            msg.motor_speed, msg.motor_angle, msg.creep_speed, msg.mu_max)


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
        "gains": vars(result.pipeline.estimator.observer.gains)
        if result.pipeline.estimator else None,
        "gain_warnings": settings.estimator.gain_warnings(settings.nominal_period),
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
            truth[key] = _truth_row(msg)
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


PLOT_POINTS = 20_000


def _thinned(s: Series, every: int) -> Series:
    """Every ``every``-th sample of ``s``, for the plot."""
    if every == 1:
        return s
    return Series(*(getattr(s, f.name)[::every] for f in fields(Series)))


def plot_report(path: Path, series: dict[str, Series], truth: dict, title: str,
                max_axles: int = 6) -> None:
    """Plots in the style of the paper's Figs. 4-11: mu, d(mu)/dt, theta, omega per axle."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    joints = list(series)[:max_axles]
    # at most about PLOT_POINTS points per line: a 20 kHz half hour would otherwise draw
    # tens of millions of points for the same picture
    every = max(1, max((len(s.stamp) for s in series.values()), default=0) // PLOT_POINTS)
    fig, axes = plt.subplots(4, len(joints), figsize=(4.2 * len(joints) + 1, 10),
                             squeeze=False, sharex="col")
    for col, joint in enumerate(joints):
        s = _thinned(series[joint], every)
        t = np.array(s.stamp)
        tr = truth_series(truth, joint, t)
        ax = axes[:, col]
        if tr is not None:
            tt = t[tr["matched"]]
            ax[0].plot(tt, tr["mu"], "r-", lw=1.5, label="actual")
            ax[1].plot(tt, tr["mu_dot"], "r-", lw=1.5, label="actual")
            ax[2].plot(tt, tr["motor_angle"], "r-", lw=1.5, label="actual")
            ax[3].plot(tt, tr["motor_speed"], "r-", lw=1.5, label="actual")
        ax[0].plot(t, s.mu, "k--", lw=1, label="observed")
        ax[1].plot(t, s.mu_dot, "k--", lw=1, label="observed")
        ax[2].plot(t, s.theta, "b:", lw=1, label="measured")
        ax[3].plot(t, s.motor_speed, "k--", lw=1, label="observed")
        peak = np.array(s.peak)
        if peak.any():
            ax[0].fill_between(t, 0, 1, where=peak, transform=ax[0].get_xaxis_transform(),
                               color="orange", alpha=0.25, label="peak flag")
        ax[0].set_title(joint, fontsize=9)
        for a, label in zip(ax, ("mu [-]", "dmu/dt [1/s]", "theta [rad]", "omega [rad/s]")):
            a.set_ylabel(label)
            a.grid(alpha=0.3)
        ax[0].legend(fontsize=7)
        ax[-1].set_xlabel("stamp [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run_replay(bag: str | Path, params_file: str | Path, out_dir: str | Path,
               topic: str = JOINT_STATES_TOPIC, truth_topic: str = TRUTH_TOPIC,
               storage: str = "sqlite3", plot: bool = True, progress: bool = False,
               estimator: str | None = None, force: bool = False,
               background: bool = True, bulk_outputs: bool = True) -> dict:
    """The whole tool: replay, then write every output atomically into ``out_dir``;
    ``background``: the CSV is written by a second process
    (``replay_outputs.BackgroundWriter``), else in this one; ``bulk_outputs`` false writes
    every output message by message (the benchmark's reference path).

    Raises:
        FileExistsError: ``out_dir`` exists (not empty) and ``force`` is false.
        BagError, ValueError: unreadable bag, bad parameters.
        OSError: the outputs could not be written.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not force and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise FileExistsError(f"{out_dir} exists; choose another --out or pass --force to "
                              f"replace it")
    params = load_params_file(params_file)
    if estimator:
        params["estimator"] = estimator
    settings = settings_from(params)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    # mode from the umask like any folder the user makes (mkdtemp would give 0700)
    staging = out_dir.parent / f".{out_dir.name}.partial.{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        writer = (BackgroundWriter if background else OutputWriter)(staging, storage)
        try:
            result = replay(bag, settings, topic, truth_topic, keep_outputs=False,
                            progress=progress, sink=writer if bulk_outputs else writer.__call__)
            # report and plot while the CSV process finishes its queue
            report = rounded(build_report(result, bag, settings))
            (staging / "report.json").write_text(json.dumps(report, indent=2, default=float))
            if plot:
                plot_report(staging / "report.png", result.series, result.truth,
                            f"adhesion replay: {Path(bag).name}")
        except BaseException:
            writer.close(abort=True)
            raise
        writer.close()
        if out_dir.is_dir():
            shutil.rmtree(out_dir)
        elif out_dir.exists():
            out_dir.unlink()
        staging.rename(out_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return report


def rounded(value):
    """``value`` (nested dicts/lists) with every float to SIGNIFICANT_DIGITS digits."""
    if isinstance(value, float):
        return float(f"{value:.{SIGNIFICANT_DIGITS}g}")
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [rounded(v) for v in value]
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-replay", description=__doc__.split("\n")[0])
    parser.add_argument("bag", help="rosbag2 directory (sqlite3 or mcap)")
    parser.add_argument("--params-file", required=True,
                        help="ROS 2 parameter YAML with an adhesion_observer section")
    parser.add_argument("--out", required=True,
                        help="output directory (refused if it exists, unless --force)")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    parser.add_argument("--topic", default=JOINT_STATES_TOPIC, help="JointState topic")
    parser.add_argument("--truth-topic", default=TRUTH_TOPIC, help="simulator truth topic")
    parser.add_argument("--storage", default="sqlite3", choices=("sqlite3", "mcap"),
                        help="storage of DIR/estimates")
    parser.add_argument("--no-plot", action="store_true", help="skip report.png")
    parser.add_argument("--estimator", default=None, choices=ESTIMATOR_NAMES,
                        help="override the parameter file's estimator")
    args = parser.parse_args(argv)
    try:
        report = run_replay(args.bag, args.params_file, args.out, args.topic, args.truth_topic,
                            args.storage, not args.no_plot, progress=sys.stderr.isatty(),
                            estimator=args.estimator, force=args.force)
    except (BagError, ValueError, OSError) as exc:
        print(f"adhesion-replay: error: {exc}", file=sys.stderr)
        return 2
    print(f"{report['messages']} messages, {report['estimates_published']} estimates, "
          f"rejections: {report['rejections'] or 'none'} -> {args.out}")
    for joint, m in report["metrics"].items():
        f = m["flag"]
        delay = f["detection_delay_max"]
        print(f"  {joint}: mu RMSE {m['mu_rmse']:.5f}, d(mu)/dt MAE {m['mu_dot_mae']:.5f} /s; "
              f"flag: {100 * f['stable_flagged_share']:.2f} % of stable time flagged, "
              f"{f['false_rises']} false rises, slips {f['episodes']} (missed {f['missed']}), "
              f"detection delay {'-' if delay is None else f'{1000 * delay:.0f} ms'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
