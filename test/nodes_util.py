"""Helpers of the node tests: subprocess nodes and an in-process feeder/collector."""

from __future__ import annotations

import time
from pathlib import Path

from adhesion_sensor.nodes.processes import executable, ros_env, start, stop  # noqa: F401

RELIABLE_OBSERVER = [
    "-p", "qos_overrides./joint_states.subscription.reliability:=reliable",
    "-p", "qos_overrides./joint_states.subscription.depth:=2000",
    "-p", "qos_overrides./adhesion/estimate.publisher.reliability:=reliable",
    "-p", "qos_overrides./adhesion/estimate.publisher.depth:=2000",
]


def answer(client, executor, request, timeout, resend):
    """Send ``request`` through ``client`` every ``resend`` s (once if None) until one is
    answered or ``timeout`` s pass; returns (response or None, seconds from the sending of the
    answered request to its answer)."""
    started = time.monotonic()
    sent = []
    while time.monotonic() - started < timeout:
        sent.append((client.call_async(request), time.monotonic()))
        until = started + timeout if resend is None else min(time.monotonic() + resend,
                                                              started + timeout)
        while time.monotonic() < until:
            executor.spin_once(timeout_sec=0.01)
            for future, at in sent:
                if future.done():
                    return future.result(), time.monotonic() - at
    return None, timeout


def call(node, executor, srv_type, name, request, timeout=5.0):
    """Call an idempotent service; the request is sent again after 1 s without an answer.
    ``wait_for_service`` leaves a race open: the server's response writer may not have matched
    this new client's reader yet, and then Fast DDS drops the response (rclpy logs "failed to send
    response (timeout)") and the client waits forever. Returns (response, seconds from the
    sending of the answered request to its answer)."""
    client = node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=15.0), f"{name} not offered"
    response, took = answer(client, executor, request, timeout, resend=1.0)
    assert response is not None, f"{name} did not answer within {timeout} s"
    node.destroy_client(client)
    return response, took


def wait_for_text(log: Path, text: str, proc, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text(errors="replace"):
            return
        assert proc.poll() is None, f"process ended: {log.read_text()[-3000:]}"
        time.sleep(0.05)
    raise AssertionError(f"'{text}' not in {log}: {log.read_text()[-3000:]}")


def start_observer(tmp_path: Path, params_file: Path, extra: list[str] = (), name="observer"):
    log = tmp_path / f"{name}.log"
    proc = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                  str(params_file), *RELIABLE_OBSERVER, *extra], log, ros_env())
    return proc, log


class Probe:
    """In-process node that sends JointState messages to the observer and collects its
    estimates and diagnostics (reliable QoS so nothing is lost on the way)."""

    def __init__(self, context):
        import rclpy
        from adhesion_msgs.msg import AdhesionEstimate
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.JointState = JointState
        qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
        self.node = rclpy.create_node("fault_probe", context=context)
        self.estimates, self.diagnostics = [], []
        self.pub = self.node.create_publisher(JointState, "joint_states", qos)
        self.node.create_subscription(AdhesionEstimate, "adhesion/estimate",
                                      self.estimates.append, qos)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append,
                                      10)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.sent = 0

    def wait_matched(self, timeout=30.0):
        deadline = time.monotonic() + timeout
        while (self.pub.get_subscription_count() == 0
               or self.node.count_publishers("adhesion/estimate") == 0):
            assert time.monotonic() < deadline, "observer did not match"
            self.executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)

    def send(self, stamp, names, position, effort):
        msg = self.JointState()
        ns = round(stamp * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        msg.name = list(names)
        msg.position = [float(x) for x in position]
        msg.effort = [float(x) for x in effort]
        self.pub.publish(msg)
        self.sent += 1
        if self.sent % 100 == 0:
            self.spin(0.0)

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while True:
            self.executor.spin_once(timeout_sec=0.01)
            if time.monotonic() >= end:
                return

    def wait_estimates(self, count, timeout=30.0):
        """Spin until ``count`` estimates have arrived."""
        deadline = time.monotonic() + timeout
        while len(self.estimates) < count and time.monotonic() < deadline:
            self.spin(0.01)
        assert len(self.estimates) >= count, f"{len(self.estimates)} of {count} estimates"

    def latest_diagnostics(self, timeout=15.0):
        """The first diagnostics that account for every message sent so far (so the node has
        settled all input, and the period they cover holds its last samples), once every
        estimate they count has arrived here; as {name: (level, message, values)}. After
        ``timeout`` s the latest diagnostics are returned as they are."""
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            self.spin(0.05)
            for array in self.diagnostics[seen:]:
                status = self._as_dict(array)
                values = status.get("/adhesion_observer: input", (0, "", {}))[2]
                if values.get("messages_received") == str(self.sent):
                    published = int(values["estimates_published"])
                    while len(self.estimates) < published and time.monotonic() < deadline:
                        self.spin(0.05)
                    return status
            seen = len(self.diagnostics)
        assert self.diagnostics, "no diagnostics published"
        return self._as_dict(self.diagnostics[-1])

    @staticmethod
    def _as_dict(array):
        return {st.name: (st.level, st.message, {kv.key: kv.value for kv in st.values})
                for st in array.status}

    def close(self):
        self.node.destroy_node()
