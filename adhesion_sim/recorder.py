"""``adhesion-record``: a small rosbag2 recorder (rosbag2 itself is not pip-installable).

Subscribes to the given topics with raw (serialised CDR) callbacks and writes the bytes
unchanged with rosbags' Writer, log time = the node's clock (sim time with use_sim_time).
Stops on SIGINT/SIGTERM, after ``--duration`` seconds, or ``--idle`` seconds after the last
message.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from adhesion_sensor.io.bagio import (
    ESTIMATE,
    ESTIMATE_TOPIC,
    JOINT_STATE,
    JOINT_STATES_TOPIC,
    NAVSATFIX,
    PLANT_STATE,
    POSITION_TOPIC,
    TRUTH_TOPIC,
    BagWriter,
)

TYPES = {JOINT_STATES_TOPIC: (JOINT_STATE, "sensor_msgs.msg", "JointState"),
         TRUTH_TOPIC: (PLANT_STATE, "adhesion_msgs.msg", "PlantState"),
         ESTIMATE_TOPIC: (ESTIMATE, "adhesion_msgs.msg", "AdhesionEstimate"),
         POSITION_TOPIC: (NAVSATFIX, "sensor_msgs.msg", "NavSatFix")}


def topic_type(topic: str) -> tuple[str, str, str]:
    """The message type of ``topic``: one of TYPES's topics, or a name ending in one of them
    (``/loco1/drive/joint_states`` is a JointState, ``/loco1/gnss/fix`` a NavSatFix)."""
    for known, kind in TYPES.items():
        if topic == known or topic.endswith(known):
            return kind
    raise ValueError(f"{topic}: unknown type (a topic name must end in one of "
                     f"{', '.join(sorted(TYPES))})")


class Recorder(Node):
    """Writes every received message of ``topics`` to ``bag``."""

    def __init__(self, bag: BagWriter, topics: list[str], reliable: bool, depth: int = 1000):
        super().__init__("adhesion_recorder")
        self.bag = bag
        self.counts = dict.fromkeys(topics, 0)
        self.last_message = None
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT)
        for topic in topics:
            msgtype, module, cls = topic_type(topic)
            bag.open(topic, msgtype)
            msg_class = getattr(__import__(module, fromlist=[cls]), cls)
            self.create_subscription(msg_class, topic, self._callback(topic), qos, raw=True)

    def _callback(self, topic: str):
        def write(data: bytes) -> None:
            self.bag.write_raw(topic, data, self.get_clock().now().nanoseconds)
            self.counts[topic] += 1
            self.last_message = time.monotonic()
        return write


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-record", description=__doc__.split("\n")[0])
    parser.add_argument("out", type=Path, help="bag directory to create")
    parser.add_argument("--topics", nargs="+", default=[JOINT_STATES_TOPIC, TRUTH_TOPIC],
                        help="absolute topic names ending in one of " + ", ".join(sorted(TYPES))
                        + " (e.g. /loco1/drive/joint_states)")
    parser.add_argument("--storage", default="sqlite3", choices=("sqlite3", "mcap"))
    parser.add_argument("--reliability", default="best_effort",
                        choices=("best_effort", "reliable"),
                        help="subscription reliability (reliable needs reliable publishers)")
    parser.add_argument("--duration", type=float, default=0.0, help="[s] stop after (0: never)")
    parser.add_argument("--idle", type=float, default=0.0,
                        help="[s] stop this long after the last message (0: never)")
    parser.add_argument("--depth", type=int, default=1000,
                        help="subscription queue depth [messages] (reliable: a reader that "
                             "falls this far behind loses the oldest)")
    args, ros_args = parser.parse_known_args(argv)
    if args.out.exists():
        print(f"adhesion-record: error: {args.out} exists", file=sys.stderr)
        return 2
    if args.depth < 1:
        print(f"adhesion-record: error: --depth must be >= 1, got {args.depth}", file=sys.stderr)
        return 2
    try:
        for topic in args.topics:
            topic_type(topic)
    except ValueError as exc:
        print(f"adhesion-record: error: {exc}", file=sys.stderr)
        return 2
    rclpy.init(args=ros_args)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    with BagWriter(args.out, args.storage) as bag:
        node = Recorder(bag, args.topics, args.reliability == "reliable", args.depth)
        print("adhesion-record: recording " + ", ".join(args.topics), flush=True)
        start = time.monotonic()
        try:
            while not stop and rclpy.ok():
                rclpy.spin_once(node, timeout_sec=0.05)
                now = time.monotonic()
                if args.duration and now - start > args.duration:
                    break
                if args.idle and node.last_message and now - node.last_message > args.idle:
                    break
            # drain what is already queued
            for _ in range(1000):
                before = sum(node.counts.values())
                rclpy.spin_once(node, timeout_sec=0.01)
                if sum(node.counts.values()) == before:
                    break
        finally:
            counts = dict(node.counts)
            node.destroy_node()
            rclpy.try_shutdown()
    print(f"adhesion-record: wrote {counts} to {args.out}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
