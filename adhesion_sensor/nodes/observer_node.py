"""ROS 2 node ``adhesion_observer``: the cascaded SMO on every axle of ``joint_states``.

Subscribes ``joint_states`` (sensor-data QoS; position = motor angle [rad], effort = motor
torque [N m], velocity ignored) and publishes ``adhesion/estimate`` (AdhesionEstimate, stamped
with the input stamp) for the axles each message advanced; ``gnss/fix`` (NavSatFix, optional)
feeds the wheel-radius check on /diagnostics. The node only translates messages
and parameters; all numerics live in ``adhesion_sensor.core.pipeline``.
"""

from __future__ import annotations

import time

import numpy as np
from adhesion_msgs.msg import AdhesionEstimate
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import ClockType
from rclpy.exceptions import InvalidParameterValueException, ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState, NavSatFix, NavSatStatus

from adhesion_sensor.core.diagnostics import HealthReporter
from adhesion_sensor.core.interfaces import estimate_fields
from adhesion_sensor.core.parameters import (
    EFFECTIVE_DOCS,
    EFFECTIVE_SOURCE,
    NODE_NAME,
    SPEC_BY_NAME,
    SPECS,
    ObserverSettings,
    effective_values,
    settings_from,
    unknown_parameter,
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
from adhesion_sensor.nodes.node_main import (
    run_node,
    sensor_data_qos,
    serve_stream,
    spec_declared_value,
    spec_descriptor,
    spec_value,
    usage,
)

EFFECTIVE = "effective."  # read-only parameters: the values in use (designed or overridden)
#: parameters every rclpy node has (given to the observer, they are not misspellings)
IGNORED_OVERRIDES = ("use_sim_time", "start_type_description_service")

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
        """Declare SPECS and the read-only effective.* parameters. An override rclpy refuses
        (a float beyond its range) is kept as the reason ``_configure`` fails with, so the
        managed node fails its configure transition rather than its start."""
        self._declaration_errors: dict[str, str] = {}
        for spec in SPECS:
            try:
                self.declare_parameter(spec.name, spec_declared_value(spec), spec_descriptor(spec))
            except InvalidParameterValueException:
                if spec.name not in self._parameter_overrides:
                    raise                           # a default beyond its own range
                self._declare_refused(spec)
        # a value given for a name the node does not declare (a misspelling) would be
        # dropped by rclpy without a word: it fails the configuration instead
        for name in sorted(self._parameter_overrides):
            if name not in SPEC_BY_NAME and name not in IGNORED_OVERRIDES and \
                    not name.startswith(("qos_overrides.", EFFECTIVE)):
                self._declaration_errors[name] = unknown_parameter(name)
        for name, description in EFFECTIVE_DOCS.items():
            source = EFFECTIVE_SOURCE.get(name, name)
            self.declare_parameter(EFFECTIVE + name, 0.0, ParameterDescriptor(
                description=f"(read-only: the value in use; set {source}) {description}; "
                            "one per joint where derived from per-joint parameters",
                read_only=True, dynamic_typing=True))
        self._internal = False                  # the node writes its own parameters
        self._floats_as_floats([self.get_parameter(s.name) for s in SPECS
                                if s.name != "joints"])
        self._locked = bool(self.get_parameter("lock_parameters").value)
        self._io = False                        # subscribed and publishing
        self._accepted: tuple | None = None     # validated change awaiting the post-set
        self._last_change = ""
        self._last_change_at: float | None = None
        self.settings: ObserverSettings | None = None
        self.pipeline: AdhesionPipeline | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

    def _declare_refused(self, spec) -> None:
        """Declare ``spec`` whose override rclpy refused (a number beyond its range) with that
        value and no range, so ``ros2 param get`` reads what was refused; the reason, in
        ``validate_value``'s words, fails the configuration until a valid value is set."""
        refused = self._parameter_overrides[spec.name].value
        try:
            validate_value(spec.name, spec_value(spec, refused))
            reason = f"{spec.name}={refused!r} is not a valid value"
        except ValueError as exc:
            reason = str(exc)
        self._declaration_errors[spec.name] = reason
        descriptor = spec_descriptor(spec)
        descriptor.floating_point_range = []
        self.declare_parameter(spec.name, refused, descriptor)

    def _configure(self) -> None:
        """Validate the parameters and design the gains (ValueError says which and why)."""
        if self._declaration_errors:
            raise ValueError(next(iter(self._declaration_errors.values())))
        values = {spec.name: spec_value(spec, self.get_parameter(spec.name).value)
                  for spec in SPECS if spec.name != "joints"}
        for spec in SPECS:
            if spec.required and values[spec.name] is None:
                raise ValueError(
                    f"parameter {spec.name} is required ({spec.description}): no value reached "
                    f"node {self.get_fully_qualified_name()}; a params file applies under a "
                    f"section keyed by that name or by '/**'")
        try:
            values["joints"] = list(self.get_parameter("joints").value or [])
        except ParameterUninitializedException:
            values["joints"] = []
        self.settings = settings_from(values)
        self.values = values
        self.pipeline = AdhesionPipeline(self.settings, watch_parameters=True)
        warm_up_lane(self.settings)     # the estimator's kernels and the lane
        self._applied(self.settings)

    def _write_own(self, params: list[Parameter]) -> None:
        """Set parameters as the node itself (effective.* are read-only to everyone else):
        rclpy's setter with their own descriptors, which skips the read-only check (rclpy 7's
        ``Node._set_parameters_atomically_common``)."""
        names = [p.name for p in params]
        descriptors = dict(zip(names, self.describe_parameters(names)))
        self._internal = True
        try:
            result = self._set_parameters_atomically_common(params, descriptors)
        finally:
            self._internal = False
        if not result.successful:
            raise RuntimeError(f"the node could not set {names}: {result.reason}")

    def _floats_as_floats(self, params: list[Parameter]) -> None:
        """Integers given for float parameters (``-p axle_load:=25000``, ``ros2 param set
        ... observer_bandwidth 30``) stored as floats, so describe and dump show a double."""
        ints = [Parameter(p.name, value=float(p.value)) for p in params
                if p.name in SPEC_BY_NAME and isinstance(SPEC_BY_NAME[p.name].default, float)
                and isinstance(p.value, int) and not isinstance(p.value, bool)]
        if ints:
            self._write_own(ints)

    def _applied(self, settings: ObserverSettings) -> None:
        """Log gain warnings and publish the effective parameters of ``settings``."""
        for warning in settings.estimator.gain_warnings(settings.nominal_period):
            self.get_logger().warning(warning)
        self._write_own([Parameter(EFFECTIVE + name, value=value)
                         for name, value in effective_values(settings).items()])

    def _open(self, create_publisher) -> None:
        """Estimate publisher (``create_publisher``: plain or lifecycle), subscription,
        diagnostics."""
        qos = QoSOverridingOptions.with_default_policies()
        self.publisher = create_publisher(AdhesionEstimate, "adhesion/estimate",
                                          sensor_data_qos(), qos_overriding_options=qos)
        self.subscription = self.create_subscription(
            JointState, "joint_states", self._on_joint_states, sensor_data_qos(),
            qos_overriding_options=qos, raw=True)
        self.gnss = self.create_subscription(NavSatFix, "gnss/fix", self._on_fix,
                                             sensor_data_qos(), qos_overriding_options=qos)
        self.diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.lane = MessageLane(self.pipeline)
        typestore()            # the estimate encoder's message definitions (0.1 s): not on
        #                        the first sample
        self.reporter = HealthReporter(self.pipeline, self.get_fully_qualified_name(),
                                     self.get_clock().now().nanoseconds * 1e-9)
        # system time at publication minus input stamp (diagnostics.HealthReporter.add_ages)
        self._ages: list[float] = []
        self._simulated = self._on_simulated_time()
        self.diagnostics_timer = self.create_timer(1.0, self._publish_diagnostics)
        # "no estimates" is published as soon as it holds, not at the next period: checked
        # by the run loop between messages (``serve_stream``'s tick)
        self._silence_reported = False
        bandwidth = self.get_parameter(EFFECTIVE + "observer_bandwidth").value
        self.get_logger().info(
            f"observing {self.settings.joints or 'the joints of the first message'}; "
            f"bandwidth {bandwidth:.1f} rad/s at {self.settings.expected_rate} Hz")

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Runtime changes (``ros2 param set``): validated here as a whole, changing nothing;
        an accepted set is applied by ``_after_set_parameters`` right after, between two
        samples, without a bump in the estimates. All are refused under lock_parameters."""
        if self._internal or all(p.name.startswith("qos_overrides.") for p in params):
            return SetParametersResult(successful=True)   # declared read-only by rclpy
        if self._locked:
            reason = ("lock_parameters is true (production profile): runtime parameter "
                      "changes are refused; restart the node with the new values")
            return SetParametersResult(successful=False, reason=reason)
        changes = {p.name: (list(p.value or []) if p.name == "joints" else
                            spec_value(SPEC_BY_NAME[p.name], p.value)
                            if p.name in SPEC_BY_NAME else p.value)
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
        """Apply the change ``_on_set_parameters`` accepted, log it with the old and new
        values (also the last one on /diagnostics), then publish the effective parameters
        (here: the on-set callback must not set parameters itself)."""
        if self._internal:
            return
        for p in params:
            self._declaration_errors.pop(p.name, None)   # a refused override, now set
        self._floats_as_floats(params)
        if self._accepted is None:
            return
        old = self.values
        (self.values, self.settings, changes), self._accepted = self._accepted, None
        self.pipeline.reconfigure(self.settings)
        change = ", ".join(f"{name} {old.get(name)!r} -> {value!r}"
                           for name, value in changes.items())
        stamp = self.get_clock().now().nanoseconds * 1e-9
        self._last_change = f"{change} (at {stamp:.3f} s)"
        self._last_change_at = stamp
        self.get_logger().info(f"parameters applied: {change}")
        self._applied(self.settings)

    def watch_estimates(self) -> None:
        """Publish /diagnostics at once when estimates stop for longer than gap_threshold
        while messages still arrive (``HealthReporter.silence``), once per such stretch; a
        no-op while the node does not observe (``_open`` not yet, or closed)."""
        if not self._io:
            return
        silent = self.reporter.silence(self.get_clock().now().nanoseconds * 1e-9)
        if silent <= self.settings.gate.gap_threshold:
            self._silence_reported = False
        elif not self._silence_reported:
            self._silence_reported = True
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        """diagnostic_msgs/DiagnosticArray on /diagnostics: the statuses of
        ``diagnostics.HealthReporter`` (one for the input, one per axle)."""
        now = self.get_clock().now()
        self.reporter.add_ages(self._ages, self._simulated)
        self.reporter.last_change = self._last_change
        self.reporter.last_change_at = self._last_change_at
        self._ages.clear()
        self._simulated = self._on_simulated_time()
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
            if not self._simulated:
                self._ages.append(time.time() - stamp)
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
        if not self._simulated:
            self._ages.append(time.time() - msg.stamp)
        self.lane.learn(raw)

    def _on_fix(self, msg: NavSatFix) -> None:
        """A GNSS fix for the wheel-radius watch (a fix without a position counts as
        unmatched)."""
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        known = msg.position_covariance_type != NavSatFix.COVARIANCE_TYPE_UNKNOWN
        fixed = msg.status.status >= NavSatStatus.STATUS_FIX
        self.pipeline.gnss_fix(stamp, msg.latitude if fixed else float("nan"), msg.longitude,
                               msg.position_covariance[0] if known else 0.0)

    def _on_simulated_time(self) -> bool:
        """True while this node's clock is /clock (use_sim_time with a time source)."""
        clock = self.get_clock()
        return clock.clock_type == ClockType.ROS_TIME and clock.ros_time_is_active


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
        self.destroy_subscription(self.gnss)
        self.destroy_timer(self.diagnostics_timer)
        self.destroy_lifecycle_publisher(self.publisher)
        self.destroy_publisher(self.diagnostics)


def _observe(node: ObserverMixin, executor, stop) -> None:
    """Estimate every joint_states message as it arrives, waiting on that subscription alone;
    parameters, diagnostics and lifecycle transitions in between (``serve_stream``)."""
    serve_stream(executor, stop, node.context, node.data_subscription, node._on_joint_states,
                 tick=node.watch_estimates)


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
