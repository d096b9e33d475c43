"""The fast JointState CDR decoder agrees with rosbags' generic deserialiser."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adhesion_sensor.io.bagio import JOINT_STATE, decode_joint_state, typestore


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


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2 ** 31 - 1), st.integers(0, 999_999_999),
                          st.lists(st.floats(allow_nan=True), min_size=2, max_size=2),
                          st.lists(st.floats(allow_nan=True), min_size=2, max_size=2)),
                min_size=1, max_size=20),
       st.booleans())
def test_block_decoder_matches_one_by_one(rows, vary_names):
    """Same layout: the bulk decode equals the single decode; any other byte differs: None."""
    from adhesion_sensor.io.bagio import decode_joint_state_block
    raws = [serialize(sec, ns, "base", ["a", "b" if not (vary_names and k % 2) else "c"],
                      pos, [], eff) for k, (sec, ns, pos, eff) in enumerate(rows)]
    block = decode_joint_state_block(raws)
    if vary_names and len(rows) > 1:
        assert block is None
        return
    for k, sample in enumerate(block.samples()):
        one = decode_joint_state(raws[k])
        assert sample.stamp == one.stamp and sample.name == one.name
        for a, b in ((sample.position, one.position), (sample.effort, one.effort)):
            np.testing.assert_array_equal(a, b)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.text(max_size=12), min_size=0, max_size=7), st.text(max_size=9),
       st.integers(1, 5), st.integers(0, (2 ** 31 - 10) * 10 ** 9), st.data())
def test_bulk_estimate_encoder_matches_rosbags(joints, frame, m, first_ns, data):
    """``encode_estimates`` gives, row by row, the bytes of rosbags' serialiser, and so does
    the node's one-message ``encode_estimate``."""
    from adhesion_sensor.io.bagio import (
        ESTIMATE,
        ESTIMATE_BOOLS,
        ESTIMATE_FLOATS,
        encode_estimate,
        encode_estimates,
    )
    n = len(joints)
    stamps = np.array([first_ns + k * 1_000_003 for k in range(m)], np.int64)
    values = {f: np.array(data.draw(st.lists(st.floats(allow_nan=True, allow_infinity=True),
                                             min_size=m * n, max_size=m * n)),
                          float).reshape(m, n) for f in ESTIMATE_FLOATS}
    values.update({f: np.array(data.draw(st.lists(st.booleans(), min_size=m * n,
                                                  max_size=m * n)), bool).reshape(m, n)
                   for f in ESTIMATE_BOOLS})
    table, size = encode_estimates(stamps, joints, values, frame)
    t = typestore().types
    for k in range(m):
        msg = t[ESTIMATE](
            header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
                sec=int(stamps[k] // 10 ** 9), nanosec=int(stamps[k] % 10 ** 9)),
                frame_id=frame),
            joint_names=joints, **{f: values[f][k] for f in ESTIMATE_FLOATS},
            **{f: values[f][k] for f in ESTIMATE_BOOLS})
        assert table[k].tobytes() == bytes(typestore().serialize_cdr(msg, ESTIMATE))
        assert size == table.shape[1]
        one = encode_estimate(int(stamps[k] // 10 ** 9), int(stamps[k] % 10 ** 9), joints,
                              {f: values[f][k] for f in values}, frame)
        assert one == table[k].tobytes()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.text(max_size=10), min_size=0, max_size=6), st.text(max_size=8),
       st.lists(st.text(max_size=9), min_size=0, max_size=6), st.integers(1, 4),
       st.integers(0, (2 ** 31 - 10) * 10 ** 9), st.data())
def test_bulk_joint_state_plant_state_and_clock_encoders_match_rosbags(joints, frame, rail, m,
                                                                       first_ns, data):
    """The plant's serialised messages (JointState with empty velocity, PlantState, Clock)
    are, row by row, the bytes of rosbags' serialiser."""
    from adhesion_sensor.io.bagio import (
        JOINT_STATE,
        PLANT_STATE,
        PLANT_STATE_ARRAYS,
        encode_clock,
        encode_joint_states,
        encode_plant_states,
    )
    n = len(joints)
    floats = st.floats(allow_nan=True, allow_infinity=True)
    draw = lambda: np.array(data.draw(st.lists(floats, min_size=m * n, max_size=m * n)),  # noqa: E731
                            float).reshape(m, n)
    stamps = np.array([first_ns + k * 999_999 for k in range(m)], np.int64)
    position, effort = draw(), draw()
    arrays = {f: draw() for f in PLANT_STATE_ARRAYS}
    speed = np.array(data.draw(st.lists(floats, min_size=m, max_size=m)), float)
    joint_table = encode_joint_states(stamps, joints, position, effort, frame)
    plant_table = encode_plant_states(stamps, joints, arrays, tuple(rail), speed)
    store = typestore()
    t = store.types
    for k in range(m):
        stamp = t["builtin_interfaces/msg/Time"](sec=int(stamps[k] // 10 ** 9),
                                                 nanosec=int(stamps[k] % 10 ** 9))
        joint_state = t[JOINT_STATE](header=t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame),
                                     name=joints, position=position[k], velocity=np.zeros(0),
                                     effort=effort[k])
        assert joint_table[k].tobytes() == bytes(store.serialize_cdr(joint_state, JOINT_STATE))
        plant = t[PLANT_STATE](header=t["std_msgs/msg/Header"](stamp=stamp, frame_id=""),
                               joint_names=joints, rail_condition=rail,
                               train_speed=float(speed[k]),
                               **{f: arrays[f][k] for f in PLANT_STATE_ARRAYS})
        assert plant_table[k].tobytes() == bytes(store.serialize_cdr(plant, PLANT_STATE))
        clock = t["rosgraph_msgs/msg/Clock"](clock=stamp)
        assert encode_clock(int(stamps[k])) == bytes(
            store.serialize_cdr(clock, "rosgraph_msgs/msg/Clock"))


def test_plain_sqlite3_bags_are_read_straight_from_the_file_as_rosbags_reads_them(
        tmp_path, monkeypatch):
    """A plain sqlite3 bag (one uncompressed file) is read with sqlite3 directly: the same
    topics, counts, messages, log times and decoded truth as through rosbags' reader; a
    truncated file is a BagError naming the bag."""
    import adhesion_sensor.io.bagio as bagio
    from adhesion_sensor.io.bagio import reading
    from adhesion_sim.offline import write_scenario_bag
    from adhesion_sim.scenario import load_scenario

    bag = tmp_path / "bag"
    write_scenario_bag(load_scenario("six_axles", duration=0.5), bag, "sqlite3")
    topics = [bagio.JOINT_STATES_TOPIC, bagio.TRUTH_TOPIC]

    def everything():
        out = []
        for item in bagio.read_joint_state_blocks(bag, topics[0], topics[1:], block=64):
            m = item.message
            out.append((item.topic, item.log_time_ns, type(m).__name__,
                        m.stamp.tobytes() + m.position.tobytes() + m.effort.tobytes()
                        if hasattr(m, "position") else (list(m.mu), list(m.rail_condition))))
        return bagio.bag_topics(bag), out

    assert reading._plain_sqlite(bag) is not None
    direct = everything()
    monkeypatch.setattr(reading, "_plain_sqlite", lambda path: None)
    assert everything() == direct
    assert direct[0] == {topics[0]: 500, topics[1]: 500}
    monkeypatch.undo()
    db = next(bag.glob("*.db3"))
    db.write_bytes(db.read_bytes()[:len(db.read_bytes()) // 2])
    with pytest.raises(bagio.BagError, match="bag"):
        list(bagio.read_joint_state_blocks(bag, topics[0]))
