"""An AdhesionEstimate published by one process arrives intact in another over DDS."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import pytest

from adhesion_sensor.nodes.processes import ros_env

pytestmark = pytest.mark.ros

PUBLISHER = textwrap.dedent("""
    import time, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    from adhesion_msgs.msg import AdhesionEstimate
    rclpy.init()
    node = rclpy.create_node("estimate_publisher")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(AdhesionEstimate, "adhesion/estimate", qos)
    msg = AdhesionEstimate()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1234, 567890123
    msg.header.frame_id = "base_link"
    msg.joint_names = ["axle_1_motor_joint", "axle_2_motor_joint"]
    msg.mu = [0.11, 0.0975]
    msg.mu_dot = [0.0337, -1.25]
    msg.load_torque = [2704.5, 2397.0]
    msg.load_torque_dot = [553.0, -12000.0]
    msg.motor_speed = [41.6, 43.9]
    msg.peak = [False, True]
    msg.valid = [True, True]
    pub.publish(msg)
    end = time.monotonic() + 20
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
""")


def test_estimate_crosses_processes_intact(rclpy_context):
    import rclpy
    from adhesion_msgs.msg import AdhesionEstimate
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    proc = subprocess.Popen([sys.executable, "-c", PUBLISHER], env=ros_env())
    try:
        node = rclpy.create_node("estimate_listener", context=rclpy_context)
        got = []
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(AdhesionEstimate, "adhesion/estimate", got.append, qos)
        executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(node)
        deadline = time.monotonic() + 20
        while not got and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        node.destroy_node()
    finally:
        proc.kill()
        proc.wait()
    assert got, "no AdhesionEstimate received across processes"
    msg = got[0]
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1234, 567890123)
    assert msg.header.frame_id == "base_link"
    assert list(msg.joint_names) == ["axle_1_motor_joint", "axle_2_motor_joint"]
    assert list(msg.mu) == [0.11, 0.0975]
    assert list(msg.mu_dot) == [0.0337, -1.25]
    assert list(msg.load_torque) == [2704.5, 2397.0]
    assert list(msg.load_torque_dot) == [553.0, -12000.0]
    assert list(msg.motor_speed) == [41.6, 43.9]
    assert list(msg.peak) == [False, True]
    assert list(msg.valid) == [True, True]


def test_loopback_environment_is_set():
    import os
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 0 <= int(os.environ["ROS_DOMAIN_ID"]) <= 232
    env = ros_env({"ROS_DOMAIN_ID": "42"})
    assert env["ROS_DOMAIN_ID"] == "42", "a user's domain id must be kept"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


@pytest.mark.parametrize("name", ["AdhesionEstimate", "PlantState"])
def test_interfaces_match_rosbags_definitions(name):
    """The rosidl-generated Python type and the rosbags typestore agree on the fields."""
    import adhesion_msgs.msg as msgs

    from adhesion_sensor.io.bagio import typestore
    generated = getattr(msgs, name).get_fields_and_field_types()
    registered = typestore().types[f"adhesion_msgs/msg/{name}"].__dataclass_fields__
    assert set(generated) == set(registered) - {"__msgtype__"}
