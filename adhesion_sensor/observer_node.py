"""ROS 2 node ``adhesion_observer``: the cascaded SMO on every axle of ``joint_states``.

Subscribes ``joint_states`` (sensor-data QoS; position = motor angle [rad], effort = motor
torque [N m], velocity ignored) and publishes ``adhesion/estimate`` (AdhesionEstimate, stamped
with the input stamp) for the axles each message advanced. The node only translates messages
and parameters; all numerics live in ``adhesion_sensor.pipeline``.
"""

from __future__ import annotations

import sys

import numpy as np
import rclpy
from adhesion_msgs.msg import AdhesionEstimate
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterValueException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState

from adhesion_sensor.parameters import NODE_NAME, SPECS, settings_from, validate_value
from adhesion_sensor.pipeline import AdhesionPipeline


def _descriptor(spec) -> ParameterDescriptor:
    d = ParameterDescriptor(description=spec.description)
    if spec.low is not None:
        # a required parameter's default 0.0 means "unset": settings_from names it
        low = 0.0 if spec.required else float(spec.low)
        d.floating_point_range = [FloatingPointRange(from_value=low, to_value=float(spec.high))]
    return d


class ObserverNode(Node):
    """Thin rclpy shell around ``AdhesionPipeline``."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        for spec in SPECS:
            if spec.name == "joints":
                self.declare_parameter(spec.name, Parameter.Type.STRING_ARRAY,
                                       _descriptor(spec))
            else:
                self.declare_parameter(spec.name, float(spec.default), _descriptor(spec))
        values = {spec.name: self.get_parameter(spec.name).value for spec in SPECS
                  if spec.name != "joints"}
        try:
            values["joints"] = list(self.get_parameter("joints").value or [])
        except ParameterUninitializedException:
            values["joints"] = []
        self.settings = settings_from(values)      # ValueError says which parameter and why
        for warning in self.settings.estimator.gain_warnings(self.settings.nominal_period):
            self.get_logger().warning(warning)
        self.pipeline = AdhesionPipeline(self.settings.estimator, self.settings.joints,
                                         self.settings.gate, self.settings.nominal_period)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        qos = QoSOverridingOptions.with_default_policies()
        self.publisher = self.create_publisher(AdhesionEstimate, "adhesion/estimate",
                                               qos_profile_sensor_data,
                                               qos_overriding_options=qos)
        self.subscription = self.create_subscription(
            JointState, "joint_states", self._on_joint_states, qos_profile_sensor_data,
            qos_overriding_options=qos)
        g = self.settings.estimator.gains(self.settings.nominal_period)
        self.get_logger().info(
            f"observing {self.settings.joints or 'the joints of the first message'}; "
            f"bandwidth {g.filter_bandwidth:.1f} rad/s at {self.settings.expected_rate} Hz")

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Runtime changes: validated; structural changes need a restart."""
        for p in params:
            if p.name == "use_sim_time" or p.name.startswith("qos_overrides."):
                continue
            try:
                validate_value(p.name, p.value)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            return SetParametersResult(
                successful=False,
                reason=f"{p.name} is read at start-up; restart the node to change it")
        return SetParametersResult(successful=True)

    def _on_joint_states(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        out = self.pipeline.process(stamp, msg.name, msg.position, msg.effort)
        if out is None:
            return
        e = out.output.estimate
        est = AdhesionEstimate()
        est.header.stamp = msg.header.stamp
        est.header.frame_id = msg.header.frame_id
        est.joint_names = out.joints
        est.mu = e.mu.tolist()
        est.mu_dot = e.mu_dot.tolist()
        est.load_torque = e.load_torque.tolist()
        est.load_torque_dot = e.load_torque_dot.tolist()
        est.motor_speed = e.motor_speed.tolist()
        est.peak = np.asarray(out.output.peak, bool).tolist()
        est.valid = np.asarray(out.output.valid, bool).tolist()
        self.publisher.publish(est)


def main(argv: list[str] | None = None) -> int:
    rclpy.init(args=argv)
    try:
        node = ObserverNode()
    except (ValueError, InvalidParameterValueException) as exc:
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
