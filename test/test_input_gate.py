"""Input validation: every joint sample is either passed on or counted with a reason."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adhesion_sensor.core.input_gate import REASONS, GateConfig, InputGate

J = ["a", "b"]


def gate(**kw):
    return InputGate(J, GateConfig(**kw), 1e-3)


def test_clean_messages_pass_with_measured_dt():
    g = gate()
    first = g.process(1.0, J, [0.0, 0.0], [10.0, 20.0])
    second = g.process(1.002, J, [0.1, 0.2], [10.0, 20.0])
    assert first.active.all() and second.active.all()
    assert second.dt == pytest.approx([0.002, 0.002])
    assert not g.counts


def test_mismatched_arrays_reject_the_message():
    g = gate()
    assert g.process(1.0, J, [0.0], [1.0, 2.0]) is None
    assert g.counts["mismatched_arrays"] == 1


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_skips_only_that_joint(bad):
    g = gate()
    g.process(1.0, J, [0.0, 0.0], [1.0, 1.0])
    r = g.process(1.001, J, [bad, 0.1], [1.0, 1.0])
    assert list(r.active) == [False, True]
    r = g.process(1.002, J, [0.2, 0.2], [bad, 1.0])
    assert list(r.active) == [False, True]
    assert g.counts["non_finite"] == 2 and g.axle_counts["a"]["non_finite"] == 2


def test_unknown_and_missing_joints_are_counted():
    g = gate()
    r = g.process(1.0, ["a", "z"], [0.0, 0.0], [1.0, 1.0])
    assert list(r.active) == [True, False]
    assert g.counts["unknown_joint"] == 1 and g.counts["missing_joint"] == 1
    assert g.unknown_names == {"z"}


def test_duplicate_and_out_of_order_stamps_are_dropped():
    g = gate()
    g.process(1.0, J, [0.0, 0.0], [1.0, 1.0])
    assert g.process(1.0, J, [0.0, 0.0], [1.0, 1.0]) is None
    assert g.process(0.9995, J, [0.0, 0.0], [1.0, 1.0]) is None
    assert g.counts["duplicate_stamp"] == 1 and g.counts["out_of_order"] == 1


def test_time_going_back_far_resets_every_axle():
    g = gate(time_reset_threshold=0.5)
    g.process(10.0, J, [0.0, 0.0], [1.0, 1.0])
    r = g.process(2.0, J, [0.0, 0.0], [1.0, 1.0])
    assert r.reset.all() and r.active.all() and g.counts["time_reset"] == 1


def test_gap_reinitialises_the_axle():
    g = gate(gap_threshold=0.1)
    g.process(1.0, J, [0.0, 0.0], [1.0, 1.0])
    r = g.process(1.5, J, [0.0, 0.0], [1.0, 1.0])
    assert r.reset.all() and g.counts["gap"] == 2


def test_implausible_torque_is_rejected():
    g = gate(max_abs_torque=1e5)
    r = g.process(1.0, J, [0.0, 0.0], [2e5, 1.0])
    assert list(r.active) == [False, True] and g.counts["implausible_torque"] == 1


def test_unwrap_of_pi_wrapped_encoder():
    g = gate(unwrap_period=2 * np.pi)
    true = np.arange(0, 20.0, 0.05)
    wrapped = (true + np.pi) % (2 * np.pi) - np.pi
    out = [g.process(1.0 + 1e-3 * k, ["a"], [w], [1.0]).theta[0] for k, w in enumerate(wrapped)]
    assert np.allclose(out, true - true[0] + wrapped[0])


def test_auto_joint_list_locks_on_first_message():
    g = InputGate([], GateConfig(), 1e-3)
    g.process(1.0, ["x", "y"], [0.0, 0.0], [1.0, 1.0])
    assert g.joints == ["x", "y"]


def test_every_reason_is_documented():
    assert set(REASONS) >= {"mismatched_arrays", "non_finite", "gap", "time_reset",
                            "out_of_order", "duplicate_stamp", "unknown_joint",
                            "missing_joint", "implausible_torque"}
