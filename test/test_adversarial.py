"""Adversarial streams through every compiled entry point: the gate (``kernels.gate_block``),
the block path (``AdhesionPipeline.process_block``), the message path
(``AdhesionPipeline.process``), the node's message lane (``io.message_lane``) and every
estimator's block loop (``kernels.estimator_run``). Stamps equal, backwards, zero and far in
the future, a stream that opens with equal stamps, NaN, inf and 1e300 in positions and efforts,
empty and mismatched names, wrapped encoders and gaps: nothing raises, every message is either
estimated or counted under one message reason, and an estimate is finite wherever it is valid.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_message_lane import JOINTS, PHYSICAL, node_path, serialised

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.estimator import ESTIMATOR_NAMES, AdhesionEstimator
from adhesion_sensor.core.input_gate import MESSAGE_REASONS
from adhesion_sensor.core.parameters import settings_from
from adhesion_sensor.core.pipeline import AdhesionPipeline
from adhesion_sensor.io.message_lane import MessageLane

#: how each drawn message's stamp follows the previous one's [s]
STAMP_MOVES = ("next", "next", "next", "equal", "back", "reset", "zero", "future", "gap",
               "tiny")
#: what a drawn message's values hold
VALUES = ("good", "good", "good", "nan", "inf", "huge", "huge_torque", "wrap", "zero")
#: which names a drawn message carries
LAYOUTS = ("usual", "usual", "usual", "empty", "unknown", "subset", "reordered", "short")
HUGE = 1e300

#: one drawn message: (stamp move, values, layout)
message = st.tuples(st.sampled_from(STAMP_MOVES), st.sampled_from(VALUES),
                    st.sampled_from(LAYOUTS))
#: a stream: opening with k equal stamps, then the drawn messages between runs of good ones
streams = st.tuples(st.integers(0, 4), st.lists(message, min_size=1, max_size=40))
PROPERTY = settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))


def build(opening: int, drawn: list[tuple], seed: int = 0, good: int = 40) -> list[tuple]:
    """(stamp [s], names, positions [rad], efforts [N m]) messages: ``opening`` messages on
    the first stamp, then ``good`` ordinary 1 kHz messages before each drawn one."""
    rng = np.random.default_rng(seed)
    n = len(JOINTS)
    stamp, angle = 100.0, np.zeros(n)
    out = []

    def ordinary():
        nonlocal stamp
        stamp += 1e-3
        angle[:] += 0.04 + 1e-5 * rng.standard_normal(n)
        out.append((stamp, list(JOINTS), angle.copy(), np.full(n, 3000.0)))

    for _ in range(opening):
        out.append((stamp, list(JOINTS), angle.copy(), np.full(n, 3000.0)))
    for move, values, layout in drawn:
        for _ in range(good):
            ordinary()
        stamp = {"next": stamp + 1e-3, "equal": stamp, "back": stamp - 2e-3,
                 "reset": stamp - 5.0, "zero": 0.0, "future": min(stamp + 1.0e9, 2.1e9),
                 "gap": stamp + 0.5, "tiny": stamp + 1e-9}[move]
        position, effort = angle.copy(), np.full(n, 3000.0)
        if values == "nan":
            position[0] = np.nan
        elif values == "inf":
            effort[-1] = -np.inf
        elif values == "huge":
            position[:] = HUGE
        elif values == "huge_torque":
            effort[:] = HUGE
        elif values == "wrap":
            position = (position + np.pi) % (2 * np.pi) - np.pi
        elif values == "zero":
            position[:] = effort[:] = 0.0
        names = list(JOINTS)
        if layout == "empty":
            names, position, effort = [], position[:0], effort[:0]
        elif layout == "unknown":
            names = ["front_bogie_joint", *names[1:]]
        elif layout == "subset":
            names, position, effort = names[:2], position[:2], effort[:2]
        elif layout == "reordered":
            names, position, effort = names[::-1], position[::-1], effort[::-1]
        elif layout == "short":
            position = position[:-1]
        out.append((stamp, names, position, effort))
    for _ in range(good):
        ordinary()
    return out


def accounted(pipeline: AdhesionPipeline, sent: int, estimated: int) -> None:
    """Every message sent was estimated or counted under exactly one message reason."""
    counts = pipeline.gate.counts
    rejected = sum(counts.get(r, 0) for r in MESSAGE_REASONS)
    assert pipeline.gate.received == sent
    assert estimated + rejected == sent, dict(counts)


def sane(rows: np.ndarray) -> None:
    """Outputs (m, len(OUT_ROWS), n): finite estimates wherever valid, the flag only there."""
    valid = rows[:, kn.CONVERGED] == 1.0
    for row in range(kn.CONVERGED):
        assert np.isfinite(rows[:, row][valid]).all(), kn.OUT_ROWS[row]
    assert not (rows[:, kn.PEAK] == 1.0)[~valid].any()


@pytest.mark.parametrize("unwrap", [0.0, 2 * np.pi])
@PROPERTY
@given(streams)
def test_message_path_stays_up_and_accounts(unwrap, stream):
    pipeline = AdhesionPipeline(settings_from({**PHYSICAL, "joints": JOINTS,
                                               "unwrap_period": unwrap}))
    messages = build(*stream)
    estimated = 0
    for stamp, names, position, effort in messages:
        out = pipeline.process(stamp, names, position, effort)
        if out is not None:
            estimated += 1
            assert np.isfinite(out.output.estimate.mu[out.output.valid]).all()
    accounted(pipeline, len(messages), estimated)


@PROPERTY
@given(streams)
def test_block_path_stays_up_and_accounts(stream):
    """Runs of messages of the usual layout as blocks (the replay's path), the others one by
    one, in order; the first message alone (it sets up the estimator)."""
    pipeline = AdhesionPipeline(settings_from({**PHYSICAL, "joints": JOINTS}))
    messages = build(*stream)
    estimated = pipeline.process(*messages[0]) is not None
    run: list[tuple] = []

    def flush() -> int:
        if not run:
            return 0
        block = pipeline.process_block(np.array([m[0] for m in run]), JOINTS,
                                       np.array([m[2] for m in run]),
                                       np.array([m[3] for m in run]))
        run.clear()
        if block is None:
            return 0
        sane(block.rows)
        return len(block.stamp)

    for stamp, names, position, effort in messages[1:]:
        if names == JOINTS and len(position) == len(JOINTS):
            run.append((stamp, names, position, effort))
            continue
        estimated += flush()
        estimated += pipeline.process(stamp, names, position, effort) is not None
    estimated += flush()
    accounted(pipeline, len(messages), estimated)


@PROPERTY
@given(streams, st.sampled_from(ESTIMATOR_NAMES))
def test_message_lane_stays_up_and_accounts(stream, estimator):
    """The node's path (lane, else message path) on the serialised stream."""
    pipeline = AdhesionPipeline(settings_from({**PHYSICAL, "joints": JOINTS,
                                               "estimator": estimator}))
    lane = MessageLane(pipeline)
    messages = build(*stream)
    estimated = taken = 0
    for stamp, names, position, effort in messages:
        estimate, by_lane = node_path(pipeline, lane, serialised(stamp, names, position,
                                                                 effort))
        estimated += estimate is not None
        taken += by_lane
    accounted(pipeline, len(messages), estimated)
    assert taken > 0, "the lane took part"


@PROPERTY
@given(st.lists(st.sampled_from(STAMP_MOVES), min_size=1, max_size=60),
       st.lists(st.sampled_from([0.0, 1.0, np.nan, np.inf, -np.inf, HUGE, -HUGE, 5e6]),
                min_size=1, max_size=60))
def test_gate_decides_every_sample_and_hands_on_only_sane_ones(moves, values):
    """``gate_block`` alone: an estimated sample has a positive finite dt and finite inputs."""
    m, n = len(moves), 2
    stamps = np.empty(m)
    t = 10.0
    for k, move in enumerate(moves):
        t = {"next": t + 1e-3, "equal": t, "back": t - 2e-3, "reset": t - 5.0, "zero": 0.0,
             "future": min(t + 1.0e9, 2.1e9), "gap": t + 0.5, "tiny": t + 1e-9}[move]
        stamps[k] = t
    position = np.resize(np.array(values), (m, n)) + np.arange(m)[:, None] * 0.04
    effort = np.resize(np.array(values[::-1]), (m, n))
    out = kn.GateOut(np.zeros((m, n)), np.zeros((m, n)), np.zeros((m, n)),
                     np.zeros((m, n), bool), np.zeros((m, n), bool), np.zeros(m, np.int64),
                     np.zeros((m, n), np.int64))
    state = np.zeros((3, n))
    state[kn.LAST_JOINT_STAMP] = -np.inf
    config = np.array([0.1, 0.5, 1e6, 2 * np.pi, 1e-3])
    kn.gate_block(stamps, position, effort, -np.inf, state, config, kn.plain(out))
    active = out.active
    assert (out.dt[active] > 0.0).all() and np.isfinite(out.dt[active]).all()
    assert np.isfinite(out.theta[active]).all() and np.isfinite(out.torque[active]).all()
    decided = (out.message_code != 0) | active.any(axis=1)
    assert decided.all(), "every message is estimated or carries a reason"


@PROPERTY
@given(st.sampled_from(ESTIMATOR_NAMES),
       st.lists(st.tuples(st.integers(0, 599), st.sampled_from(
           ["dt0", "dt_tiny", "dt_long", "theta_huge", "theta_jump", "torque_huge",
            "torque_flip"])), min_size=1, max_size=12))
def test_every_estimator_survives_extreme_samples(estimator, events):
    """Each estimator's compiled loop on finite but extreme samples (what a gate with wide
    settings lets through, and dt 0): no exception, valid estimates finite, and it estimates
    again after the disturbance."""
    config = settings_from({**PHYSICAL, "estimator": estimator}).estimator
    m, n = 800, 2
    t = np.arange(m)[:, None] * 1e-3
    theta = 40.0 * t + np.zeros((m, n))
    torque = np.full((m, n), 3000.0)
    dt = np.full((m, n), 1e-3)
    for k, kind in events:
        if kind == "dt0":
            dt[k] = 0.0
        elif kind == "dt_tiny":
            dt[k] = 1e-300
        elif kind == "dt_long":
            dt[k] = 1e3
        elif kind == "theta_huge":
            theta[k] = HUGE
        elif kind == "theta_jump":
            theta[k:] += 1e12
        elif kind == "torque_huge":
            torque[k] = 1e15
        else:
            torque[k] = -torque[k]
    est = AdhesionEstimator(config, n, 1e-3, 50)
    rows = est.run(theta, torque, dt, np.ones((m, n), bool))
    sane(rows)
    after = 40.0 * (t[-1] + 1e-3 + t[:300]) + np.zeros((300, n))
    tail = est.run(after, np.full((300, n), 3000.0), np.full((300, n), 1e-3),
                   np.ones((300, n), bool))
    sane(tail)
    assert (tail[-1, kn.CONVERGED] == 1.0).all(), "estimating again after the disturbance"


def test_replay_of_an_adversarial_recording_stays_up_and_accounts(tmp_path, params_file):
    """A recording holding every drawn kind of message, replayed whole (every output)."""
    from adhesion_sensor.io.bagio import (
        JOINT_STATE,
        JOINT_STATES_TOPIC,
        BagWriter,
        joint_state_message,
    )
    from adhesion_sensor.tools.replay import run_replay

    drawn = [(move, values, layout) for move in STAMP_MOVES[3:] for values in VALUES[3:]
             for layout in ("usual", "unknown")] + [("next", "good", layout)
                                                    for layout in LAYOUTS[3:]]
    messages = [m for m in build(3, drawn, good=20) if len(m[2]) == len(m[1])]
    with BagWriter(tmp_path / "adversarial", "mcap") as bag:
        bag.open(JOINT_STATES_TOPIC, JOINT_STATE)
        for k, (stamp, names, position, effort) in enumerate(messages):
            bag.write(JOINT_STATES_TOPIC, JOINT_STATE,
                      joint_state_message(stamp, names, position, effort), (k + 1) * 1_000_000)
    report = run_replay(tmp_path / "adversarial", params_file, tmp_path / "out",
                        background=False)
    assert report["messages"] == len(messages)
    rejected = sum(report["rejections"].get(r, 0) for r in MESSAGE_REASONS)
    assert report["estimates_published"] + rejected == len(messages), report["rejections"]
    assert {"non_finite", "gap", "time_reset", "duplicate_stamp", "out_of_order",
            "unknown_joint", "implausible_torque"} <= set(report["rejections"])
    assert (tmp_path / "out" / "report.png").exists()
