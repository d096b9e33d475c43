"""The nodes as a ROS 2 user meets them, over DDS (issue #28): a QoS override reaches only its
own endpoint, the managed observer fails configure (not its start) on a bad value, diagnostics
tell observers apart and report latency only on a shared clock, the plant's wall-clock stamps
are current, and runtime parameter changes are bounded, logged and can be locked."""

from __future__ import annotations

import shutil
import subprocess
import time

import pytest
from nodes_util import (
    RELIABLE_OBSERVER,
    Probe,
    call,
    executable,
    ros_env,
    start,
    start_observer,
    stop,
    wait_for_text,
)

from adhesion_sensor.core.diagnostics import NOT_COMPARABLE, SIMULATED, SYSTEM_CLOCK

pytestmark = pytest.mark.ros

ROUTE_SCENARIO = ("duration: 60.0\nn_axles: 2\ntorque: {type: ramp, rate: 4000}\n"
                  "route: {start: [52.0, 5.0], heading: 30, rate: 10, noise: 2.0}\n")
BEST_EFFORT, RELIABLE = "best_effort", "reliable"


def _probe_node(context, name="qos_probe"):
    import rclpy
    node = rclpy.create_node(name, context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    return node, executor


def _reliability(node, executor, topic: str, kind: str, timeout: float = 30.0) -> str:
    """The reliability another participant's ``kind`` endpoint on ``topic`` offers or
    requests, as discovery reports it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        infos = (node.get_publishers_info_by_topic(topic) if kind == "publisher"
                 else node.get_subscriptions_info_by_topic(topic))
        infos = [i for i in infos if i.node_name != node.get_name()]
        if infos:
            return infos[0].qos_profile.reliability.name.lower()
        executor.spin_once(timeout_sec=0.1)
    raise AssertionError(f"no {kind} on {topic}")


def _node_cases(params_file, tmp_path):
    route = tmp_path / "route.yaml"
    route.write_text(ROUTE_SCENARIO)
    return {
        "observer": (["adhesion_observer", "--ros-args", "--params-file", str(params_file)],
                     [("/joint_states", "subscription", BEST_EFFORT),
                      ("/adhesion/estimate", "publisher", BEST_EFFORT)]),
        "plant": (["plant_node", "--ros-args", "-p", f"scenario:={route}",
                   "-p", "start_delay:=60.0"],
                  [("/joint_states", "publisher", BEST_EFFORT),
                   ("/gnss/fix", "publisher", BEST_EFFORT)]),
        "controller": (["traction_controller", "--ros-args", "-p", "demand:=1000.0"],
                       [("/adhesion/estimate", "subscription", BEST_EFFORT),
                        ("/plant/torque_command", "publisher", RELIABLE)]),
    }


@pytest.mark.parametrize("name,index", [("observer", 0), ("observer", 1), ("plant", 0),
                                        ("plant", 1), ("controller", 0), ("controller", 1)])
def test_a_qos_override_changes_its_own_endpoint_only(rclpy_context, tmp_path, params_file,
                                                      name, index):
    """``-p qos_overrides.<topic>.<kind>.reliability:=...`` on one endpoint: that endpoint
    offers or requests it, every other endpoint of the node keeps its default (rclpy applies
    an override to the profile object in place; a shared object carried it over)."""
    command, endpoints = _node_cases(params_file, tmp_path)[name]
    topic, kind, default = endpoints[index]
    wanted = RELIABLE if default == BEST_EFFORT else BEST_EFFORT
    log = tmp_path / f"{name}.log"
    proc = start([executable(command[0]), *command[1:], "-p",
                  f"qos_overrides.{topic}.{kind}.reliability:={wanted}"], log, ros_env())
    node, executor = _probe_node(rclpy_context)
    try:
        for other_topic, other_kind, other_default in endpoints:
            got = _reliability(node, executor, other_topic, other_kind)
            expected = wanted if (other_topic, other_kind) == (topic, kind) else other_default
            assert got == expected, (other_topic, other_kind, log.read_text()[-2000:])
    finally:
        assert stop(proc) == 0
        node.destroy_node()


def test_readme_qos_example_keeps_estimates_flowing(rclpy_context, tmp_path, params_file):
    """The README's example, a reliable estimate publisher, beside a best-effort joint_states
    publisher as the plant's: estimates flow and the input subscription stays best effort."""
    from adhesion_msgs.msg import AdhesionEstimate
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    log = tmp_path / "obs.log"
    proc = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                  str(params_file), "-p",
                  "qos_overrides./adhesion/estimate.publisher.reliability:=reliable"],
                 log, ros_env())
    node, executor = _probe_node(rclpy_context, "readme_probe")
    estimates = []
    pub = node.create_publisher(JointState, "joint_states", qos_profile_sensor_data)
    node.create_subscription(AdhesionEstimate, "adhesion/estimate", estimates.append,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    try:
        wait_for_text(log, "observing", proc)
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() == 0 or node.count_publishers(
                "adhesion/estimate") == 0:
            assert time.monotonic() < deadline, "observer did not match"
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        for k in range(300):
            msg = JointState(name=["axle_1_motor_joint"], position=[1e-2 * k], effort=[1000.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k * 1_000_000
            pub.publish(msg)
            executor.spin_once(timeout_sec=0.001)
        end = time.monotonic() + 5
        while len(estimates) < 250 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert len(estimates) >= 250, f"{len(estimates)} estimates of 300 samples"
        got, _ = call(node, executor, GetParameters, "/adhesion_observer/get_parameters",
                      GetParameters.Request(names=[
                          "qos_overrides./joint_states.subscription.reliability"]))
        assert got.values[0].string_value == BEST_EFFORT
    finally:
        assert stop(proc) == 0
        node.destroy_node()


def _set(node, executor, target, **values):
    from rcl_interfaces.msg import Parameter, ParameterValue
    from rcl_interfaces.srv import SetParameters
    params = [Parameter(name=k.replace("__", "."), value=(
        ParameterValue(type=2, integer_value=v) if isinstance(v, int)
        else ParameterValue(type=3, double_value=v))) for k, v in values.items()]
    result, _ = call(node, executor, SetParameters, f"{target}/set_parameters",
                     SetParameters.Request(parameters=params))
    return result.results[0]


def test_a_float_beyond_its_range_fails_configure_not_the_start(rclpy_context, tmp_path,
                                                                params_file):
    """``adhesion_observer_managed ... -p motor_inertia:=-1.0`` starts; configure fails with
    the real range, said once; ``param get`` reads the refused value; a valid value set then
    lets configure succeed. The plain node exits 2 with the same range."""
    from rcl_interfaces.srv import GetParameters
    from test_ros_behaviour import _lifecycle

    log = tmp_path / "managed.log"
    proc = start([executable("adhesion_observer_managed"), "--ros-args", "--params-file",
                  str(params_file), "-p", "motor_inertia:=-1.0"], log, ros_env())
    node, executor = _probe_node(rclpy_context)
    try:
        assert _lifecycle(node, executor, "configure") == (False, "unconfigured")
        assert proc.poll() is None
        said = "configure failed: motor_inertia=-1.0 is below its range [1e-06, 1000000.0]\n"
        assert said in log.read_text(), log.read_text()
        got, _ = call(node, executor, GetParameters, "/adhesion_observer/get_parameters",
                      GetParameters.Request(names=["motor_inertia"]))
        assert got.values[0].double_value == -1.0, got.values[0]
        assert _set(node, executor, "/adhesion_observer", motor_inertia=40.0).successful
        assert _lifecycle(node, executor, "configure") == (True, "inactive")
    finally:
        assert stop(proc) == 0
        node.destroy_node()
    plain = subprocess.run([executable("adhesion_observer"), "--ros-args", "--params-file",
                            str(params_file), "-p", "motor_inertia:=-1.0"],
                           capture_output=True, text=True, env=ros_env(), timeout=60)
    assert plain.returncode == 2 and "below its range [1e-06" in plain.stderr, plain.stderr


def _diagnostics_until(node, executor, arrays, wanted, timeout=20.0):
    """Spin until the statuses seen on /diagnostics satisfy ``wanted(statuses)``, where
    statuses is {name: (hardware_id, {key: value})} over all arrays so far."""
    deadline = time.monotonic() + timeout
    statuses = {}
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
        for array in arrays:
            for st in array.status:
                statuses[st.name] = (st.hardware_id, {kv.key: kv.value for kv in st.values})
        arrays.clear()
        if wanted(statuses):
            return statuses
    raise AssertionError(f"diagnostics never as wanted: {sorted(statuses)}")


def test_diagnostics_tell_observers_apart(rclpy_context, tmp_path, params_file):
    """Two observers, one in /loco1 and one renamed obs_b, from the shipped params file (keyed
    '/**', so it applies under any name): their statuses carry their fully qualified names."""
    from diagnostic_msgs.msg import DiagnosticArray

    runs = [(["-r", "__ns:=/loco1"], "/loco1/adhesion_observer"),
            (["-r", "__node:=obs_b"], "/obs_b")]
    procs = [start([executable("adhesion_observer"), "--ros-args", "--params-file",
                    str(params_file), *remap], tmp_path / f"obs{i}.log", ros_env())
             for i, (remap, _) in enumerate(runs)]
    node, executor = _probe_node(rclpy_context)
    arrays = []
    node.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    try:
        names = [f"{fqn}: input" for _, fqn in runs]
        statuses = _diagnostics_until(node, executor, arrays,
                                      lambda s: all(n in s for n in names))
        assert [statuses[n][0] for n in names] == [fqn for _, fqn in runs]
    finally:
        for proc in procs:
            assert stop(proc) == 0
        node.destroy_node()


def test_plant_wall_clock_stamps_are_current(rclpy_context, tmp_path):
    """``publish_clock:=false``: a sample's stamp is the wall time it leaves at, also after a
    ``start_delay`` of 1.5 s (the offset used to be taken at construction)."""
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    node, executor = _probe_node(rclpy_context)
    ages = []
    node.create_subscription(
        JointState, "joint_states",
        lambda m: ages.append(time.time() - m.header.stamp.sec - m.header.stamp.nanosec * 1e-9),
        qos_profile_sensor_data)
    proc = start([executable("plant_node"), "--ros-args", "-p", "publish_clock:=false",
                  "-p", "start_delay:=1.5", "-p", "wait_for_subscribers:=1"],
                 tmp_path / "plant.log", ros_env())
    try:
        deadline = time.monotonic() + 40
        while len(ages) < 200 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(ages) >= 200
        ages.sort()
        assert abs(ages[len(ages) // 2]) < 0.1, f"median age {ages[len(ages) // 2]:.3f} s"
    finally:
        stop(proc)
        node.destroy_node()


def test_latency_is_reported_only_on_a_shared_clock(rclpy_context, tmp_path, params_file):
    """Wall-time observer: scenario stamps (from 1 s) give no latency and say why, wall stamps
    give one; an observer on /clock reports none ("simulated time")."""
    from rosgraph_msgs.msg import Clock

    probe = Probe(rclpy_context)
    clock = probe.node.create_publisher(Clock, "/clock", 10)
    wall = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                  str(params_file), *RELIABLE_OBSERVER], tmp_path / "wall.log", ros_env())
    sim = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                 str(params_file), *RELIABLE_OBSERVER, "-r", "__node:=sim_observer", "-p",
                 "use_sim_time:=true"], tmp_path / "sim.log", ros_env())
    arrays = []
    from diagnostic_msgs.msg import DiagnosticArray
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)

    def counted(*names):
        """Both observers' input statuses account for every message sent."""
        return lambda s: all(f"{n}: input" in s and s[f"{n}: input"][1].get(
            "messages_received") == str(probe.sent) for n in names)

    try:
        wait_for_text(tmp_path / "wall.log", "observing", wall)
        wait_for_text(tmp_path / "sim.log", "observing", sim)
        deadline = time.monotonic() + 30
        while probe.pub.get_subscription_count() < 2:
            assert time.monotonic() < deadline, "the observers did not match"
            probe.spin(0.05)
        time.sleep(0.5)
        for k in range(200):
            stamp = 1.0 + 1e-3 * k
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = 1, k * 1_000_000
            clock.publish(msg)
            probe.send(stamp, ["axle_1_motor_joint"], [1e-2 * k], [1000.0])
        statuses = _diagnostics_until(probe.node, probe.executor, arrays,
                                      counted("/sim_observer", "/adhesion_observer"))
        assert statuses["/sim_observer: input"][1]["latency_basis"] == SIMULATED
        assert statuses["/sim_observer: input"][1]["latency_p99_ms"] == "n/a"
        values = statuses["/adhesion_observer: input"][1]
        assert values["latency_basis"] == NOT_COMPARABLE and values["latency_p99_ms"] == "n/a"
        start_wall = time.time()
        for k in range(200):
            probe.send(start_wall + 1e-3 * k, ["axle_1_motor_joint"], [2.0 + 1e-2 * k],
                       [1000.0])
            time.sleep(1e-3)
        statuses = _diagnostics_until(probe.node, probe.executor, arrays,
                                      counted("/adhesion_observer"))
        values = statuses["/adhesion_observer: input"][1]
        assert values["latency_basis"] == SYSTEM_CLOCK
        assert 0.0 <= float(values["latency_p99_ms"]) < 1000.0
    finally:
        assert stop(wall) == 0 and stop(sim) == 0
        probe.close()


def test_runtime_parameter_changes_are_bounded_logged_and_lockable(rclpy_context, tmp_path,
                                                                   params_file):
    """A flag time beyond its range is refused; an accepted change is logged old -> new and
    shown on /diagnostics; an integer for a float stays a float; effective.* are read-only
    in their descriptors and name the parameter to set; lock_parameters refuses all."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import DescribeParameters, GetParameters

    log = tmp_path / "obs.log"
    proc = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                  str(params_file)], log, ros_env())
    locked_log = tmp_path / "locked.log"
    locked = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                    str(params_file), "-r", "__node:=locked", "-p", "lock_parameters:=true"],
                   locked_log, ros_env())
    node, executor = _probe_node(rclpy_context)
    arrays = []
    node.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    target = "/adhesion_observer"
    try:
        wait_for_text(log, "observing", proc)
        refused = _set(node, executor, target, peak__dwell=5.0)
        assert not refused.successful and "peak.dwell" in refused.reason
        assert _set(node, executor, target, peak__dwell=0.02).successful
        wait_for_text(log, "peak.dwell 0.01 -> 0.02", proc)
        _diagnostics_until(node, executor, arrays, lambda s: "peak.dwell 0.01 -> 0.02" in s.get(
            f"{target}: input", ("", {}))[1].get("last_parameter_change", ""))
        assert _set(node, executor, target, observer_bandwidth=30).successful
        got, _ = call(node, executor, GetParameters, f"{target}/get_parameters",
                      GetParameters.Request(names=["observer_bandwidth"]))
        assert (got.values[0].type, got.values[0].double_value) == (3, 30.0)
        described, _ = call(node, executor, DescribeParameters,
                            f"{target}/describe_parameters",
                            DescribeParameters.Request(names=["effective.sample_period",
                                                              "motor_inertia"]))
        sample_period, inertia = described.descriptors
        assert sample_period.read_only and "set expected_rate" in sample_period.description
        assert inertia.floating_point_range[0].from_value == pytest.approx(1e-6)
        wait_for_text(locked_log, "observing", locked)
        result = _set(node, executor, "/locked", peak__dwell=0.02)
        assert not result.successful and "lock_parameters" in result.reason
    finally:
        assert stop(proc) == 0 and stop(locked) == 0
        node.destroy_node()


@pytest.mark.skipif(shutil.which("ros2") is None,
                    reason="ros2launch is not on PyPI: run where a ros2 CLI is installed")
@pytest.mark.parametrize("argument", ["params_file:=/nonexistent.yaml", "scenario:=nope"])
def test_launch_fails_when_a_node_fails(tmp_path, argument):
    """A node exiting non-zero ends ``ros2 launch`` with a non-zero code and a reason."""
    run = subprocess.run(["ros2", "launch", "adhesion_sensor", "adhesion_demo.launch.py",
                          argument], capture_output=True, text=True, env=ros_env(),
                         timeout=120)
    assert run.returncode != 0
    assert "exited with code 2" in run.stdout + run.stderr



def test_the_observer_checks_its_wheel_radius_against_gnss(rclpy_context, tmp_path):
    """A coast at 40 m/s over DDS, with GNSS fixes (5 Hz, 2 m noise, stated covariance) on
    gnss/fix and the observer given r 4 % small (a worn wheel's datasheet value): its axle
    status turns WARN naming the r the fixes suggest, within 1 % of the true 0.6 m, and every
    fix that arrived is used."""
    import numpy as np
    import yaml
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import NavSatFix, NavSatStatus

    from adhesion_sensor.core.geodesy import to_geodetic

    params = tmp_path / "worn.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "motor_inertia": 25.0, "gear_ratio": 3.5, "wheel_radius": 0.576, "axle_load": 22000.0,
        "expected_rate": 100.0}}}))
    probe = Probe(rclpy_context)
    gnss = probe.node.create_publisher(NavSatFix, "gnss/fix", QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE))
    arrays = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    proc, log = start_observer(tmp_path, params)
    rng = np.random.default_rng(5)
    speed, omega = 40.0, 40.0 * 3.5 / 0.6          # [m/s], [rad/s] of a 0.6 m wheel
    try:
        wait_for_text(log, "observing", proc)
        probe.wait_matched()
        while gnss.get_subscription_count() == 0:
            probe.spin(0.05)
        began = time.monotonic()
        for k in range(1300):                      # 13 s of stamps at 1.5 times real time
            stamp = 1.0 + k / 100.0
            probe.send(stamp, ["axle_1_motor_joint"], [omega * k / 100.0], [0.0])
            if k % 20 == 0:
                x, y = speed * k / 100.0 * np.array([0.6, 0.8]) + rng.normal(0.0, 2.0, 2)
                lat, lon = to_geodetic(x, y, (48.0, 11.0))
                fix = NavSatFix(latitude=float(lat), longitude=float(lon))
                fix.status.status = NavSatStatus.STATUS_FIX
                fix.header.stamp.sec, fix.header.stamp.nanosec = int(stamp), round(
                    (stamp % 1.0) * 1e9) % 1_000_000_000
                fix.position_covariance[0] = fix.position_covariance[4] = 4.0
                fix.position_covariance_type = NavSatFix.COVARIANCE_TYPE_DIAGONAL_KNOWN
                gnss.publish(fix)
            while time.monotonic() - began < k / 150.0:
                probe.spin(0.002)
        deadline, axle, inputs, last = time.monotonic() + 20.0, None, {}, None
        while time.monotonic() < deadline and axle is None:
            probe.spin(0.05)
            for array in arrays:
                for st in array.status:
                    values = {kv.key: kv.value for kv in st.values}
                    if st.name.endswith(": input"):
                        inputs = values
                    elif "wheel_radius 0.576 m contradicted" in st.message:
                        axle = (st.level, values)
                    else:
                        last = (st.message, values)
            arrays.clear()
        assert axle is not None, f"no wheel-radius warning: {inputs} {last}"
        assert axle[0] == b"\x01"
        assert abs(float(axle[1]["wheel_radius_from_gnss"].split()[0]) / 0.6 - 1) < 0.01
        assert int(inputs["gnss_fixes_received"]) >= 50 and inputs["gnss_fixes_unused"] == "0"
    finally:
        assert stop(proc) == 0
        probe.close()
