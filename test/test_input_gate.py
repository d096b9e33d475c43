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


def test_compiled_gate_gives_what_the_joint_by_joint_checks_give():
    """A random stream mixing clean messages with every fault: the compiled gate on one
    message of the observed layout (``_process_one``) returns and counts exactly what the
    checks one joint at a time return for the same stream (the reference gate takes every
    message joint by joint)."""
    rng = np.random.default_rng(7)
    names = ["a", "b", "c"]
    fast = InputGate([], GateConfig(), 1e-3)
    slow = InputGate([], GateConfig(), 1e-3)
    slow._process_one = slow._process_joints
    taken = []
    compiled = fast._process_one
    fast._process_one = lambda *args: taken.append(compiled(*args)) or taken[-1]
    stamp = 10.0
    for k in range(3000):
        stamp += float(rng.choice([1e-3, 1e-3, 1e-3, 0.2, -1e-3, 0.0, -2.0]))
        order = list(rng.permutation(names)) if rng.random() < 0.05 else names
        order = order[:2] if rng.random() < 0.03 else order + (["x"] if rng.random() < 0.02
                                                                  else [])
        position = 0.04 * k + rng.normal(size=len(order))
        effort = rng.normal(2000.0, 100.0, len(order))
        if rng.random() < 0.03:
            position[rng.integers(len(order))] = np.nan
        if rng.random() < 0.03:
            effort[rng.integers(len(order))] = np.inf if rng.random() < 0.5 else 2e6
        a = fast.process(stamp, order, position, effort)
        b = slow.process(stamp, order, position, effort)
        assert (a is None) == (b is None)
        if a is not None:
            for field in ("stamp", "theta", "torque", "dt", "active", "reset"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
            assert a.time_reset == b.time_reset
    assert fast.counts == slow.counts and fast.axle_counts == slow.axle_counts
    assert fast.counts["gap"] and fast.counts["non_finite"] and fast.counts["unknown_joint"]
    assert sum(r is not None for r in taken) > 500       # the fast path carried a good share
