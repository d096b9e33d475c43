"""The replay loop: a rosbag2 of joint_states through the node's pipeline, outputs to a sink
(``io.replay_outputs.EstimateSink``), per-joint series and the simulator's truth kept for the
report (``replay_report``)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adhesion_sensor.core.parameter_watch import InertiaScan
from adhesion_sensor.core.parameters import ObserverSettings
from adhesion_sensor.core.pipeline import AdhesionPipeline, BlockOutput, SensorOutput
from adhesion_sensor.io.bagio import (
    JOINT_STATES_TOPIC,
    TRUTH_TOPIC,
    BagError,
    JointBlock,
    bag_topics,
    read_joint_state_blocks,
    stamp_seconds,
)
from adhesion_sensor.io.replay_outputs import EstimateSink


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
    inertia: InertiaScan | None = None    # J_m from the recording (the report's findings)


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
           progress: bool = False, sink: EstimateSink | Callable[[SensorOutput], None] | None
           = None, max_series: int = 20_000) -> ReplayResult:
    """Run the pipeline over every JointState of ``topic`` in ``bag`` (log-time order).

    Streaming: each output goes to ``sink(output)`` as it is made (blocks to ``sink.block``
    when the sink has it and outputs are not kept); ``keep_outputs`` also keeps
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
    names: set[str] = set()          # every joint name the recording's messages carry
    t0 = time.perf_counter()
    for item in read_joint_state_blocks(bag, topic, wanted[1:]):
        msg = item.message
        if item.topic == truth_topic:
            truth[round(stamp_seconds(msg.header.stamp) * 1e9)] = truth_row(msg)
            continue
        names.update(msg.name)
        if isinstance(msg, JointBlock):
            run.block(msg)
        else:
            run.sample(msg)
    run.bar.update(run.count)
    run.bar.close()
    absent = [joint for joint in settings.joints if joint not in names]
    if absent:
        raise ValueError(f"{bag}: joint(s) {', '.join(absent)} of the parameter 'joints' are "
                         f"in no {topic} message; the recording's joints: "
                         f"{', '.join(sorted(names)) or '(none)'}")
    return ReplayResult(run.outputs, run.series, truth, run.pipeline, run.count,
                        time.perf_counter() - t0, run.inertia)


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
    inertia: InertiaScan | None = None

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
        """Messages of one layout: at once when the pipeline takes them as a block (any content;
        the first message of a bag, which sets up the joints, goes alone), else one by one (a
        layout that is not the observed joints)."""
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
        if self.inertia is None:
            settings = self.pipeline.settings
            self.inertia = InertiaScan(len(block.joints), settings.estimator.axle.motor_inertia,
                                       settings.gate.unwrap_period,
                                       settings.gate.max_abs_torque)
        self.inertia.feed(stamp, position, msg.effort[start:])
        if self.sink is not None and hasattr(self.sink, "block") and not self.keep_outputs:
            for part in block.runs():
                if isinstance(part, BlockOutput):
                    self.sink.block(part)
                else:
                    self.sink(part)
        elif self.sink is not None or self.keep_outputs:
            for k in range(len(block.stamp)):
                self._emit(block.output(k))
        index = np.arange(m) if block.index is None else block.index
        kept = np.flatnonzero((self.count + 1 + index) % self.every == 0)
        self.count += m
        self.bar.update(self.count)
        theta = position[index[kept]]
        for i, joint in enumerate(block.joints):
            rows = kept if block.active is None else kept[block.active[kept, i]]
            if len(rows):
                _extend(self.series.setdefault(joint, Series()), block, rows, i,
                        theta[np.searchsorted(kept, rows), i])


def _extend(s: Series, block: BlockOutput, rows: np.ndarray, axle: int,
            theta: np.ndarray) -> None:
    """Append the messages ``rows`` of the block's estimates for one axle: stamps, estimates,
    measured angles."""
    s.stamp.extend(block.stamp[rows].tolist())
    for name, column in (("mu", "mu"), ("mu_dot", "mu_dot"), ("motor_speed", "motor_speed"),
                         ("peak", "peak"), ("valid", "converged")):
        getattr(s, name).extend(block.column(column)[rows, axle].tolist())
    s.theta.extend(theta.tolist())


def truth_row(msg) -> tuple:
    """The PlantState fields the report uses, by position (``replay_report.truth_series``)."""
    return (list(msg.joint_names), msg.mu, msg.mu_dot, msg.slope, list(msg.rail_condition),
            msg.motor_speed, msg.motor_angle, msg.creep_speed, msg.mu_max)
