"""Node-side figures of ``adhesion-benchmark performance``: the observer node over real DDS
(loopback) between a feeder and a sink process, its latency, CPU and memory; the floor node;
the plant node's speed."""

from __future__ import annotations

import json
import math
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from adhesion_sensor.core.parameters import config_path
from adhesion_sensor.io.bagio import joint_state_layout
from adhesion_sensor.io.message_lane import LANE_SWITCH
from adhesion_sensor.nodes.processes import executable, ros_env, start, stop


def _cpu_seconds(pid: int) -> float:
    fields_ = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields_[11]) + int(fields_[12])) / os.sysconf("SC_CLK_TCK")


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


INTERNALS = "ADHESION_RCLPY_INTERNALS"     # ``node_main.INTERNALS_SWITCH`` (no rclpy import)


def _qos(reliable: bool):
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE) if reliable \
        else qos_profile_sensor_data


def estimate_sink(seconds: float, reliable: bool) -> None:
    """A separate consumer of the estimates (as a traction controller is): for ``seconds``
    after its first estimate, counts them and prints JSON {received, p50_ms, p99_ms} of the
    delay input stamp -> estimate received."""
    import rclpy
    from adhesion_msgs.msg import AdhesionEstimate

    from adhesion_sensor.nodes.node_main import take_queued
    rclpy.init()
    node = rclpy.create_node("bench_estimate_sink")
    delays = []

    def on_estimate(raw: bytes) -> None:
        """Serialised messages (only the CDR header stamp is read), draining the queue."""
        while raw is not None:
            sec, nanosec = struct.unpack_from("<iI", raw, 4)
            delays.append(time.time() - sec - nanosec * 1e-9)
            raw = take_queued(sub)

    sub = node.create_subscription(AdhesionEstimate, "adhesion/estimate", on_estimate,
                                   _qos(reliable), raw=True)
    print("ready", flush=True)
    end = None
    while end is None or time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
        if end is None and delays:
            end = time.monotonic() + seconds
    lat = np.array(delays[len(delays) // 10:] or [np.nan]) * 1e3
    print(json.dumps({"received": len(delays), "p50_ms": float(np.percentile(lat, 50)),
                      "p99_ms": float(np.percentile(lat, 99))}), flush=True)


def relay_node() -> int:
    """The CPU floor of the node benchmark: a node on the observer's own wait loop
    (``node_main.serve_stream``) that takes each serialised JointState and publishes a fixed
    serialised 6-axle AdhesionEstimate carrying the input's stamp, and does nothing else: what
    rclpy and the DDS cost per message, without the observer's work. Stops on SIGINT/SIGTERM."""
    from adhesion_sensor.nodes import stopping
    stop = stopping.install()
    import rclpy
    from adhesion_msgs.msg import AdhesionEstimate
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from adhesion_sensor.nodes.node_main import serve_stream
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("adhesion_observer")
    msg = AdhesionEstimate(joint_names=[f"axle_{i + 1}_motor_joint" for i in range(6)],
                           peak=[False] * 6, valid=[True] * 6)
    for name in ("mu", "mu_dot", "load_torque", "load_torque_dot", "motor_speed"):
        setattr(msg, name, [0.1] * 6)
    fixed = serialize_message(msg)
    pub = node.create_publisher(AdhesionEstimate, "adhesion/estimate", qos_profile_sensor_data)

    def relay(raw: bytes) -> None:
        # the header stamp is bytes 4-12 of both messages (CDR encapsulation, sec, nanosec)
        pub.publish(fixed[:4] + raw[4:12] + fixed[12:])

    sub = node.create_subscription(JointState, "joint_states", relay, qos_profile_sensor_data,
                                   raw=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    serve_stream(executor, stop, node.context, lambda: sub, relay)
    executor.shutdown(timeout_sec=0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def node_run(rate: float, seconds: float, n_axles: int = 6, reliable: bool = False,
             sample_rss_every: float = 0.0, internals: bool = True, relay: bool = False,
             lane: bool = True, kind: str = "clean") -> dict:
    """Feed the observer node JointState at ``rate`` for ``seconds`` (wall-clock stamps) from
    this process (serialised messages, publishing only, sleeping between sends), with the
    estimates taken by a separate sink process; returns the node's own latency percentiles and
    input counts (from its /diagnostics), the sink's, the node's CPU share and RSS samples.
    ``internals`` false:
    the node uses rclpy's normal delivery (``node_main.INTERNALS_SWITCH``); ``lane`` false:
    every message takes the message path (``message_lane.LANE_SWITCH``). ``relay``: the
    ``relay_node`` in its place (best-effort QoS, no diagnostics). ``kind`` as the replay's
    recordings (``bench_replay.write_long_bag``): ``wrapped`` angles (the node with
    ``unwrap_period`` 2 pi) or ``faults`` (20 us stamp jitter, one message in 1,000 sent
    twice, one NaN effort in 2,000; "sent" counts every publication)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    env = ros_env()
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    tmp = Path(tempfile.mkdtemp())
    args = [executable("adhesion_observer"), "--ros-args", "--params-file",
            str(config_path("observer.yaml")), "-p", f"expected_rate:={rate}"]
    if kind == "wrapped":
        args += ["-p", f"unwrap_period:={2 * math.pi!r}"]
    if relay:
        args = [sys.executable, "-c", "from adhesion_sensor.tools.bench_node import "
                "relay_node; raise SystemExit(relay_node())", "--ros-args"]
    if reliable:
        args += ["-p", "qos_overrides./joint_states.subscription.reliability:=reliable",
                 "-p", "qos_overrides./joint_states.subscription.depth:=1000",
                 "-p", "qos_overrides./adhesion/estimate.publisher.reliability:=reliable",
                 "-p", "qos_overrides./adhesion/estimate.publisher.depth:=1000"]
    proc = start(args, tmp / "observer.log", {**env, INTERNALS: "1" if internals else "0",
                                              LANE_SWITCH: "1" if lane else "0"})
    sink = None
    try:
        sink = subprocess.Popen(
            [sys.executable, "-c", "from adhesion_sensor.tools.bench_node import "
             f"estimate_sink; estimate_sink({seconds + 1.0}, {reliable})"],
            stdout=subprocess.PIPE, text=True, env=env)
        assert sink.stdout.readline().strip() == "ready"
        context = rclpy.Context()
        rclpy.init(context=context)
        node = rclpy.create_node("bench_feeder", context=context)
        pub = node.create_publisher(JointState, "joint_states", _qos(reliable))
        diagnostics = []
        node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 30
        while (pub.get_subscription_count() == 0
               or node.count_publishers("adhesion/estimate") == 0
               or node.count_subscribers("adhesion/estimate") == 0) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(1.0)
        # serialised once, then only the stamp and the values change: the feeder's own cost
        # per message stays small beside the node's on the two shared cores
        template, offsets = joint_state_layout(
            tuple(f"axle_{i + 1}_motor_joint" for i in range(n_axles)))
        message = bytearray(template)
        values = f"<{n_axles}d"
        struct.pack_into(values, message, offsets["effort"], *([2000.0] * n_axles))
        cpu0, wall0 = _cpu_seconds(proc.pid), time.monotonic()
        rss = [(0.0, _rss_mb(proc.pid))]
        n = int(rate * seconds)
        sent = 0
        rng = np.random.default_rng(1)
        lateness = []
        start_t = time.monotonic()
        next_rss = sample_rss_every
        for k in range(n):
            target = start_t + k / rate
            wait = target - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            lateness.append(time.monotonic() - target)
            ns = time.time_ns()
            t = k / rate
            angles = [40.0 * t + 0.01 * i for i in range(n_axles)]
            if kind == "wrapped":
                angles = [(a + math.pi) % (2 * math.pi) - math.pi for a in angles]
            elif kind == "faults":
                ns += int(rng.uniform(-20e3, 20e3))
                struct.pack_into("<d", message, offsets["effort"],
                                 math.nan if (k + 1) % 2000 == 0 else 2000.0)
            struct.pack_into("<iI", message, 4, ns // 10 ** 9, ns % 10 ** 9)
            struct.pack_into(values, message, offsets["position"], *angles)
            for _ in range(2 if kind == "faults" and (k + 1) % 1000 == 0 else 1):
                pub.publish(bytes(message))
                sent += 1
            if sample_rss_every and t >= next_rss:
                rss.append((t, _rss_mb(proc.pid)))
                next_rss += sample_rss_every
        time.sleep(0.2)
        cpu = (_cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)
        rss.append((seconds, _rss_mb(proc.pid)))
        own = {}
        end = time.monotonic() + (0.0 if relay else 5.0)
        while time.monotonic() < end and not own.get("messages_received", 0) >= sent:
            executor.spin_once(timeout_sec=0.05)
            for status in (diagnostics[-1].status if diagnostics else []):
                if status.name.endswith("adhesion_observer: input"):
                    own = {kv.key: float(kv.value) for kv in status.values
                           if kv.key.startswith(("latency_p", "latency_max", "messages_",
                                                 "estimates_")) and kv.value != "n/a"}
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        sink_out = json.loads(sink.communicate(timeout=seconds + 60)[0].strip().splitlines()[-1])
    finally:
        stop(proc)
        if sink is not None and sink.poll() is None:
            sink.kill()
    shutil.rmtree(tmp, ignore_errors=True)
    return {"sent": sent, "node_received": int(own.get("messages_received", -1)),
            "received": sink_out["received"], "p50_ms": sink_out["p50_ms"],
            "p99_ms": sink_out["p99_ms"], "cpu_share": cpu, "rss": rss,
            "node_p50_ms": own.get("latency_p50_ms", np.nan),
            "node_p99_ms": own.get("latency_p99_ms", np.nan),
            "node_max_ms": own.get("latency_max_ms", np.nan),
            "send_late_p99_ms": float(np.percentile(lateness, 99)) * 1e3}


def plant_speed(scenario: str, truth_subscriber: bool, block_size: int = 64) -> float:
    """Real-time factor the plant node logs running ``scenario`` as fast as it can
    (``speed_factor:=0``), with or without a subscriber to plant/truth (its own process);
    ``block_size`` 1: one sample at a time (the path before block stepping)."""
    import re
    with tempfile.TemporaryDirectory() as tmp:
        env = ros_env()
        sink = None
        if truth_subscriber:
            sink = start([executable("adhesion-record"), tmp + "/truth", "--topics",
                          "/plant/truth", "--reliability", "reliable"], Path(tmp) / "rec.log",
                         env)
        log = Path(tmp) / "plant.log"
        plant = start([executable("plant_node"), "--ros-args", "-p", f"scenario:={scenario}",
                       "-p", "speed_factor:=0.0", "-p", "start_delay:=0.5", "-p",
                       f"block_size:={block_size}", "-p", "wait_for_subscribers:=0", "-p",
                       f"wait_for_truth_subscribers:={int(truth_subscriber)}"], log, env)
        plant.wait(timeout=300)
        if sink is not None:
            stop(sink)
        found = re.search(r"\(([0-9.]+)x real time\)", log.read_text())
        if found is None:
            raise RuntimeError(f"plant_node gave no real-time factor: {log.read_text()}")
        return float(found.group(1))
