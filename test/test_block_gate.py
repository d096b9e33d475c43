"""Blocks of any content (issue #27): a recording with a wrapped encoder, stamp jitter,
repeated and reordered messages, NaN and implausible values, gaps and time resets takes the
compiled block path and gives what the message-by-message path gives, bit for bit, with the
same counts and health figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adhesion_sensor.core.parameters import load_params_file, settings_from
from adhesion_sensor.core.pipeline import AdhesionPipeline
from adhesion_sensor.io.bagio import (
    JOINT_STATE,
    JOINT_STATES_TOPIC,
    BagWriter,
    joint_state_message,
    read_joint_states,
)
from adhesion_sensor.tools.replay_run import replay

NAMES = [f"axle_{i}_motor_joint" for i in range(1, 4)]
TWO_PI = 2.0 * math.pi


def faulty_recording(path, wrap: bool, seed: int = 5) -> None:
    """6 s at 1 kHz of three axles: 20 us jitter, a message sent twice every 1,000 and one
    pair swapped, NaN and implausible samples, a 0.2 s gap, a 2 s jump back, a message with
    no usable joint (once on its own, once with the jump back), angles wrapped to [-pi, pi)."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(1, 6000):
        t = k * 1e-3 + rng.uniform(-20e-6, 20e-6) + (0.2 if k > 3000 else 0.0) \
            - (2.0 if k > 4500 else 0.0)
        pos = [40.0 * t + 3.0 * t * t + 0.3 * i for i in range(3)]
        eff = [2000.0 + 3000.0 * t, 2500.0, 1800.0 + 200.0 * math.sin(7 * t)]
        if wrap:
            pos = [(p + math.pi) % TWO_PI - math.pi for p in pos]
        if k % 1000 == 500:
            pos[1] = float("nan")
        if k % 1501 == 0:
            eff[2] = float("nan")
        if k == 2500:
            eff[0] = 5e7
        if k in (3500, 4501):
            pos = [float("nan")] * 3
        rows.append((t, pos, eff))
        if k % 1000 == 0:
            rows.append((t, pos, eff))                 # sent twice
    rows[1700], rows[1701] = rows[1701], rows[1700]   # out of order
    with BagWriter(path, "sqlite3") as bag:
        bag.open(JOINT_STATES_TOPIC, JOINT_STATE)
        for n, (t, pos, eff) in enumerate(rows):
            bag.write(JOINT_STATES_TOPIC, JOINT_STATE, joint_state_message(t, NAMES, pos, eff),
                      (n + 1) * 1_000_000)


def message_by_message(path, settings):
    pipeline = AdhesionPipeline(settings)
    outputs = []
    for item in read_joint_states(path, JOINT_STATES_TOPIC):
        m = item.message
        out = pipeline.process(m.stamp, m.name, m.position, m.effort)
        if out is not None:
            outputs.append(out)
    return pipeline, outputs


def replay_counting_blocks(path, settings, monkeypatch):
    """The replay of ``path`` and, per block it offered the pipeline, whether it was taken."""
    taken = []
    original = AdhesionPipeline.process_block

    def counted(self, *args):
        out = original(self, *args)
        taken.append(out is not None)
        return out

    monkeypatch.setattr(AdhesionPipeline, "process_block", counted)
    result = replay(path, settings)
    monkeypatch.undo()
    return result, taken


def assert_same_outputs(reference, outputs) -> None:
    """The estimates of two runs agree message for message, bit for bit."""
    for a, b in zip(reference, outputs):
        assert a.stamp == b.stamp and a.joints == b.joints
        for name, value in vars(a.output.estimate).items():
            assert np.array_equal(value, getattr(b.output.estimate, name)), name
        assert np.array_equal(a.output.peak, b.output.peak)
        assert np.array_equal(a.output.valid, b.output.valid)


@pytest.mark.parametrize("wrap", [False, True])
def test_faulty_blocks_equal_the_message_path(tmp_path, params_file, monkeypatch, wrap):
    settings = settings_from({**load_params_file(params_file),
                              "unwrap_period": TWO_PI if wrap else 0.0})
    faulty_recording(tmp_path / "bag", wrap)
    result, taken = replay_counting_blocks(tmp_path / "bag", settings, monkeypatch)
    assert taken and all(taken), "every block of the one layout is taken"
    pipeline, reference = message_by_message(tmp_path / "bag", settings)
    counts = pipeline.counts
    assert {"duplicate_stamp", "out_of_order", "non_finite", "implausible_torque", "gap",
            "time_reset", "no_valid_joint"} <= set(counts), counts
    assert counts == result.pipeline.counts
    assert pipeline.gate.axle_counts == result.pipeline.gate.axle_counts
    assert len(reference) == len(result.outputs) == pipeline.published \
        == result.pipeline.published
    assert_same_outputs(reference, result.outputs)
    if wrap:          # unwrapped, the estimates are those of the continuous angles (within
        #               the sliding-mode relays' sensitivity to the last bits of an angle)
        faulty_recording(tmp_path / "continuous", wrap=False)
        _, continuous = message_by_message(tmp_path / "continuous",
                                           settings_from(load_params_file(params_file)))
        assert len(continuous) == len(reference)
        for a, b in zip(continuous, reference):
            valid = a.output.valid & b.output.valid      # converged on both
            np.testing.assert_allclose(a.output.estimate.mu[valid],
                                       b.output.estimate.mu[valid], rtol=5e-3, atol=5e-3)
    health = {j: (h.samples, h.resets, h.last_reset_stamp, h.last_reset_reason, h.residual,
                  h.converged, h.peak) for j, h in pipeline.health.items()}
    assert health == {j: (h.samples, h.resets, h.last_reset_stamp, h.last_reset_reason,
                          h.residual, h.converged, h.peak)
                      for j, h in result.pipeline.health.items()}


@pytest.mark.ros
def test_faulty_block_outputs_equal_message_outputs(tmp_path, params_file, monkeypatch):
    """The replay command's CSV and estimate bag from the block path equal those written
    message by message, for the wrapped, faulty recording."""
    from adhesion_sensor.io.bagio import open_reader
    from adhesion_sensor.tools.replay import run_replay

    params = tmp_path / "wrapped.yaml"
    params.write_text(params_file.read_text() + f"    unwrap_period: {TWO_PI!r}\n")
    faulty_recording(tmp_path / "bag", wrap=True)
    fast, slow = tmp_path / "fast", tmp_path / "slow"
    run_replay(tmp_path / "bag", params, fast, plot=False)
    with monkeypatch.context() as patch:
        patch.setattr(AdhesionPipeline, "process_block", lambda self, *a: None)
        run_replay(tmp_path / "bag", params, slow, plot=False)
    assert (fast / "estimates.csv").read_text() == (slow / "estimates.csv").read_text()

    def raw(bag):
        reader = open_reader(bag)
        try:
            return [(t, bytes(d)) for _, t, d in reader.messages()]
        finally:
            reader.close()

    assert raw(fast / "estimates") == raw(slow / "estimates")
