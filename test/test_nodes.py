"""Real nodes over real DDS (loopback): plant rate and stamps, observer fed from the bags
agreeing sample for sample with the replay tool, live recording equal to the offline bag,
bad parameters refused."""

from __future__ import annotations

import time

import numpy as np
import pytest
from nodes_util import executable, ros_env, start, start_observer, stop, wait_for_text

from adhesion_sensor.io.bagio import JOINT_STATES_TOPIC, POSITION_TOPIC, TRUTH_TOPIC, read_topics
from adhesion_sensor.tools.replay_run import replay
from adhesion_sim.offline import write_scenario_bag
from adhesion_sim.scenario import load_scenario

pytestmark = pytest.mark.ros


def _reliable(depth=2000):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def feed_and_collect(context, bag, expected_outputs: int, window: int = 200,
                     timeout: float = 120.0):
    """Publish every JointState of ``bag`` (reliable, at most ``window`` unanswered) and
    collect the AdhesionEstimate replies."""
    import rclpy
    from adhesion_msgs.msg import AdhesionEstimate
    from sensor_msgs.msg import JointState

    node = rclpy.create_node("bag_feeder", context=context)
    got = []
    pub = node.create_publisher(JointState, "joint_states", _reliable())
    node.create_subscription(AdhesionEstimate, "adhesion/estimate", got.append, _reliable())
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    deadline = time.monotonic() + 30
    while (pub.get_subscription_count() == 0 or node.count_publishers("adhesion/estimate") == 0
           ) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    time.sleep(0.5)  # let reliable endpoints finish matching
    sent = 0
    deadline = time.monotonic() + timeout
    for item in read_topics(bag, [JOINT_STATES_TOPIC]):
        m = item.message
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = m.header.stamp.sec, \
            m.header.stamp.nanosec
        msg.name = list(m.name)
        msg.position = m.position.tolist()
        msg.effort = m.effort.tolist()
        pub.publish(msg)
        sent += 1
        while sent - len(got) > window and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
    while len(got) < expected_outputs and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    node.destroy_node()
    return sent, got


#: the Bo-Bo's weight transfer as a ROS user writes it (integers, issue #30 item 3)
TRANSFER = {"joints": [f"axle_{i}_motor_joint" for i in range(1, 5)],
            "load_transfer": [-8, -2, 2, 8]}
#: per-axle J_m (integers: rcl refuses a list mixing integers and floats) and r (issue #30
#: item 2)
PER_AXLE = {"joints": [f"axle_{i}_motor_joint" for i in range(1, 7)],
            "motor_inertia": [40, 44, 40, 35, 40, 40],
            "wheel_radius": [0.625, 0.61, 0.625, 0.59, 0.625, 0.64]}


@pytest.mark.parametrize(("name", "estimator", "extra"), [
    ("case1_dry_to_wet", "smo", {}), ("case2_torque_ramp", "smo", {}),
    ("ramp_past_peak", "smo", {}), ("wet_recovery", "smo", {}), ("noisy_sensors", "smo", {}),
    ("six_axles", "smo", {}), ("ramp_past_peak", "smo_implicit", {}),
    ("weight_transfer_bobo", "smo", TRANSFER), ("six_axles", "smo", PER_AXLE)])
def test_observer_node_agrees_with_replay_sample_for_sample(bags, params_file, rclpy_context,
                                                           tmp_path, name, estimator, extra):
    from adhesion_sensor.core.parameters import config_path, load_params_file, settings_from
    settings = settings_from({**load_params_file(params_file), "estimator": estimator,
                              **extra})
    reference = replay(bags / name, settings)
    if extra:       # a params file, as users give lists (rcl drops a command-line value of
        #             another type than the same key's in a params file)
        import yaml
        params_file = tmp_path / "params.yaml"
        params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
            **load_params_file(config_path("observer.yaml")), **extra}}}))
    proc, log = start_observer(tmp_path, params_file, ["-p", f"estimator:={estimator}"])
    try:
        wait_for_text(log, "observing", proc)
        sent, got = feed_and_collect(rclpy_context, bags / name, len(reference.outputs))
    finally:
        stop(proc)
    assert sent == reference.messages
    assert len(got) == len(reference.outputs), log.read_text()[-2000:]
    for msg, ref in zip(got, reference.outputs):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        assert stamp == pytest.approx(ref.stamp, abs=1e-9)
        assert list(msg.joint_names) == ref.joints
        e = ref.output.estimate
        assert np.array_equal(msg.mu, e.mu) and np.array_equal(msg.mu_dot, e.mu_dot)
        assert np.array_equal(msg.load_torque, e.load_torque)
        assert np.array_equal(msg.load_torque_dot, e.load_torque_dot)
        assert np.array_equal(msg.motor_speed, e.motor_speed)
        assert list(msg.peak) == list(ref.output.peak)
        assert list(msg.valid) == list(ref.output.valid)


def test_plant_node_rate_and_monotonic_stamps(rclpy_context, tmp_path):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    scenario = tmp_path / "short.yaml"
    scenario.write_text("duration: 1.0\nn_axles: 2\npublish_rate: 500\n"
                        "torque: {type: constant, value: 3000}\n")
    node = rclpy.create_node("rate_probe", context=rclpy_context)
    got = []
    # best effort as the plant publishes, but a deep reader queue: a probe delayed a few ms
    # (a neighbour process exiting) must not lose samples on its own side (depth 5)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    node.create_subscription(JointState, "joint_states",
                             lambda m: got.append((time.monotonic(), m)), qos)
    executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    log = tmp_path / "plant.log"
    proc = start([executable("plant_node"), "--ros-args", "-p", f"scenario:={scenario}",
                  "-p", "start_delay:=1.5", "-p", "wait_for_subscribers:=1"], log, ros_env())
    try:
        while proc.poll() is None:
            executor.spin_once(timeout_sec=0.01)
        for _ in range(50):
            executor.spin_once(timeout_sec=0.01)
    finally:
        stop(proc)
        node.destroy_node()
    assert proc.returncode == 0, log.read_text()
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, m in got])
    assert len(got) >= 0.95 * 500, f"{len(got)} of 500 samples arrived"
    assert np.all(np.diff(stamps) > 0), "stamps must increase"
    # on the 2 ms grid (a best-effort sample lost under load leaves a gap of whole periods)
    periods = np.diff(stamps) * 500
    assert np.allclose(periods, np.round(periods), atol=1e-6), "stamps off the 500 Hz grid"
    assert np.mean(np.round(periods) == 1) >= 0.95
    wall = got[-1][0] - got[0][0]
    assert 0.5 < wall < 6.0, f"1 s of simulated time took {wall:.2f} s wall"
    m = got[0][1]
    assert list(m.name) == ["axle_1_motor_joint", "axle_2_motor_joint"]
    assert len(m.position) == len(m.effort) == 2 and len(m.velocity) == 0


@pytest.mark.parametrize("speed", ["1.0", "0.0"])
def test_live_recording_matches_offline_bag(tmp_path, speed):
    """What the plant node publishes, paced (one sample at a time) or as fast as it can (in
    blocks, serialised in bulk), is what the offline bag writer writes."""
    scenario = tmp_path / "rec.yaml"
    scenario.write_text("duration: 1.0\nn_axles: 2\ntorque: {type: ramp, rate: 4000}\n"
                        "rail: {initial: dry, changes: [{condition: wet, at_time: 0.5}]}\n"
                        "sensors: {encoder_counts: 4096, torque_noise_rms: 20, seed: 3}\n"
                        "route: {start: [52.0, 5.0], heading: 30, rate: 10, noise: 2.0}\n")
    live = tmp_path / "live"
    rec_log = tmp_path / "rec.log"
    recorder = start([executable("adhesion-record"), str(live), "--reliability", "reliable",
                      "--topics", JOINT_STATES_TOPIC, TRUTH_TOPIC, POSITION_TOPIC,
                      "--ros-args", "-p", "use_sim_time:=true"], rec_log, ros_env())
    try:
        wait_for_text(rec_log, "recording", recorder)
        plant = start([executable("plant_node"), "--ros-args", "-p", f"scenario:={scenario}",
                       "-p", "start_delay:=1.5", "-p", "wait_for_subscribers:=1",
                       "-p", f"speed_factor:={speed}",
                       "-p", "wait_for_truth_subscribers:=1",
                       "-p", "qos_overrides./joint_states.publisher.reliability:=reliable",
                       "-p", "qos_overrides./joint_states.publisher.depth:=1000",
                       "-p", "qos_overrides./gnss/fix.publisher.reliability:=reliable",
                       "-p", "qos_overrides./gnss/fix.publisher.depth:=100"],
                      tmp_path / "plant.log", ros_env())
        assert plant.wait(timeout=60) == 0
        time.sleep(1.0)
    finally:
        stop(recorder)
    offline = tmp_path / "offline"
    write_scenario_bag(load_scenario(scenario), offline, "mcap")

    def load(path):
        out = {JOINT_STATES_TOPIC: [], TRUTH_TOPIC: [], POSITION_TOPIC: []}
        for item in read_topics(path, list(out)):
            out[item.topic].append(item.message)
        return out

    a, b = load(live), load(offline)
    for topic in (JOINT_STATES_TOPIC, TRUTH_TOPIC):
        assert len(a[topic]) == len(b[topic]) == 1000, (topic, rec_log.read_text())
    for x, y in zip(a[JOINT_STATES_TOPIC], b[JOINT_STATES_TOPIC]):
        assert (x.header.stamp.sec, x.header.stamp.nanosec) == (y.header.stamp.sec,
                                                                y.header.stamp.nanosec)
        assert np.array_equal(x.position, y.position) and np.array_equal(x.effort, y.effort)
    for x, y in zip(a[TRUTH_TOPIC], b[TRUTH_TOPIC]):
        assert np.array_equal(x.mu, y.mu) and np.array_equal(x.slope, y.slope)
        assert list(x.rail_condition) == list(y.rail_condition)
        assert x.train_speed == y.train_speed
    assert len(a[POSITION_TOPIC]) == len(b[POSITION_TOPIC]) == 11   # 10 Hz, first sample on
    for x, y in zip(a[POSITION_TOPIC], b[POSITION_TOPIC]):
        assert (x.latitude, x.longitude, x.header.frame_id) == (y.latitude, y.longitude,
                                                                 y.header.frame_id)
        assert x.position_covariance[0] == y.position_covariance[0] == 4.0


@pytest.mark.parametrize("args, message", [
    (["-p", "gear_ratio:=-1.0"], "gear_ratio"),
    (["-p", "peak.dwell:=-0.5"], "peak.dwell"),
    (["-p", "joints:=[a, a]"], "joints must not repeat"),
    (["-p", "expected_rat:=500.0"], "unknown parameter 'expected_rat': did you mean "
                                    "'expected_rate'?"),
    (["-p", "max_abs_torque:=1.0"], "max_abs_torque"),
    (["--params-file", "/no/such/params.yaml"], "Couldn't parse params file"),
])
def test_observer_refuses_bad_parameters(tmp_path, params_file, args, message):
    proc, log = start_observer(tmp_path, params_file, args)
    assert proc.wait(timeout=30) == 2
    assert message in log.read_text()


def test_observer_takes_integers_for_float_parameters(tmp_path, params_file):
    """ROS users write axle_load:=25000; it is a number like 25000.0 (issue #11, item 1)."""
    proc, log = start_observer(tmp_path, params_file, ["-p", "axle_load:=25000",
                                                       "-p", "gear_ratio:=3"])
    try:
        wait_for_text(log, "observing", proc)
    finally:
        stop(proc)
    # without the params file: rcl drops a command-line value whose type differs from the
    # same '/**' key's value in a params file, so the shipped file would hide it
    log = tmp_path / "bad.log"
    proc = start([executable("adhesion_observer"), "--ros-args", "-p", "motor_inertia:=40.0",
                  "-p", "gear_ratio:=2.6", "-p", "wheel_radius:=0.625",
                  "-p", "axle_load:=heavy"], log, ros_env())
    assert proc.wait(timeout=30) == 2
    assert "axle_load must be a finite number" in log.read_text()


def test_observer_requires_physical_parameters(tmp_path):
    log = tmp_path / "o.log"
    proc = start([executable("adhesion_observer")], log, ros_env())
    assert proc.wait(timeout=30) == 2
    assert "motor_inertia" in log.read_text() and "required" in log.read_text()


def test_the_plant_waits_for_a_subscriber_by_default(tmp_path, rclpy_context):
    """Started alone with its defaults, the plant holds the scenario until joint_states has a
    subscriber (an observer still loading), then runs it whole from its first sample."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    scenario = tmp_path / "wait.yaml"
    scenario.write_text("duration: 0.2\nn_axles: 1\npublish_rate: 500\n"
                        "torque: {type: constant, value: 3000}\n")
    log = tmp_path / "plant.log"
    # the default start_delay (0.5 s) lets the subscriber's side match the plant as well
    proc = start([executable("plant_node"), "--ros-args", "-p", f"scenario:={scenario}",
                  "-p", "speed_factor:=0.0"], log, ros_env())
    node = None
    try:
        deadline = time.monotonic() + 30.0
        while "waiting for 1 joint_states subscriber" not in log.read_text() and \
                time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(2.0)
        assert proc.poll() is None, f"the plant ran unheard: {log.read_text()}"
        got = []
        node = rclpy.create_node("late_probe", context=rclpy_context)
        node.create_subscription(JointState, "joint_states", got.append,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
        executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(node)
        while proc.poll() is None and time.monotonic() < deadline + 30.0:
            executor.spin_once(timeout_sec=0.01)
        for _ in range(50):
            executor.spin_once(timeout_sec=0.01)
    finally:
        stop(proc)
        if node is not None:
            node.destroy_node()
    assert proc.returncode == 0, log.read_text()
    assert len(got) >= 95 and got[0].header.stamp.sec == 0, len(got)
