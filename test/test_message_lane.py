"""The node's compiled lane (``io.message_lane``) against the message path it stands in for:
the same estimate bytes, counts and health for every message, on streams with the faults the
gate counts, other layouts, divergence resets and every estimator."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hyp_settings
from hypothesis import strategies as st

from adhesion_sensor.core.estimator import ESTIMATOR_NAMES
from adhesion_sensor.core.interfaces import estimate_fields
from adhesion_sensor.core.parameters import settings_from
from adhesion_sensor.core.pipeline import AdhesionPipeline
from adhesion_sensor.io.bagio import (
    JOINT_STATE,
    decode_joint_state,
    encode_estimate,
    encode_joint_states,
    header,
    typestore,
)
from adhesion_sensor.io.message_lane import MessageLane

JOINTS = ["axle_1_motor_joint", "axle_2_motor_joint", "axle_3_motor_joint"]
PHYSICAL = {"motor_inertia": 40.0, "gear_ratio": 2.6, "wheel_radius": 0.625,
            "axle_load": 25000.0}


def observer_settings(estimator: str = "smo", **extra):
    return settings_from({**PHYSICAL, "estimator": estimator, **extra})


def message_path(pipeline: AdhesionPipeline, raw: bytes) -> bytes | None:
    """What the node did before the lane: decode, process, encode."""
    sample = decode_joint_state(raw)
    out = pipeline.process(sample.stamp, sample.name, sample.position, sample.effort)
    if out is None:
        return None
    return encode_estimate(sample.sec, sample.nanosec, out.joints, estimate_fields(out.output),
                           sample.frame_id)


def node_path(pipeline: AdhesionPipeline, lane: MessageLane, raw: bytes) -> tuple:
    """What the node does now (``ObserverMixin._on_joint_states``): (estimate, lane took it)."""
    taken = lane.process(raw)
    if taken is not None:
        return taken[0], True
    estimate = message_path(pipeline, raw)
    if estimate is not None:
        lane.learn(raw)
    return estimate, False


def serialised(seconds, names, position, effort, frame_id="", velocity=()):
    """Any JointState layout, by rosbags' serialiser."""
    t = typestore().types
    msg = t[JOINT_STATE](header=header(seconds, frame_id), name=list(names),
                         position=np.ascontiguousarray(position, float),
                         velocity=np.ascontiguousarray(velocity, float),
                         effort=np.ascontiguousarray(effort, float))
    return bytes(typestore().serialize_cdr(msg, JOINT_STATE))


def stream(m: int = 1500, seed: int = 0, quantum: float = 0.0) -> list[bytes]:
    """m messages at 1 kHz of three axles (40 rad/s, torque swinging 2000 +- 3000 N m, encoder
    noise, or angles on a lattice of ``quantum`` [rad]) in the usual layout."""
    rng = np.random.default_rng(seed)
    stamps = 3_000_000_000 + np.arange(m, dtype=np.int64) * 1_000_000
    t = stamps * 1e-9
    n = len(JOINTS)
    position = 40.0 * t[:, None] + 0.01 * np.arange(n) + 1e-4 * rng.standard_normal((m, n))
    if quantum:
        position = np.round(position / quantum) * quantum
    effort = 2000.0 + 3000.0 * np.sin(2.0 * t[:, None]) + np.zeros((m, n))
    return [row.tobytes() for row in encode_joint_states(stamps, JOINTS, position, effort)]


def faulty(raws: list[bytes]) -> list[bytes]:
    """``raws`` with every kind of message the lane must leave to the message path."""
    raws = list(raws)

    def sample(k):
        return decode_joint_state(raws[k])

    def at(k, **change):
        s = sample(k)
        fields = {"seconds": s.stamp, "names": s.name, "position": s.position,
                  "effort": s.effort, **change}
        raws[k] = serialised(**fields)

    at(300, position=[np.nan, 1.0, 2.0])
    at(310, effort=[0.0, np.inf, 0.0])
    at(320, effort=[0.0, 2e6, 0.0])                                  # implausible torque
    raws[330] = raws[329]                                            # duplicate stamp
    raws[340], raws[341] = raws[341], raws[340]                      # out of order
    at(350, names=[*JOINTS, "pantograph_joint"], position=[*sample(350).position, 0.0],
       effort=[*sample(350).effort, 0.0])                            # unknown joint
    at(360, names=JOINTS[::-1], position=sample(360).position[::-1],
       effort=sample(360).effort[::-1])                              # another order
    at(370, names=JOINTS[:2], position=sample(370).position[:2],
       effort=sample(370).effort[:2])                                # a missing joint
    for k in range(380, 400):                                        # another layout
        at(k, velocity=np.full(3, 40.0))
    for k in range(400, 420):                                        # and another
        at(k, frame_id="base_link")
    for k in range(600, len(raws)):                                  # a gap of 0.3 s
        s = sample(k)
        raws[k] = serialised(s.stamp + 0.3, s.name, s.position, s.effort)
    raws[900] = raws[400][:40]                                       # truncated
    return raws


def compare(settings, raws: list[bytes]) -> int:
    """Feed ``raws`` to the message path and to the node's lane + message path; assert equal
    estimates, counts and health; returns how many messages the lane took."""
    reference, pipeline = AdhesionPipeline(settings), AdhesionPipeline(settings)
    lane = MessageLane(pipeline)
    taken = 0
    for k, raw in enumerate(raws):
        try:
            expected = message_path(reference, raw)
        except ValueError:                         # undecodable: the lane must not take it
            assert lane.process(raw) is None
            continue
        got, by_lane = node_path(pipeline, lane, raw)
        assert got == expected, f"message {k}"
        taken += by_lane
    assert pipeline.counts == reference.counts
    assert pipeline.published == reference.published
    assert pipeline.gate.received == reference.gate.received
    assert pipeline.health == reference.health
    return taken


@pytest.mark.parametrize("estimator", ESTIMATOR_NAMES)
def test_lane_equals_the_message_path_through_every_fault(estimator):
    raws = faulty(stream())
    taken = compare(observer_settings(estimator), raws)
    assert taken > 0.9 * len(raws), "the usual message takes the lane"


def test_lane_equals_the_message_path_while_it_learns_the_encoder():
    """On a 4096-count encoder the mu observer is retuned to the learnt step mid-stream (gains
    rule 6): from the same sample on both paths."""
    settings = observer_settings()
    assert compare(settings, faulty(stream(quantum=2 * np.pi / 4096))) > 1000
    pipeline = AdhesionPipeline(settings)
    lane = MessageLane(pipeline)
    for raw in stream(300, quantum=2 * np.pi / 4096):
        node_path(pipeline, lane, raw)
    estimator = pipeline.estimator
    assert estimator.encoder_step == pytest.approx(np.full(3, 2 * np.pi / 4096))
    assert estimator.mu_bandwidth != estimator.observer.gains.filter_bandwidth


def test_lane_takes_no_other_layout_and_changes_nothing():
    settings = observer_settings()
    pipeline = AdhesionPipeline(settings)
    lane = MessageLane(pipeline)
    raws = stream(200)
    for raw in raws[:100]:
        node_path(pipeline, lane, raw)
    s = decode_joint_state(raws[100])
    others = [serialised(s.stamp, s.name, s.position, s.effort, frame_id="odom"),
              serialised(s.stamp, s.name, s.position, s.effort, velocity=[1.0, 2.0, 3.0]),
              serialised(s.stamp, JOINTS[::-1], s.position, s.effort),
              serialised(s.stamp - 0.01, s.name, s.position, s.effort),
              serialised(s.stamp, s.name, [0.0, np.nan, 0.0], s.effort),
              raws[100][:-8], raws[100] + b"\x00"]
    state = pipeline.estimator.observer.state.copy()
    stamps = pipeline.gate.last_joint_stamp.copy()
    for raw in others:
        assert lane.process(raw) is None
    assert (pipeline.estimator.observer.state == state).all()
    assert (pipeline.gate.last_joint_stamp == stamps).all()
    assert lane.process(raws[100]) is not None


def test_lane_accounts_a_divergence_reset():
    """A stuck encoder on axle 1 (``test_diagnostics``): the divergence watch resets it on
    the lane's path as on the message path, at the same stamp."""
    raws = stream(1200)
    stuck = decode_joint_state(raws[600]).position[0] + 50.0
    for k in range(600, 900):
        s = decode_joint_state(raws[k])
        raws[k] = encode_joint_states(np.array([s.sec * 10**9 + s.nanosec]), JOINTS,
                                      np.array([[stuck, *s.position[1:]]]),
                                      s.effort[None, :])[0].tobytes()
    settings = observer_settings()
    compare(settings, raws)
    pipeline = AdhesionPipeline(settings)
    lane = MessageLane(pipeline)
    for raw in raws:
        node_path(pipeline, lane, raw)
    assert pipeline.counts["divergence"] >= 1
    assert pipeline.health[JOINTS[0]].last_reset_reason == "divergence"


def wrapped(raws: list[bytes]) -> list[bytes]:
    """``raws`` with their angles wrapped to [-pi, pi), as an absolute encoder reports them."""
    out = []
    for raw in raws:
        try:
            s = decode_joint_state(raw)
        except ValueError:                         # a truncated message stays as it is
            out.append(raw)
            continue
        out.append(serialised(s.stamp, s.name, (s.position + np.pi) % (2 * np.pi) - np.pi,
                              s.effort, s.frame_id, s.velocity))
    return out


@pytest.mark.parametrize("estimator", ["smo", "smo_implicit"])
def test_lane_unwraps_as_the_message_path_does(estimator):
    """A wrapped encoder (``unwrap_period`` 2 pi) takes the lane, faults and all; the
    estimates are the message path's, byte for byte."""
    unwrap = observer_settings(estimator, unwrap_period=2 * np.pi)
    clean = wrapped(stream())
    assert compare(unwrap, clean) >= len(clean) - 2
    raws = wrapped(faulty(stream()))
    assert compare(unwrap, raws) > 0.8 * len(raws)


@hyp_settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(20, 280), st.sampled_from(
    ["nan", "gap", "back", "reset", "torque", "order"])), max_size=6))
def test_lane_equals_the_message_path_on_random_faults(events):
    raws = stream(300, seed=len(events))
    for k, kind in events:
        s = decode_joint_state(raws[k])
        if kind == "order":
            raws[k] = serialised(s.stamp, JOINTS[::-1], s.position[::-1], s.effort[::-1])
            continue
        stamp = {"gap": s.stamp + 0.2, "back": s.stamp - 0.003,
                 "reset": s.stamp - 1.0}.get(kind, s.stamp)
        position = [np.nan, *s.position[1:]] if kind == "nan" else s.position
        effort = [*s.effort[:2], 5e6] if kind == "torque" else s.effort
        raws[k] = serialised(stamp, s.name, position, effort)
    compare(observer_settings(), raws)
