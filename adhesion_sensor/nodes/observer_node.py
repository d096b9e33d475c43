"""ROS 2 node ``adhesion_observer``: the cascaded SMO on every axle of ``joint_states``.

Subscribes ``joint_states`` (sensor-data QoS; position = motor angle [rad], effort = motor
torque [N m], velocity ignored) and publishes ``adhesion/estimate`` (AdhesionEstimate, stamped
with the input stamp) for the axles each message advanced. The node only translates messages
and parameters; all numerics live in ``adhesion_sensor.core.pipeline``.
"""

from __future__ import annotations

import time

import numpy as np
from adhesion_msgs.msg import AdhesionEstimate
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from adhesion_sensor.core.diagnostics import HealthReporter
from adhesion_sensor.core.interfaces import estimate_fields
from adhesion_sensor.core.parameters import (
    EFFECTIVE_DOCS,
    NODE_NAME,
    SPECS,
    ObserverSettings,
    effective_values,
    settings_from,
    validate_value,
)
from adhesion_sensor.core.pipeline import AdhesionPipeline
from adhesion_sensor.io.bagio import (
    JointSample,
    decode_joint_state,
    encode_estimate,
    typestore,
)
from adhesion_sensor.io.message_lane import MessageLane, warm_up_lane
from adhesion_sensor.nodes.node_main import run_node, serve_stream, usage


def _descriptor(spec, dynamic: bool = False) -> ParameterDescriptor:
    """``dynamic`` for numbers: ROS users write integers for floats (axle_load:=25000); the
    value is type-checked and converted by ``parameters.validate_value``."""
    d = ParameterDescriptor(description=spec.description, dynamic_typing=dynamic)
    if spec.low is not None:
        # a required parameter's default 0.0 means "unset": settings_from names it
        low = 0.0 if spec.required else float(spec.low)
        d.floating_point_range = [FloatingPointRange(from_value=low, to_value=float(spec.high))]
    return d


EFFECTIVE = "effective."  # read-only parameters: the values in use (designed or overridden)

HELP = usage(NODE_NAME, "The cascaded sliding-mode adhesion observer (paper eqs. (14)-(53)): "
             "subscribes joint_states,\npublishes adhesion/estimate (mu, d(mu)/dt, peak flag, "
             "valid) and /diagnostics. The four\nphysical parameters are required; the values "
             "in use are readable as effective.* parameters.", SPECS,
             "ros2 run adhesion_sensor adhesion_observer --ros-args --params-file "
             "config/observer.yaml -p use_sim_time:=true")


class ObserverMixin:
    """The observer's ROS side, shared by the plain node and the managed (lifecycle) node:
    parameters, the effective (in-use) parameters, messages, diagnostics. Numerics live in
    ``adhesion_sensor.core.pipeline``."""

    def _declare_observer_parameters(self) -> None:
        for spec in SPECS:
            if spec.name == "joints":
                self.declare_parameter(spec.name, Parameter.Type.STRING_ARRAY,
                                       _descriptor(spec))
            elif isinstance(spec.default, str):
                self.declare_parameter(spec.name, spec.default,
                                       ParameterDescriptor(description=spec.description))
            else:
                self.declare_parameter(spec.name, float(spec.default),
                                       _descriptor(spec, dynamic=True))
        for name, description in EFFECTIVE_DOCS.items():
            self.declare_parameter(EFFECTIVE + name, 0.0, ParameterDescriptor(
                description=f"(read-only, set by the node) {description}"))
        self._writing_effective = False
        self._io = False                        # subscribed and publishing
        self._accepted: tuple | None = None     # validated change awaiting the post-set
        self.settings: ObserverSettings | None = None
        self.pipeline: AdhesionPipeline | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

    def _configure(self) -> None:
        """Validate the parameters and design the gains (ValueError says which and why)."""
        values = {spec.name: self.get_parameter(spec.name).value for spec in SPECS
                  if spec.name != "joints"}
        try:
            values["joints"] = list(self.get_parameter("joints").value or [])
        except ParameterUninitializedException:
            values["joints"] = []
        self.settings = settings_from(values)
        self.values = values
        self.pipeline = AdhesionPipeline(self.settings)
        warm_up_lane(self.settings)     # the estimator's kernels and the lane
        self._applied(self.settings)

    def _applied(self, settings: ObserverSettings) -> None:
        """Log gain warnings and publish the effective parameters of ``settings``."""
        for warning in settings.estimator.gain_warnings(settings.nominal_period):
            self.get_logger().warning(warning)
        self._writing_effective = True
        try:
            self.set_parameters([Parameter(EFFECTIVE + name, value=float(value))
                                 for name, value in effective_values(settings).items()])
        finally:
            self._writing_effective = False

    def _open(self, create_publisher) -> None:
        """Estimate publisher (``create_publisher``: plain or lifecycle), subscription,
        diagnostics."""
        qos = QoSOverridingOptions.with_default_policies()
        self.publisher = create_publisher(AdhesionEstimate, "adhesion/estimate",
                                          qos_profile_sensor_data, qos_overriding_options=qos)
        self.subscription = self.create_subscription(
            JointState, "joint_states", self._on_joint_states, qos_profile_sensor_data,
            qos_overriding_options=qos, raw=True)
        self.diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.lane = MessageLane(self.pipeline)
        typestore()            # the estimate encoder's message definitions (0.1 s): not on
        #                        the first sample
        self.reporter = HealthReporter(self.pipeline, NODE_NAME,
                                     self.get_clock().now().nanoseconds * 1e-9)
        # input stamp to estimate published, on this node's clock (wall or /clock)
        self._ages: list[float] = []
        self.diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics)
        bandwidth = self.get_parameter(EFFECTIVE + "observer_bandwidth").value
        self.get_logger().info(
            f"observing {self.settings.joints or 'the joints of the first message'}; "
            f"bandwidth {bandwidth:.1f} rad/s at {self.settings.expected_rate} Hz")

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Runtime changes (``ros2 param set``): validated here as a whole, changing nothing;
        an accepted set is applied by ``_after_set_parameters`` right after, between two
        samples, without a bump in the estimates."""
        effective = [p.name for p in params if p.name.startswith(EFFECTIVE)]
        if effective:
            if self._writing_effective:
                return SetParametersResult(successful=True)
            reason = (f"{effective[0]} is read-only: it shows the value in use; set "
                      f"{effective[0][len(EFFECTIVE):]} instead")
            return SetParametersResult(successful=False, reason=reason)
        changes = {p.name: (list(p.value or []) if p.name == "joints" else p.value)
                   for p in params
                   if p.name != "use_sim_time" and not p.name.startswith("qos_overrides.")}
        try:
            for name, value in changes.items():
                validate_value(name, value)
            if not changes or self.pipeline is None:   # not configured: read at configure
                return SetParametersResult(successful=True)
            candidate = {**self.values, **changes}
            settings = settings_from(candidate)
            self.pipeline.check(settings)
        except ValueError as exc:
            self.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self._accepted = (candidate, settings, changes)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        """Apply the change ``_on_set_parameters`` accepted, then publish the effective
        parameters (here: the on-set callback must not set parameters itself)."""
        if self._accepted is None:
            return
        (self.values, self.settings, changes), self._accepted = self._accepted, None
        self.pipeline.reconfigure(self.settings)
        self.get_logger().info(f"parameters applied: {changes}")
        self._applied(self.settings)

    def _publish_diagnostics(self) -> None:
        """diagnostic_msgs/DiagnosticArray on /diagnostics: the statuses of
        ``diagnostics.HealthReporter`` (one for the input, one per axle)."""
        now = self.get_clock().now()
        self.reporter.latency.add(self._ages)
        self._ages.clear()
        array = DiagnosticArray()
        array.header.stamp = now.to_msg()
        for status in self.reporter.report(now.nanoseconds * 1e-9):
            array.status.append(DiagnosticStatus(
                level=bytes([status.level]), name=status.name, message=status.message,
                hardware_id=status.hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in status.values]))
        self.diagnostics.publish(array)

    def data_subscription(self):
        """The joint_states subscription while the node observes, else None."""
        return self.subscription if self._io else None

    def _on_joint_states(self, raw: bytes) -> None:
        """One serialised JointState (the subscription is raw). The usual message takes the
        compiled lane (``io.message_lane``: bytes in, bytes out, one call); any other the
        message path: the project's CDR decoder (several times faster than rclpy's
        conversion to a message object), the pipeline, ``bagio.encode_estimate``; the lane
        then learns its layout."""
        taken = self.lane.process(raw)
        if taken is not None:
            estimate, stamp = taken
            self.publisher.publish(estimate)
            self._ages.append(self._now() - stamp)
            return
        msg = decode_input(raw)
        if msg is None:
            self.pipeline.gate.reject("undecodable")
            return
        out = self.pipeline.process(msg.stamp, msg.name, msg.position, msg.effort)
        if out is None:
            return
        self.publisher.publish(encode_estimate(msg.sec, msg.nanosec, out.joints,
                                               estimate_fields(out.output), msg.frame_id))
        self._ages.append(self._now() - msg.stamp)
        self.lane.learn(raw)

    def _now(self) -> float:
        """This node's time [s] (ROS time: /clock under use_sim_time), cheaply: the system
        clock while simulated time is not active (then they are the same)."""
        clock = self.get_clock()
        if clock.clock_type == ClockType.ROS_TIME and not clock.ros_time_is_active:
            return time.time()
        return clock.now().nanoseconds * 1e-9


def decode_input(raw: bytes) -> JointSample | None:
    """A serialised sensor_msgs/JointState: by the project's decoder (little-endian CDR), else
    by rclpy's (any layout it reads, e.g. big-endian); None when neither can."""
    try:
        return decode_joint_state(raw)
    except ValueError:
        pass
    try:
        typed = deserialize_message(raw, JointState)
    except Exception:  # rclpy raises several types for a buffer it cannot read
        return None
    stamp = typed.header.stamp
    return JointSample(stamp.sec + stamp.nanosec * 1e-9, list(typed.name),
                       np.asarray(typed.position, float), np.asarray(typed.velocity, float),
                       np.asarray(typed.effort, float), stamp.sec, stamp.nanosec,
                       typed.header.frame_id)


class ObserverNode(ObserverMixin, Node):
    """The plain node: configured and observing from construction."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._declare_observer_parameters()
        self._configure()      # ValueError says which parameter and why
        self._open(self.create_publisher)
        self._io = True


class ManagedObserverNode(ObserverMixin, LifecycleNode):
    """The managed (lifecycle) node, driven by ``ros2 lifecycle set`` or a launch file:
    configure = validate the parameters and design the gains (a bad parameter fails the
    transition and the node stays unconfigured); activate = subscribe and publish;
    deactivate = stop subscribing (the estimator keeps its state; the next sample after a gap
    re-initialises it as a gap does); cleanup = drop the estimator; shutdown = all of it."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._declare_observer_parameters()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._configure()
        except ValueError as exc:
            self.get_logger().error(f"configure failed: {exc}")
            self.settings = self.pipeline = None
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info("configured: parameters valid, gains designed (inactive)")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._open(self.create_lifecycle_publisher)
        self._io = True
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_deactivate(state)
        self._close()
        self.get_logger().info("deactivated: not subscribing, not publishing")
        return result

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.settings = self.pipeline = None
        self.get_logger().info("cleaned up (unconfigured)")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close()
        self.settings = self.pipeline = None
        return TransitionCallbackReturn.SUCCESS

    def _close(self) -> None:
        if not self._io:
            return
        self._io = False
        self.destroy_subscription(self.subscription)
        self.destroy_timer(self.diagnostics_timer)
        self.destroy_lifecycle_publisher(self.publisher)
        self.destroy_publisher(self.diagnostics)


def _observe(node: ObserverMixin, executor, stop) -> None:
    """Estimate every joint_states message as it arrives, waiting on that subscription alone;
    parameters, diagnostics and lifecycle transitions in between (``serve_stream``)."""
    serve_stream(executor, stop, node.context, node.data_subscription, node._on_joint_states)


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_NAME, ObserverNode, argv, run=_observe, help_text=HELP)


MANAGED_HELP = HELP.replace(f"usage: {NODE_NAME}", "usage: adhesion_observer_managed", 1) \
    .replace("ros2 run adhesion_sensor adhesion_observer ",
             "ros2 run adhesion_sensor adhesion_observer_managed ") + (
    "\n  ros2 lifecycle set /adhesion_observer configure   # then: activate, deactivate, "
    "cleanup, shutdown")


def main_managed(argv: list[str] | None = None) -> int:
    """The managed node: starts unconfigured; ``ros2 lifecycle set`` drives it."""
    return run_node(NODE_NAME, ManagedObserverNode, argv, run=_observe, help_text=MANAGED_HELP)


if __name__ == "__main__":
    raise SystemExit(main())
