"""The nodes under the ROS 2 command line, as a user meets them (issue #11): --help, Ctrl-C and
SIGTERM at any moment, parameter services of a running plant, integer parameters, read-only
and effective parameters, the managed (lifecycle) observer. Real processes over real DDS."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from nodes_util import (
    RELIABLE_OBSERVER,
    Probe,
    answer,
    call,
    executable,
    ros_env,
    start,
    stop,
    wait_for_text,
)

pytestmark = pytest.mark.ros

NODE_EXECUTABLES = {
    "adhesion_observer": "observer_bandwidth",
    "adhesion_observer_managed": "observer_bandwidth",
    "plant_node": "speed_factor",
    "traction_controller": "cut_fraction",
}


@pytest.mark.parametrize("name, parameter", sorted(NODE_EXECUTABLES.items()))
def test_every_node_answers_help(name, parameter):
    """Usage, its parameters and an example; exit 0; nothing runs (before: the plant ran its
    scenario, the observer failed on a missing parameter)."""
    started = time.monotonic()
    done = subprocess.run([executable(name), "--help"], capture_output=True, text=True,
                          timeout=60, env=ros_env())
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert out.startswith(f"usage: {name}"), out[:200]
    assert "parameters" in out and parameter in out and "example:" in out
    assert "ros2 run adhesion_sensor" in out
    assert "scenario done" not in out + done.stderr and "observing" not in out + done.stderr
    assert time.monotonic() - started < 30


def _quiet_exit(proc: subprocess.Popen, log, what: str) -> None:
    text = log.read_text(errors="replace")
    assert proc.returncode == 0, f"{what}: exit {proc.returncode}\n{text[-3000:]}"
    for bad in ("Traceback", "RCLError", "KeyboardInterrupt", "Exception"):
        assert bad not in text, f"{what}: {bad} in the output\n{text[-3000:]}"


def _catches_sigterm(pid: int) -> bool:
    """Whether the process has a SIGTERM handler (only the entry point installs one)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    return False


def _wait_for_own_handlers(*procs, timeout: float = 10.0) -> None:
    """Until each process runs its entry point (a few tens of ms after exec: before that the
    interpreter is starting and the OS default applies, the process ends by the signal)."""
    deadline = time.monotonic() + timeout
    while not all(_catches_sigterm(p.pid) for p in procs):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs)
        time.sleep(0.002)


def _known_teardown_hang(proc: subprocess.Popen, log) -> bool:
    """The rare hang of docs/nodes.md "Known defect": rclpy's destroy_node stuck in the DDS
    participant's deletion, ended by faulthandler with exit 1 and the stacks."""
    text = log.read_text(errors="replace")
    return proc.returncode == 1 and "Timeout (" in text and "in destroy_node" in text


def _stop_at(tmp_path, k, moment, kind, params_file):
    """Plant and observer in one process group, stopped ``moment`` s after their entry
    points run by ``kind``; returns their processes and logs once both have ended."""
    env = ros_env()
    plant_log, obs_log = tmp_path / f"plant{k}.log", tmp_path / f"obs{k}.log"
    plant = subprocess.Popen(
        [executable("plant_node"), "--ros-args", "-p", "start_delay:=0.2"],
        stdout=plant_log.open("w"), stderr=subprocess.STDOUT, env=env, process_group=0)
    observer = subprocess.Popen(
        [executable("adhesion_observer"), "--ros-args", "--params-file", str(params_file)],
        stdout=obs_log.open("w"), stderr=subprocess.STDOUT, env=env,
        process_group=plant.pid)
    try:
        _wait_for_own_handlers(plant, observer)
        time.sleep(moment)
        if kind == "group-int":
            os.killpg(plant.pid, signal.SIGINT)
        elif kind == "one-int":
            plant.send_signal(signal.SIGINT)
            observer.send_signal(signal.SIGINT)
        else:
            os.killpg(plant.pid, signal.SIGTERM)
        plant.wait(timeout=20)
        observer.wait(timeout=20)
    finally:
        for proc in (plant, observer):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return (plant, plant_log), (observer, obs_log)


def test_nodes_exit_quietly_on_sigint_and_sigterm_at_any_moment(tmp_path, params_file):
    """Plant and observer started in one process group (as ``ros2 run``/a shell runs them),
    then SIGINT to the group, SIGINT to one process, or SIGTERM, at moments from the entry
    point's start (then rclpy and numba are being imported) to mid-scenario: every process
    exits 0, without a traceback. One occurrence of the known teardown hang (docs/nodes.md)
    is run again; any other failure, or a second hang, fails."""
    rng = random.Random(11)
    moments = [0.0, 0.3, 0.8, 1.5, 2.4, 3.2, 4.0, rng.uniform(0.0, 4.0)]
    kinds = ["group-int", "one-int", "term", "group-int", "one-int", "term", "group-int",
             "group-int"]
    hangs = 0
    for k, (moment, kind) in enumerate(zip(moments, kinds)):
        ended = _stop_at(tmp_path, k, moment, kind, params_file)
        if hangs == 0 and any(_known_teardown_hang(*e) for e in ended):
            hangs += 1
            ended = _stop_at(tmp_path, 100 + k, moment, kind, params_file)
        what = f"{kind} at {moment:.2f} s"
        for (proc, log), name in zip(ended, ("plant", "observer")):
            _quiet_exit(proc, log, f"{name}, {what}")


def _parameter_value(value):
    from rclpy.parameter import parameter_value_to_python
    return parameter_value_to_python(value)


def test_running_plant_serves_its_parameters(rclpy_context, tmp_path):
    """``ros2 param list/get`` answer while the scenario runs (before: they timed out), and
    its parameters, read at start-up, refuse a change instead of ignoring it."""
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterValue
    from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    node = rclpy.create_node("param_probe", context=rclpy_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    got = []
    node.create_subscription(JointState, "joint_states", got.append, qos_profile_sensor_data)
    log = tmp_path / "plant.log"
    proc = start([executable("plant_node"), "--ros-args", "-p", "scenario:=wet_recovery",
                  "-p", "wait_for_subscribers:=1", "-p", "publish_rate:=1000"], log, ros_env())
    try:
        deadline = time.monotonic() + 30
        while len(got) < 200:
            assert time.monotonic() < deadline and proc.poll() is None, log.read_text()
            executor.spin_once(timeout_sec=0.05)
        listed, took = call(node, executor, ListParameters, "/adhesion_plant/list_parameters",
                             ListParameters.Request())
        assert "speed_factor" in listed.result.names and "scenario" in listed.result.names
        assert took < 1.0, f"list_parameters took {took:.2f} s"
        values, _ = call(node, executor, GetParameters, "/adhesion_plant/get_parameters",
                          GetParameters.Request(names=["scenario", "publish_rate"]))
        assert [_parameter_value(v) for v in values.values] == ["wet_recovery", 1000]
        change = Parameter(name="speed_factor",
                           value=ParameterValue(type=3, double_value=2.0))
        result, _ = call(node, executor, SetParameters, "/adhesion_plant/set_parameters",
                          SetParameters.Request(parameters=[change]))
        assert not result.results[0].successful
        assert "read-only" in result.results[0].reason
        assert proc.poll() is None, "the scenario should still be running"
    finally:
        stop(proc)
        node.destroy_node()


def test_observer_takes_integers_from_a_params_file(tmp_path, params_file):
    """``axle_load: 25000`` in a params file, as ROS users write it (issue #11, item 1)."""
    text = params_file.read_text()
    assert "axle_load:" in text
    lines = [("    axle_load: 25000" if line.strip().startswith("axle_load:") else line)
             for line in text.splitlines()]
    integers = tmp_path / "integers.yaml"
    integers.write_text("\n".join(lines) + "\n")
    log = tmp_path / "obs.log"
    proc = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                  str(integers)], log, ros_env())
    try:
        wait_for_text(log, "observing", proc)
    finally:
        assert stop(proc) == 0


def test_observer_shows_effective_gains(rclpy_context, tmp_path, params_file, settings):
    """The bandwidth and gains in use are read-only parameters (``ros2 param get
    /adhesion_observer effective.observer_bandwidth``), updated by a runtime change."""
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    from adhesion_sensor.core.parameters import effective_values

    expected = effective_values(settings)
    log = tmp_path / "obs.log"
    proc = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                  str(params_file)], log, ros_env())
    node = rclpy.create_node("gain_probe", context=rclpy_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    names = ["observer_bandwidth", "effective.observer_bandwidth", "effective.gains.k1",
             "effective.sample_period"]
    try:
        wait_for_text(log, "observing", proc)
        got, _ = call(node, executor, GetParameters, "/adhesion_observer/get_parameters",
                       GetParameters.Request(names=names))
        values = [_parameter_value(v) for v in got.values]
        assert values[0] == 0.0                          # "designed"
        assert values[1] == pytest.approx(expected["observer_bandwidth"]) and values[1] > 0
        assert values[2] == pytest.approx(expected["gains.k1"]) and values[2] > 0
        assert values[3] == pytest.approx(1e-3)
        set_bw = Parameter(name="observer_bandwidth",
                           value=ParameterValue(type=3, double_value=30.0))
        result, _ = call(node, executor, SetParameters, "/adhesion_observer/set_parameters",
                          SetParameters.Request(parameters=[set_bw]))
        assert result.results[0].successful, result.results[0].reason
        got, _ = call(node, executor, GetParameters, "/adhesion_observer/get_parameters",
                       GetParameters.Request(names=names[:2]))
        assert [_parameter_value(v) for v in got.values] == [30.0, 30.0]
        forged = Parameter(name="effective.gains.k1",
                           value=ParameterValue(type=3, double_value=1.0))
        result, _ = call(node, executor, SetParameters, "/adhesion_observer/set_parameters",
                          SetParameters.Request(parameters=[forged]))
        assert not result.results[0].successful and "read-only" in result.results[0].reason
    finally:
        assert stop(proc) == 0
        node.destroy_node()


def _lifecycle(node, executor, transition: str | None = None,
               name: str = "adhesion_observer") -> tuple[bool, str]:
    """Trigger ``transition`` (by label) of node ``name`` if given; returns (accepted, state
    label)."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    accepted = True
    if transition is not None:
        before = call(node, executor, GetState, f"/{name}/get_state", GetState.Request())[0]
        client = node.create_client(ChangeState, f"/{name}/change_state")
        assert client.wait_for_service(timeout_sec=15.0), f"/{name}/change_state not offered"
        request = ChangeState.Request(transition=Transition(
            id=getattr(Transition, f"TRANSITION_{transition.upper()}")))
        for _ in range(3):
            result, _ = answer(client, executor, request, 10.0, resend=None)
            if result is not None:
                accepted = result.success
                break
            # a transition is not idempotent: send it again only if it did not run (its answer
            # may have been lost as in ``call``)
            now = call(node, executor, GetState, f"/{name}/get_state", GetState.Request())[0]
            if now.current_state.id != before.current_state.id:
                break
        else:
            raise AssertionError(f"/{name}/change_state did not answer {transition} 3 times")
        node.destroy_client(client)
    state, _ = call(node, executor, GetState, f"/{name}/get_state", GetState.Request())
    return accepted, state.current_state.label


def test_managed_observer_follows_the_lifecycle(rclpy_context, tmp_path, params_file):
    """unconfigured -> configure (gains designed, effective parameters set) -> inactive (no
    estimates) -> activate (estimates flow) -> deactivate (they stop) -> cleanup -> shutdown;
    a configure without the physical parameters fails and leaves it unconfigured."""
    from rcl_interfaces.srv import GetParameters

    probe = Probe(rclpy_context)
    log = tmp_path / "managed.log"
    proc = start([executable("adhesion_observer_managed"), "--ros-args", "--params-file",
                  str(params_file), *RELIABLE_OBSERVER], log, ros_env())
    bare_log = tmp_path / "bare.log"
    try:
        assert _lifecycle(probe.node, probe.executor) == (True, "unconfigured")
        assert _lifecycle(probe.node, probe.executor, "configure") == (True, "inactive")
        got, _ = call(probe.node, probe.executor, GetParameters,
                       "/adhesion_observer/get_parameters",
                       GetParameters.Request(names=["effective.observer_bandwidth"]))
        assert _parameter_value(got.values[0]) > 0
        assert probe.node.count_subscribers("joint_states") == 0
        assert _lifecycle(probe.node, probe.executor, "activate") == (True, "active")
        probe.wait_matched()
        for k in range(50):
            probe.send(1.0 + 1e-3 * k, ["axle_1_motor_joint"], [1e-2 * k], [1000.0])
        probe.wait_estimates(50)
        assert _lifecycle(probe.node, probe.executor, "deactivate") == (True, "inactive")
        before = len(probe.estimates)
        for k in range(50, 100):
            probe.send(1.0 + 1e-3 * k, ["axle_1_motor_joint"], [1e-2 * k], [1000.0])
        probe.spin(1.0)
        assert len(probe.estimates) == before, "an inactive node must not publish"
        assert _lifecycle(probe.node, probe.executor, "cleanup") == (True, "unconfigured")
        assert _lifecycle(probe.node, probe.executor, "unconfigured_shutdown") == (True,
                                                                         "finalized")
        assert stop(proc) == 0
        _quiet_exit(proc, log, "managed observer")
        # without the physical parameters configure fails, the node stays unconfigured (its
        # own name: discovery may still list the services of the node just stopped)
        proc = start([executable("adhesion_observer_managed"), "--ros-args", "-r",
                      "__node:=bare_observer"], bare_log, ros_env())
        try:
            outcome = _lifecycle(probe.node, probe.executor, "configure", "bare_observer")
        except AssertionError as error:
            raise AssertionError(f"{error}; its log:\n{bare_log.read_text()}") from error
        assert outcome == (False, "unconfigured")
        assert "motor_inertia" in bare_log.read_text()
    finally:
        stop(proc)
        probe.close()


def test_a_hung_shutdown_still_ends_with_exit_0():
    """The stop watchdog (``stopping.GRACE``): a process whose main thread never gets back to
    its loop after SIGINT still ends, with exit 0, and says why."""
    from adhesion_sensor.nodes.stopping import GRACE
    code = ("import sys, time; from adhesion_sensor.nodes import stopping; stopping.install(); "
            "print('ready', flush=True); time.sleep(60); sys.exit(3)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    started = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=GRACE + 10)
    assert proc.returncode == 0 and "exiting" in err
    assert GRACE - 0.5 < time.monotonic() - started < GRACE + 5


@pytest.mark.parametrize("direct", [True, False])
def test_stream_serving_delivers_every_message_with_or_without_rclpy_internals(
        rclpy_context, monkeypatch, direct):
    """``node_main.serve_stream`` (the observer's loop) hands every message of a reliable
    stream to the handler in order, waiting on the subscription alone when this rclpy has
    the internals it uses, and through the executor (the subscription's callback) when it does
    not (the fallback); a timer of the node keeps running in both."""
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import UInt32

    from adhesion_sensor.nodes import node_main
    node_main._rclpy_internals.cache_clear()
    if not direct:
        monkeypatch.setattr(node_main, "_rclpy_internals", lambda: None)
    assert node_main.SubscriptionWaiter.available() == direct
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    node = rclpy.create_node("stream_test", context=rclpy_context)
    got, ticks, stop = [], [], threading.Event()

    def handle(raw: bytes) -> None:
        got.append(deserialize_message(raw, UInt32).data)
        if len(got) == 500:
            stop.set()

    by_executor = []
    sub = node.create_subscription(UInt32, "stream",
                                   lambda raw: by_executor.append(1) or handle(raw), qos,
                                   raw=True)
    node.create_timer(0.05, lambda: ticks.append(1))
    pub = node.create_publisher(UInt32, "stream", qos)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    feeder = threading.Thread(target=lambda: [pub.publish(UInt32(data=k)) or time.sleep(0.002)
                                              for k in range(500)])
    deadline = threading.Timer(30.0, stop.set)
    deadline.start()
    feeder.start()
    node_main.serve_stream(executor, stop, rclpy_context, lambda: sub, handle)
    deadline.cancel()
    feeder.join()
    executor.shutdown(timeout_sec=0)
    node.destroy_node()
    assert got == list(range(500))
    assert len(ticks) >= 5
    # direct: the executor only takes what happens to be queued when it serves the timer
    assert len(by_executor) < 100 if direct else len(by_executor) == 500


def test_the_benchmark_switches_the_node_path_the_node_reads(monkeypatch):
    """The benchmark's name for the normal-delivery switch is the nodes' own, and setting it
    to 0 turns the direct subscription wait off."""
    from adhesion_sensor.nodes import node_main
    from adhesion_sensor.tools import bench_node
    assert bench_node.INTERNALS == node_main.INTERNALS_SWITCH
    node_main._rclpy_internals.cache_clear()
    monkeypatch.setenv(node_main.INTERNALS_SWITCH, "0")
    assert not node_main.SubscriptionWaiter.available()
    node_main._rclpy_internals.cache_clear()
    monkeypatch.delenv(node_main.INTERNALS_SWITCH)
    assert node_main.SubscriptionWaiter.available()
    node_main._rclpy_internals.cache_clear()


def test_observer_input_decoding_big_endian_and_garbage():
    """The node's input decoding: little-endian CDR by the project's decoder, big-endian by
    rclpy's, both the same sample; a buffer neither reads is None (the node counts it as
    ``undecodable``, a documented message-level reason)."""
    import numpy as np

    from adhesion_sensor.core.input_gate import MESSAGE_REASONS, REASONS
    from adhesion_sensor.io.bagio import JOINT_STATE, joint_state_message, typestore
    from adhesion_sensor.nodes.observer_node import decode_input
    message = joint_state_message(12.5, ["a", "b"], [1.0, 2.0], [300.0, -400.0])
    little = bytes(typestore().serialize_cdr(message, JOINT_STATE))
    big = bytes(typestore().serialize_cdr(message, JOINT_STATE, little_endian=False))
    assert little != big
    for raw in (little, big):
        sample = decode_input(raw)
        assert (sample.sec, sample.nanosec, sample.name) == (12, 500_000_000, ["a", "b"])
        np.testing.assert_array_equal(sample.position, [1.0, 2.0])
        np.testing.assert_array_equal(sample.effort, [300.0, -400.0])
    assert decode_input(b"\x00\x01\x00\x00\xff") is None
    assert "undecodable" in MESSAGE_REASONS and "undecodable" in REASONS
