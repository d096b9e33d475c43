"""The shipped SROS2 policy grants each enclave exactly the endpoints its running node has.

Real nodes over DDS (no security: the PyPI wheels have none), each in its fullest
configuration; their endpoints are read from the ROS graph and turned into DDS topics the way
the policy is (``policy.topic_grants``/``service_grants``), then compared with the policy's
grants. A topic a node uses that its enclave lacks would stop it under Enforce; a grant beyond
what it uses is a privilege nobody needs.
"""

from __future__ import annotations

import time

import pytest
from nodes_util import executable, ros_env, start, stop

from adhesion_sensor.io.bagio import (
    ESTIMATE_TOPIC,
    JOINT_STATES_TOPIC,
    POSITION_TOPIC,
    TRUTH_TOPIC,
)
from adhesion_sensor.security import enclaves
from adhesion_sensor.security.policy import Grants, load_policy, service_grants, topic_grants

pytestmark = pytest.mark.ros

SCENARIO = ("duration: 30.0\nn_axles: 2\ntorque: {type: ramp, rate: 4000}\n"
            "route: {start: [52.0, 5.0], heading: 30, rate: 10}\n")


def _graph_grants(node, name: str) -> Grants:
    """DDS grants of the endpoints node ``name`` (root namespace) has in the ROS graph."""
    def names(query):
        return {topic for topic, _ in query(name, "/")}
    return (topic_grants(names(node.get_publisher_names_and_types_by_node),
                         names(node.get_subscriber_names_and_types_by_node))
            | service_grants(names(node.get_service_names_and_types_by_node),
                             names(node.get_client_names_and_types_by_node)))


def _settled(node, executor, names: list[str], timeout: float = 40.0) -> dict[str, Grants]:
    """Grants of each node of ``names`` once its endpoints stopped changing for 1.5 s."""
    seen: dict[str, tuple[Grants, float]] = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
        now = time.monotonic()
        for name in names:
            if name not in node.get_node_names():
                continue
            grants = _graph_grants(node, name)
            if name not in seen or seen[name][0] != grants:
                seen[name] = (grants, now)
        if len(seen) == len(names) and all(now - t > 1.5 for _, t in seen.values()):
            return {name: grants for name, (grants, _) in seen.items()}
    raise AssertionError(f"nodes not settled in the graph: {sorted(set(names) - set(seen))}")


def _differences(granted: Grants, used: Grants) -> str:
    return (f"used, not granted: {sorted((used.publish - granted.publish) | (used.subscribe - granted.subscribe))}; "  # noqa: E501
            f"granted, not used: {sorted((granted.publish - used.publish) | (granted.subscribe - used.subscribe))}")  # noqa: E501


def _activate(node, executor, name: str) -> None:
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from nodes_util import call
    for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        response, _ = call(node, executor, ChangeState, f"/{name}/change_state",
                           ChangeState.Request(transition=Transition(id=transition)),
                           timeout=15.0)
        assert response.success, f"transition {transition} of {name} refused"


def test_policy_grants_exactly_what_the_running_nodes_use(rclpy_context, tmp_path,
                                                         params_file):
    import rclpy
    policy = load_policy()
    scenario = tmp_path / "route.yaml"
    scenario.write_text(SCENARIO)
    sim = ["-p", "use_sim_time:=true"]
    runs = {
        enclaves.PLANT: ("adhesion_plant", [executable("plant_node"), "--ros-args", "-p",
                         f"scenario:={scenario}", "-p", "publish_clock:=true", "-p",
                         "torque_source:=command", "-p", "wait_for_subscribers:=50"]),
        enclaves.OBSERVER: ("adhesion_observer", [executable("adhesion_observer"),
                            "--ros-args", "--params-file", str(params_file), *sim]),
        enclaves.CONTROLLER: ("traction_controller", [executable("traction_controller"),
                              "--ros-args", *sim]),
        enclaves.RECORDER: ("adhesion_recorder", [executable("adhesion-record"),
                            str(tmp_path / "bag"), "--topics", JOINT_STATES_TOPIC, TRUTH_TOPIC,
                            ESTIMATE_TOPIC, POSITION_TOPIC, "--ros-args", *sim]),
    }
    node = rclpy.create_node("policy_probe", context=rclpy_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    procs = [start(args, tmp_path / f"{name}.log", ros_env()) for name, args in runs.values()]
    try:
        used = _settled(node, executor, [name for name, _ in runs.values()])
    finally:
        for proc in procs:
            stop(proc)
    # the managed observer (same enclave and node name), configured and active
    managed = start([executable("adhesion_observer_managed"), "--ros-args", "--params-file",
                     str(params_file), *sim], tmp_path / "managed.log", ros_env())
    try:
        _settled(node, executor, ["adhesion_observer"])
        _activate(node, executor, "adhesion_observer")
        lifecycle = _settled(node, executor, ["adhesion_observer"])["adhesion_observer"]
    finally:
        stop(managed)
        node.destroy_node()
    failures = []
    for enclave, (name, _) in runs.items():
        node_used = used[name] | (lifecycle if enclave == enclaves.OBSERVER else
                                  Grants(frozenset(), frozenset()))
        if policy[enclave] != node_used:
            failures.append(f"{enclave} ({name}): {_differences(policy[enclave], node_used)}")
    assert not failures, "\n".join(failures)
    # the managed observer's own endpoints are a strict superset of the plain one's
    assert used["adhesion_observer"].publish < lifecycle.publish


def test_secured_node_on_a_build_without_dds_security_says_so(tmp_path, params_file):
    """The PyPI wheels have no DDS-Security: a node started secured (a complete keystore,
    Enforce) exits 2 with one line naming that, not a traceback."""
    import subprocess

    from adhesion_sensor.security.keystore import create_keystore
    keystore = tmp_path / "keys"
    create_keystore(keystore, load_policy(), [enclaves.OBSERVER], 0)
    env = ros_env()
    env.update(enclaves.secure_environment(keystore, [enclaves.OBSERVER]))
    run = subprocess.run([executable("adhesion_observer"), "--ros-args", "--params-file",
                          str(params_file), "--enclave", enclaves.OBSERVER],
                         env=env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    assert "this ROS 2 build has no DDS-Security" in run.stderr
    assert "Traceback" not in run.stderr
