"""ROS 2 node ``adhesion_plant``: the wheel-rail simulator publishing what a drive measures.

Publishes ``joint_states`` (sensor_msgs/JointState: position = motor encoder angle [rad],
effort = motor torque [N m], velocity empty), ``plant/truth`` (adhesion_msgs/PlantState; built
and sent only while it has a subscriber: use ``wait_for_truth_subscribers`` to get all) and,
as the time source, ``/clock``; with a scenario ``route``, ``gnss/fix`` (sensor_msgs/NavSatFix,
frame ``gnss_link``, the leading axle's position at the route's rate). Torque follows the
scenario, or with ``torque_source:=command`` the latest ``plant/torque_command`` (JointState,
effort per joint).
"""

from __future__ import annotations

import time

import numpy as np
from adhesion_msgs.msg import PlantState
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, NavSatFix, NavSatStatus

from adhesion_sensor.core.interfaces import PLANT_STATE_ARRAYS, plant_state_fields
from adhesion_sensor.io.bagio import (
    GNSS_FRAME,
    encode_clock,
    encode_joint_states,
    encode_plant_states,
    typestore,
)
from adhesion_sensor.nodes.node_main import (
    NodeParam,
    declare,
    run_node,
    sensor_data_qos,
    serve_until,
    usage,
)
from adhesion_sim.scenario import ScenarioError, load_scenario
from adhesion_sim.simulation import Sample, SampleBlock, Simulation


def _time_msg(seconds: float):
    return _time_from_ns(round(seconds * 1e9))


def _time_from_ns(ns: int):
    from builtin_interfaces.msg import Time
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


SERVE_INTERVAL = 0.01   # [s] wall time between two services of callbacks when not pacing
FLUSH_TIMEOUT = 5.0     # [s] longest wait at the end for reliable subscribers' acknowledgements

PARAMS = (
    NodeParam("scenario", "case1_dry_to_wet",
              "shipped scenario name or path to a scenario YAML"),
    NodeParam("publish_rate", 0.0, "[Hz] joint_states rate; 0 = the scenario's", 0.0, 100_000.0),
    NodeParam("speed_factor", 1.0, "simulated seconds per wall second; 0 = as fast as possible",
              0.0, 1000.0),
    NodeParam("publish_clock", True,
              "publish /clock (scenario time) and stamp with it; false: wall-clock stamps"),
    NodeParam("torque_source", "scenario",
              "'scenario' (the scenario's torque profile) or 'command' (plant/torque_command)"),
    NodeParam("block_size", 64, "samples simulated and published per call when running as "
              "fast as possible, open loop (1: one at a time, as when paced)", 1, 100_000),
    NodeParam("start_delay", 0.5, "[s] wall time to wait before the first sample", 0.0, 60.0),
    NodeParam("wait_for_subscribers", 1,
              "wait (up to wait_timeout) until joint_states has this many subscribers (an "
              "observer still compiling its kernels has none yet); 0: start at once", 0, 1000),
    NodeParam("wait_for_truth_subscribers", 0,
              "wait (up to wait_timeout) until plant/truth has this many subscribers", 0, 1000),
    NodeParam("wait_timeout", 120.0, "[s] longest wait for those subscribers; then the "
              "scenario starts anyway, with a warning", 0.0, 3600.0),
)

HELP = usage("plant_node", "The wheel-rail plant simulator (paper eqs. (1)-(6)): publishes "
             "joint_states (motor angle, motor torque),\nplant/truth and /clock, then exits 0 "
             "when the scenario ends.", PARAMS,
             "ros2 run adhesion_sensor plant_node --ros-args -p scenario:=wet_recovery "
             "-p speed_factor:=0.5")


class PlantNode(Node):
    """Steps the simulation at the publish rate, paced by ``speed_factor``; its parameter
    services and the torque command are served between samples (``run``)."""

    def __init__(self):
        super().__init__("adhesion_plant")
        p = declare(self, PARAMS, read_only=True)
        if p["torque_source"] not in ("scenario", "command"):
            raise ValueError(f"torque_source must be 'scenario' or 'command', got "
                             f"{p['torque_source']!r}")
        rate = p["publish_rate"] or None
        self.scenario = load_scenario(p["scenario"], publish_rate=rate)
        self.params = p
        self.sim = Simulation(self.scenario)
        qos = QoSOverridingOptions.with_default_policies()
        self.pub_joints = self.create_publisher(JointState, "joint_states",
                                                sensor_data_qos(),
                                                qos_overriding_options=qos)
        self.pub_truth = self.create_publisher(PlantState, "plant/truth",
                                               QoSProfile(depth=2000,
                                                          reliability=ReliabilityPolicy.RELIABLE),
                                               qos_overriding_options=qos)
        self.pub_clock = self.create_publisher(Clock, "/clock", 10) if p["publish_clock"] \
            else None
        self.pub_fix = self.create_publisher(NavSatFix, "gnss/fix", sensor_data_qos(),
                                             qos_overriding_options=qos) \
            if self.scenario.route else None
        self.command = None
        if p["torque_source"] == "command":
            self.command = np.zeros(self.scenario.n_axles)
            self.create_subscription(JointState, "plant/torque_command", self._on_command,
                                     10)
        # load the compiled kernels and the message encoders now, not inside the timed run
        Simulation(self.scenario).step_block(2)
        typestore()
        # publish_clock false: stamp = wall_offset + scenario time, the offset taken when the
        # first sample leaves (``run``), so a stamp is the wall time it is sent at speed 1
        self.wall_offset = time.time() - self.scenario.publish_from
        self.get_logger().info(
            f"scenario {self.scenario.name}: {self.scenario.n_axles} axle(s), "
            f"{self.scenario.duration} s at {self.scenario.publish_rate} Hz, speed factor "
            f"{p['speed_factor']}, torque from {p['torque_source']}")

    def _on_command(self, msg: JointState) -> None:
        if len(msg.effort) != len(msg.name):
            self.get_logger().warning("torque command with mismatched name/effort ignored")
            return
        for name, value in zip(msg.name, msg.effort):
            if name in self.scenario.joints and np.isfinite(value):
                self.command[self.scenario.joints.index(name)] = value

    def publish(self, sample: Sample) -> None:
        """Publish one sample (and the clock)."""
        stamp_s = sample.time if self.pub_clock else self.wall_offset + sample.time
        stamp = _time_msg(stamp_s)
        if self.pub_clock:
            self.pub_clock.publish(Clock(clock=stamp))
        js = JointState()
        js.header.stamp = stamp
        js.name = list(self.scenario.joints)
        js.position = sample.motor_angle.tolist()
        js.effort = sample.motor_torque.tolist()
        self.pub_joints.publish(js)
        if sample.fix is not None:
            self._publish_fix(stamp, sample.fix)
        if self.pub_truth.get_subscription_count() == 0:
            return       # nobody listens (volatile QoS: a late subscriber gets no old samples)
        truth = PlantState()
        truth.header.stamp = stamp
        truth.joint_names = list(self.scenario.joints)
        for name, value in plant_state_fields(sample.truth).items():
            setattr(truth, name, value.tolist() if isinstance(value, np.ndarray) else value)
        self.pub_truth.publish(truth)

    def publish_block(self, block: SampleBlock) -> None:
        """Publish consecutive samples as serialised messages encoded in bulk (``bagio``'s
        encoders: the bytes rclpy would send), the clock before each sample."""
        joints = list(self.scenario.joints)
        offset = 0.0 if self.pub_clock else self.wall_offset
        stamps = np.round((block.time + offset) * 1e9).astype(np.int64)
        joint_states = encode_joint_states(stamps, joints, block.motor_angle,
                                           block.motor_torque)
        truth = self._truth_table(block, stamps, joints) \
            if self.pub_truth.get_subscription_count() else None
        for k, stamp_ns in enumerate(stamps.tolist()):
            if self.pub_clock:
                self.pub_clock.publish(encode_clock(stamp_ns))
            self.pub_joints.publish(joint_states[k].tobytes())
            if block.fixes[k] is not None:
                self._publish_fix(_time_from_ns(stamp_ns), block.fixes[k])
            if truth is not None:
                self.pub_truth.publish(truth[k].tobytes())

    def _truth_table(self, block: SampleBlock, stamps: np.ndarray, joints: list[str]):
        """The block's PlantState messages, CDR rows (one layout per run of rail labels)."""
        rows, k = [], 0
        while k < len(block):
            end = k + 1
            while end < len(block) and block.rail_condition[end] == block.rail_condition[k]:
                end += 1
            rows.extend(encode_plant_states(
                stamps[k:end], joints, {f: block.truth[f][k:end] for f in PLANT_STATE_ARRAYS},
                tuple(block.rail_condition[k]), block.truth["train_speed"][k:end]))
            k = end
        return rows

    def _publish_fix(self, stamp, fix: tuple[float, float, float]) -> None:
        msg = NavSatFix()
        msg.header.stamp = stamp
        msg.header.frame_id = GNSS_FRAME
        msg.status.status = NavSatStatus.STATUS_FIX
        msg.status.service = NavSatStatus.SERVICE_GPS
        msg.latitude, msg.longitude, msg.altitude = fix
        variance = self.scenario.route.noise ** 2
        msg.position_covariance = [variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, variance]
        msg.position_covariance_type = NavSatFix.COVARIANCE_TYPE_DIAGONAL_KNOWN if variance \
            else NavSatFix.COVARIANCE_TYPE_UNKNOWN
        self.pub_fix.publish(msg)

    def flush(self, executor, stop, timeout: float = FLUSH_TIMEOUT) -> bool:
        """Wait, serving callbacks, until every reliable subscriber has acknowledged all that
        was published (up to ``timeout`` [s]; a warning if not): a run as fast as possible ends
        in a burst, and a sample a reader missed is only sent again on the protocol's next
        heartbeat, which must not find this node gone."""
        publishers = [p for p in (self.pub_joints, self.pub_truth, self.pub_fix,
                                  self.pub_clock) if p is not None]
        deadline = time.monotonic() + timeout
        while not stop.is_set():
            if all(p.wait_for_all_acked(Duration(nanoseconds=20_000_000)) for p in publishers):
                return True
            if time.monotonic() > deadline:
                self.get_logger().warning(f"a reliable subscriber had not acknowledged every "
                                          f"sample {timeout:g} s after the end")
                return False
            executor.spin_once(timeout_sec=0.0)
        return False

    def _wait_for_peers(self, executor, stop) -> None:
        """Wait until the expected subscribers (and, in command mode, a commander) match, at
        most ``wait_timeout`` seconds."""
        deadline = time.monotonic() + self.params["wait_timeout"]
        want = self.params["wait_for_subscribers"]
        want_truth = self.params["wait_for_truth_subscribers"]
        if self.pub_joints.get_subscription_count() < want:
            self.get_logger().info(f"waiting for {want} joint_states subscriber(s) "
                                   f"(wait_for_subscribers; 0 starts at once)")
        while time.monotonic() < deadline and not stop.is_set() and (
                self.pub_joints.get_subscription_count() < want
                or self.pub_truth.get_subscription_count() < want_truth
                or (self.command is not None and want
                    and self.count_publishers("plant/torque_command") == 0)):
            executor.spin_once(timeout_sec=0.05)
        if self.pub_joints.get_subscription_count() < want and not stop.is_set():
            self.get_logger().warning(f"starting with {self.pub_joints.get_subscription_count()}"
                                      f" of {want} joint_states subscribers")

    def run(self, executor, stop) -> float | None:
        """Run the scenario to its end, or until ``stop`` is set (then None); returns the
        achieved real-time factor. Callbacks (parameter services, torque commands) are served
        while it waits for the next sample's time (behind real time: once per sample with a
        torque command, else every SERVE_INTERVAL), and every SERVE_INTERVAL of wall time when
        running as fast as possible (``speed_factor`` 0; then, open loop, the samples are
        simulated and published in blocks: ``Simulation.step_block``, ``publish_block``)."""
        self.sim.skip_unpublished()
        self._wait_for_peers(executor, stop)
        serve_until(executor, stop, time.monotonic() + self.params["start_delay"])
        if stop.is_set():
            return None
        if self.pub_clock:
            self.pub_clock.publish(Clock(clock=_time_msg(0.0)))
        self.wall_offset = time.time() - self.scenario.publish_from
        speed = self.params["speed_factor"]
        start = time.perf_counter()
        served = start
        block = self.params["block_size"]
        blocks = speed == 0 and self.command is None and block > 1   # as fast as it can
        while not self.sim.done and not stop.is_set():
            if blocks:
                self.publish_block(self.sim.step_block(block))
                now = time.perf_counter()
                if now - served > SERVE_INTERVAL:
                    executor.spin_once(timeout_sec=0.0)
                    served = now
                continue
            sample = self.sim.step(self.command)
            self.publish(sample)
            now = time.perf_counter()
            if speed > 0:
                due = start + (sample.time - self.scenario.publish_from) / speed
                if now < due:
                    serve_until(executor, stop, due, clock=time.perf_counter)
                elif self.command is not None or now - served > SERVE_INTERVAL:
                    # behind real time (a slow machine): still take the torque command of
                    # every sample, and the services
                    executor.spin_once(timeout_sec=0.0)
                served = time.perf_counter()
            elif now - served > SERVE_INTERVAL:
                executor.spin_once(timeout_sec=0.0)
                served = now
        if stop.is_set():
            return None
        elapsed = time.perf_counter() - start
        published = self.scenario.duration - self.scenario.publish_from
        factor = published / elapsed if elapsed > 0 else float("inf")
        self.get_logger().info(f"scenario done: {self.sim.index} samples in {elapsed:.2f} s "
                               f"wall ({factor:.2f}x real time)")
        return factor


def main(argv: list[str] | None = None) -> int:
    def run(node: PlantNode, executor, stop) -> None:
        if node.run(executor, stop) is not None:
            node.flush(executor, stop)
            serve_until(executor, stop, time.monotonic() + 0.2)  # let the last messages leave
    return run_node("adhesion_plant", PlantNode, argv, (ScenarioError, ValueError), run, HELP)


if __name__ == "__main__":
    raise SystemExit(main())
