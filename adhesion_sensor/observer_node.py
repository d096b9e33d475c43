"""ROS 2 node ``adhesion_observer``: the cascaded SMO on every axle of ``joint_states``.

Subscribes ``joint_states`` (sensor-data QoS; position = motor angle [rad], effort = motor
torque [N m], velocity ignored) and publishes ``adhesion/estimate`` (AdhesionEstimate, stamped
with the input stamp) for the axles each message advanced. The node only translates messages
and parameters; all numerics live in ``adhesion_sensor.pipeline``.
"""

from __future__ import annotations

import gc

import numpy as np
from adhesion_msgs.msg import AdhesionEstimate
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState

from adhesion_sensor.estimator import warm_up
from adhesion_sensor.metrics import LatencyHistogram
from adhesion_sensor.node_main import run_node
from adhesion_sensor.parameters import NODE_NAME, SPECS, settings_from, validate_value
from adhesion_sensor.pipeline import AdhesionPipeline

DRAIN_LIMIT = 100      # queued joint_states taken per callback beyond the first
DIVERGENCE_HOLD = 5.0  # [s] an axle's diagnostic stays ERROR this long after a divergence


def _descriptor(spec, dynamic: bool = False) -> ParameterDescriptor:
    """``dynamic`` for numbers: ROS users write integers for floats (axle_load:=25000); the
    value is type-checked and converted by ``parameters.validate_value``."""
    d = ParameterDescriptor(description=spec.description, dynamic_typing=dynamic)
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
            elif isinstance(spec.default, str):
                self.declare_parameter(spec.name, spec.default,
                                       ParameterDescriptor(description=spec.description))
            else:
                self.declare_parameter(spec.name, float(spec.default),
                                       _descriptor(spec, dynamic=True))
        values = {spec.name: self.get_parameter(spec.name).value for spec in SPECS
                  if spec.name != "joints"}
        try:
            values["joints"] = list(self.get_parameter("joints").value or [])
        except ParameterUninitializedException:
            values["joints"] = []
        self.settings = settings_from(values)      # ValueError says which parameter and why
        for warning in self.settings.estimator.gain_warnings(self.settings.nominal_period):
            self.get_logger().warning(warning)
        self.values = values
        self.pipeline = AdhesionPipeline(self.settings)
        warm_up(self.settings.estimator)
        # Everything loaded so far (rclpy, numba, numpy) lives as long as the node: keep it out
        # of the garbage collector's full passes, which otherwise stall a callback for ms.
        gc.freeze()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        qos = QoSOverridingOptions.with_default_policies()
        self.publisher = self.create_publisher(AdhesionEstimate, "adhesion/estimate",
                                               qos_profile_sensor_data,
                                               qos_overriding_options=qos)
        self.subscription = self.create_subscription(
            JointState, "joint_states", self._on_joint_states, qos_profile_sensor_data,
            qos_overriding_options=qos)
        self.diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag_last = self.get_clock().now()
        self._diag_received = 0
        self._diag_samples: dict[str, int] = {}
        self._diag_divergence: dict[str, tuple] = {}
        # input stamp to estimate published, on this node's clock (wall or /clock)
        self.latency = LatencyHistogram()
        self._ages: list[float] = []
        self.create_timer(1.0, self._publish_diagnostics)
        g = self.settings.estimator.gains(self.settings.nominal_period)
        self.get_logger().info(
            f"observing {self.settings.joints or 'the joints of the first message'}; "
            f"bandwidth {g.filter_bandwidth:.1f} rad/s at {self.settings.expected_rate} Hz")

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Runtime changes (``ros2 param set``): validated as a whole; an accepted set is
        applied at once, between two samples, without a bump in the estimates."""
        changes = {p.name: (list(p.value or []) if p.name == "joints" else p.value)
                   for p in params
                   if p.name != "use_sim_time" and not p.name.startswith("qos_overrides.")}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            for name, value in changes.items():
                validate_value(name, value)
            candidate = {**self.values, **changes}
            settings = settings_from(candidate)
            self.pipeline.reconfigure(settings)
        except ValueError as exc:
            self.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self.values, self.settings = candidate, settings
        for warning in settings.estimator.gain_warnings(settings.nominal_period):
            self.get_logger().warning(warning)
        self.get_logger().info(f"parameters applied: {changes}")
        return SetParametersResult(successful=True)

    def _publish_diagnostics(self) -> None:
        """diagnostic_msgs/DiagnosticArray on /diagnostics: one status per axle plus the input."""
        now = self.get_clock().now()
        elapsed = (now - self._diag_last).nanoseconds * 1e-9
        self._diag_last = now
        array = DiagnosticArray()
        array.header.stamp = now.to_msg()
        counts = self.pipeline.counts
        overall = DiagnosticStatus(name=f"{NODE_NAME}: input", hardware_id=NODE_NAME)
        received = self.pipeline.gate.received
        rate = (received - self._diag_received) / elapsed if elapsed > 0 else 0.0
        self._diag_received = received
        overall.level = DiagnosticStatus.OK if rate > 0 else DiagnosticStatus.WARN
        overall.message = "receiving" if rate > 0 else "no joint_states"
        self.latency.add(self._ages)
        self._ages.clear()
        lat = self.latency
        overall.values = [KeyValue(key="messages_received", value=str(received)),
                          KeyValue(key="estimates_published", value=str(self.pipeline.published)),
                          KeyValue(key="input_rate_hz", value=f"{rate:.1f}"),
                          KeyValue(key="latency_p50_ms", value=f"{1e3 * lat.percentile(50):.2f}"),
                          KeyValue(key="latency_p99_ms", value=f"{1e3 * lat.percentile(99):.2f}"),
                          KeyValue(key="latency_max_ms", value=f"{1e3 * lat.maximum:.2f}")]
        overall.values += [KeyValue(key=f"rejected.{k}", value=str(v))
                           for k, v in sorted(counts.items())]
        array.status.append(overall)
        for joint, h in self.pipeline.health.items():
            st = DiagnosticStatus(name=f"{NODE_NAME}: {joint}", hardware_id=joint)
            samples = h.samples - self._diag_samples.get(joint, 0)
            self._diag_samples[joint] = h.samples
            axle_rate = samples / elapsed if elapsed > 0 else 0.0
            if h.events["divergence"] > self._diag_divergence.get(joint, (0, None))[0]:
                self._diag_divergence[joint] = (h.events["divergence"], now)
            seen = self._diag_divergence.get(joint, (0, None))[1]
            recent_divergence = seen is not None and \
                (now - seen).nanoseconds * 1e-9 < DIVERGENCE_HOLD
            rejected = sum(self.pipeline.gate.axle_counts.get(joint, {}).values())
            if recent_divergence or samples == 0:
                st.level = DiagnosticStatus.ERROR
                st.message = "observer diverged and was reset" if recent_divergence \
                    else "no samples"
            elif not h.converged:
                st.level, st.message = DiagnosticStatus.WARN, "converging"
            else:
                st.level = DiagnosticStatus.OK
                st.message = "at adhesion peak" if h.peak else "ok"
            st.values = [
                KeyValue(key="input_rate_hz", value=f"{axle_rate:.1f}"),
                KeyValue(key="converged", value=str(h.converged)),
                KeyValue(key="peak", value=str(h.peak)),
                KeyValue(key="residual_rad", value=f"{h.residual:.3e}"),
                KeyValue(key="rejected_samples", value=str(rejected)),
                KeyValue(key="resets", value=str(h.resets)),
                KeyValue(key="last_reset_stamp", value="" if h.last_reset_stamp is None
                         else f"{h.last_reset_stamp:.6f}"),
                KeyValue(key="last_reset_reason", value=h.last_reset_reason),
            ]
            st.values += [KeyValue(key=f"rejected.{k}", value=str(v)) for k, v in
                          sorted(self.pipeline.gate.axle_counts.get(joint, {}).items())]
            array.status.append(st)
        self.diagnostics.publish(array)

    def _on_joint_states(self, msg: JointState) -> None:
        """Estimate ``msg``, then the messages that queued meanwhile (at most DRAIN_LIMIT): they
        are taken here rather than through the executor, whose round per message (wait-set
        rebuild, task) costs more than the estimate, so a loaded node catches up instead of
        falling behind; timers and parameter services still run between bursts."""
        self._estimate(msg)
        handle = self.subscription.handle
        for _ in range(DRAIN_LIMIT):
            with handle:
                taken = handle.take_message(JointState, False)
            if taken is None:
                return
            self._estimate(taken[0])

    def _estimate(self, msg: JointState) -> None:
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
        self._ages.append(self.get_clock().now().nanoseconds * 1e-9 - stamp)


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_NAME, ObserverNode, argv)

if __name__ == "__main__":
    raise SystemExit(main())
