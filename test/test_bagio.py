"""The fast JointState CDR decoder agrees with rosbags' generic deserialiser."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adhesion_sensor.bagio import JOINT_STATE, decode_joint_state, typestore


def serialize(sec, nanosec, frame, names, pos, vel, eff):
    t = typestore().types
    msg = t[JOINT_STATE](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nanosec), frame_id=frame),
        name=names, position=np.array(pos, float), velocity=np.array(vel, float),
        effort=np.array(eff, float))
    return bytes(typestore().serialize_cdr(msg, JOINT_STATE))


floats = st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=7)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(0, 999_999_999), st.text(max_size=9),
       st.lists(st.text(max_size=12), max_size=7), floats, floats, floats)
def test_fast_decoder_matches_rosbags(sec, nanosec, frame, names, pos, vel, eff):
    raw = serialize(sec, nanosec, frame, names, pos, vel, eff)
    got = decode_joint_state(raw)
    assert got.stamp == sec + nanosec * 1e-9
    assert got.name == names
    for a, b in ((got.position, pos), (got.velocity, vel), (got.effort, eff)):
        assert len(a) == len(b)
        assert all((math.isnan(x) and math.isnan(y)) or x == y for x, y in zip(a, b))


def test_truncated_buffer_is_an_error():
    raw = serialize(1, 2, "", ["a", "b"], [1.0, 2.0], [], [3.0, 4.0])
    for cut in (3, 10, len(raw) - 5):
        with pytest.raises(ValueError):
            decode_joint_state(raw[:cut])
