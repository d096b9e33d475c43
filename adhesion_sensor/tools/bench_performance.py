"""``adhesion-benchmark performance``: core throughput, replay throughput and the whole replay
command, plant speed, node latency and CPU, highest input rate without drops, replay memory,
soak; writes results/performance.md."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from adhesion_sensor.core import kernels
from adhesion_sensor.core.estimator import AdhesionEstimator, warm_up
from adhesion_sensor.core.parameters import config_path
from adhesion_sensor.io.bagio import joint_state_layout
from adhesion_sensor.io.message_lane import LANE_SWITCH
from adhesion_sensor.nodes.processes import executable, ros_env, start, stop
from adhesion_sensor.tools.bench_common import machine, settings_for
from adhesion_sensor.tools.replay_run import replay


def core_throughput(n_axles: int, rate: float, seconds: float = 1.0) -> tuple[float, float]:
    """Axle-samples per second of AdhesionEstimator on synthetic data: (``step``, one call per
    sample as in the node; ``run``, blocks of 4096 samples as in the replay tool)."""
    n = int(seconds * rate)
    t = np.arange(n) / rate
    theta = np.outer(40.0 * t, np.ones(n_axles))
    torque = np.full((n, n_axles), 2000.0)
    dt = np.full((n, n_axles), 1.0 / rate)
    config = settings_for("smo").estimator
    est = AdhesionEstimator(config, n_axles, 1.0 / rate)
    est.step(theta[0], torque[0], dt[0])          # compile or load the kernels first
    t0 = time.perf_counter()
    for k in range(1, n):
        est.step(theta[k], torque[k], dt[k])
    per_sample = (n - 1) * n_axles / (time.perf_counter() - t0)
    est = AdhesionEstimator(config, n_axles, 1.0 / rate)
    est.run(theta[:1], torque[:1], dt[:1])
    t0 = time.perf_counter()
    for k in range(1, n, 4096):
        est.run(theta[k:k + 4096], torque[k:k + 4096], dt[k:k + 4096])
    return per_sample, (n - 1) * n_axles / (time.perf_counter() - t0)


#: Recording kinds of the replay benchmark: as drives record them, beside the clean case.
RECORDING_KINDS = ("clean", "wrapped", "faults")


def write_long_bag(path: Path, seconds: float, n_axles: int = 6, rate: float = 1000.0,
                   storage: str = "sqlite3", kind: str = "clean") -> int:
    """A synthetic JointState bag (constant-load axles) of ``seconds`` at ``rate``, written in
    blocks of bulk-encoded messages; returns the number of messages. ``kind``: ``clean``;
    ``wrapped``, the angles wrapped to [-pi, pi) as an absolute encoder reports them (replay
    with ``unwrap_period`` 2 pi); ``faults``, 20 us of stamp jitter, one message in 1,000
    sent twice and one NaN effort in 2,000."""
    from adhesion_sensor.io.bagio import (
        JOINT_STATE,
        JOINT_STATES_TOPIC,
        BagWriter,
        encode_joint_states,
    )
    names = [f"axle_{i + 1}_motor_joint" for i in range(n_axles)]
    n = int(seconds * rate)
    with BagWriter(path, storage) as bag:
        bag.open(JOINT_STATES_TOPIC, JOINT_STATE)
        rng = np.random.default_rng(1)
        written = 0
        for first in range(1, n + 1, 10_000):
            k = np.arange(first, min(first + 10_000, n + 1))
            t = k / rate
            angle = 40.0 * t[:, None] + 0.01 * np.arange(n_axles)
            effort = np.full((len(t), n_axles), 2000.0)
            if kind == "wrapped":
                angle = (angle + np.pi) % (2 * np.pi) - np.pi
            elif kind == "faults":
                t = t + rng.uniform(-20e-6, 20e-6, len(t))
                effort[k % 2000 == 0, 0] = np.nan
                again = np.flatnonzero(k % 1000 == 0)
                t, angle, effort = (np.insert(x, again, x[again], axis=0)
                                    for x in (t, angle, effort))
            stamps = np.round(t * 1e9).astype(np.int64)
            table = encode_joint_states(stamps, names, angle, effort)
            bag.write_block(JOINT_STATES_TOPIC, table.tobytes(), table.shape[1], stamps)
            written += len(stamps)
    return written


def rosbags_reader_rate(bag: Path) -> float:
    """Messages/s of rosbags' own reader alone on ``bag`` (raw bytes, no decoding): the
    issue's yardstick, whatever path the replay takes."""
    from adhesion_sensor.io.bagio import open_reader
    reader = open_reader(bag)
    try:
        t0 = time.perf_counter()
        n = sum(1 for _ in reader.messages())
        return n / (time.perf_counter() - t0)
    finally:
        reader.close()


def replay_throughput(bag: Path) -> tuple[float, ...]:
    """Messages/s of: rosbags' reader alone (raw bytes), the replay's reader alone (a plain
    sqlite3 bag straight from the file), decoding with rosbags, decoding with the fast
    decoder, the end-to-end replay (no output files)."""
    from adhesion_sensor.io.bagio import (
        JOINT_STATES_TOPIC,
        _messages,
        read_joint_states,
        read_topics,
    )
    rates = [rosbags_reader_rate(bag)]
    for reader in (lambda: _messages(bag, [JOINT_STATES_TOPIC], {JOINT_STATES_TOPIC: len}),
                   lambda: read_topics(bag, [JOINT_STATES_TOPIC]),
                   lambda: read_joint_states(bag, JOINT_STATES_TOPIC)):
        t0 = time.perf_counter()
        n = sum(1 for _ in reader())
        rates.append(n / (time.perf_counter() - t0))
    settings = settings_for("smo")
    warm_up(settings.estimator)           # numba's cache is loaded once per process
    result = replay(bag, settings, keep_outputs=False)
    return (*rates, result.messages / result.seconds)


def replay_command(bag: Path, reference: bool = False,
                   unwrap_period: float = 0.0) -> tuple[float, float]:
    """(wall [s], peak RSS [MB]) of the whole replay command on ``bag`` with its default
    outputs (CSV, estimate bag, report.json, report.png), as a separate process including its
    start-up, with config/observer.yaml (plus ``unwrap_period`` [rad] when given).
    ``reference``: the same outputs written message by message in one process (the path
    before the bulk outputs)."""
    with tempfile.TemporaryDirectory() as tmp:
        params, out = str(config_path("observer.yaml")), tmp + "/out"
        if unwrap_period:
            params = tmp + "/params.yaml"
            Path(params).write_text(config_path("observer.yaml").read_text()
                                    + f"    unwrap_period: {unwrap_period!r}\n")
        if reference:
            code = ("from adhesion_sensor.tools.replay import run_replay; "
                    f"run_replay({str(bag)!r}, {params!r}, {out!r}, background=False, "
                    "bulk_outputs=False)")
            args = [sys.executable, "-c", code]
        else:
            args = [executable("adhesion-replay"), str(bag), "--params-file", params,
                    "--out", out]
        # a fresh wrapper whose only child is the command reports the command's peak RSS
        wrapper = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, "
                   "stdout=subprocess.DEVNULL); "
                   "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", wrapper, *args], capture_output=True,
                              text=True, check=True)
        wall = time.perf_counter() - t0
        return wall, int(done.stdout.strip().splitlines()[-1]) / 1024.0


def replay_memory(bag: Path) -> float:
    """Peak RSS [MB] of a child process running the full replay tool on ``bag``."""
    with tempfile.TemporaryDirectory() as tmp:
        code = ("import resource, sys; from adhesion_sensor.tools.replay import main; "
                f"main([{str(bag)!r}, '--params-file', {str(config_path('observer.yaml'))!r}, "
                f"'--out', {tmp + '/out'!r}, '--no-plot']); "
                "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True)
        return int(out.stdout.strip().splitlines()[-1]) / 1024.0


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
             lane: bool = True) -> dict:
    """Feed the observer node JointState at ``rate`` for ``seconds`` (wall-clock stamps) from
    this process (serialised messages, publishing only, sleeping between sends), with the
    estimates taken by a separate sink process; returns the node's own latency percentiles and
    input counts (from its /diagnostics), the sink's, the node's CPU share and RSS samples.
    ``internals`` false:
    the node uses rclpy's normal delivery (``node_main.INTERNALS_SWITCH``); ``lane`` false:
    every message takes the message path (``message_lane.LANE_SWITCH``). ``relay``: the
    ``relay_node`` in its place (best-effort QoS, no diagnostics)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    env = ros_env()
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    tmp = Path(tempfile.mkdtemp())
    args = [executable("adhesion_observer"), "--ros-args", "--params-file",
            str(config_path("observer.yaml")), "-p", f"expected_rate:={rate}"]
    if relay:
        args = [sys.executable, "-c", "from adhesion_sensor.tools.bench_performance import "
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
            [sys.executable, "-c", "from adhesion_sensor.tools.bench_performance import "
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
            struct.pack_into("<iI", message, 4, ns // 10 ** 9, ns % 10 ** 9)
            struct.pack_into(values, message, offsets["position"],
                             *(40.0 * t + 0.01 * i for i in range(n_axles)))
            pub.publish(bytes(message))
            if sample_rss_every and t >= next_rss:
                rss.append((t, _rss_mb(proc.pid)))
                next_rss += sample_rss_every
        time.sleep(0.2)
        cpu = (_cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)
        rss.append((seconds, _rss_mb(proc.pid)))
        own = {}
        end = time.monotonic() + (0.0 if relay else 5.0)
        while time.monotonic() < end and not own.get("messages_received", 0) >= n:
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
    return {"sent": n, "node_received": int(own.get("messages_received", -1)),
            "received": sink_out["received"], "p50_ms": sink_out["p50_ms"],
            "p99_ms": sink_out["p99_ms"], "cpu_share": cpu, "rss": rss,
            "node_p50_ms": own.get("latency_p50_ms", np.nan),
            "node_p99_ms": own.get("latency_p99_ms", np.nan),
            "node_max_ms": own.get("latency_max_ms", np.nan),
            "send_late_p99_ms": float(np.percentile(lateness, 99)) * 1e3}


SECTIONS = ("core", "replay", "kinds", "memory", "plant", "node", "hold", "soak")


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
                       f"block_size:={block_size}", "-p",
                       f"wait_for_truth_subscribers:={int(truth_subscriber)}"], log, env)
        plant.wait(timeout=300)
        if sink is not None:
            stop(sink)
        found = re.search(r"\(([0-9.]+)x real time\)", log.read_text())
        if found is None:
            raise RuntimeError(f"plant_node gave no real-time factor: {log.read_text()}")
        return float(found.group(1))


def run_performance(out: Path, soak_seconds: float, hold_seconds: float,
                    memory_minutes: list[float], sections=SECTIONS, reliable: bool = False,
                    append: bool = False) -> None:
    lines = [] if append else [
        f"# Performance benchmark\n\n`adhesion-benchmark performance` on {machine()}, "
        f"{time.strftime('%Y-%m-%d')}.\n"]

    def say(text=""):
        print(text, flush=True)
        lines.append(text)

    if "core" in sections:
        say(f"## Core (AdhesionEstimator, numba kernels compiled: {kernels.COMPILED})\n")
        say("`step`: one call per sample (the node); `run`: blocks of 4096 samples (replay, "
            "sweeps). Target: >= 1,000,000 axle-samples/s for one axle.\n")
        say("| axles | input rate | step axle-samples/s | x real time | run axle-samples/s | "
            "x real time |")
        say("|---|---|---|---|---|---|")
        for n_axles in (1, 6):
            for rate in (1000.0, 20000.0):
                step, block = core_throughput(n_axles, rate, seconds=200000.0 / rate)
                say(f"| {n_axles} | {rate / 1000:.0f} kHz | {step:,.0f} | "
                    f"{step / n_axles / rate:.1f} | {block:,.0f} | {block / n_axles / rate:.0f} |")
    with tempfile.TemporaryDirectory() as tmp:
        if "replay" in sections:
            say("\n## Replay throughput (JointState messages/s)\n")
            bag = Path(tmp) / "bench"
            n = write_long_bag(bag, 60.0)
            rosbags_rate, reader, generic, fast, e2e = replay_throughput(bag)
            say(f"6 axles, {n} messages (sqlite3): rosbags' reader alone (raw bytes, no "
                f"decoding) {rosbags_rate:,.0f}/s; the replay's reader alone (straight from the "
                f"sqlite3 file) {reader:,.0f}/s; decoding one by one: rosbags deserialiser "
                f"{generic:,.0f}/s, fast CDR decoder {fast:,.0f}/s; end-to-end replay (read, "
                f"bulk decode, validate, estimate; no output files) {e2e:,.0f}/s. Target "
                f"500,000/s: {'met' if e2e >= 5e5 else 'missed'}; reading the bag takes "
                f"{100 * e2e / reader:.0f} % of the replay's time.")
            say("\n## Replay command, whole process with its default outputs\n")
            say("`adhesion-replay BAG --params-file config/observer.yaml --out DIR`: CSV, "
                "estimate bag (sqlite3), report.json, report.png, timed from process start to "
                "exit (imports included). *Reference*: the same outputs written message by "
                "message in one process (the path before the bulk outputs). Input bags: "
                "sqlite3 unless named. Target: >= 500,000 messages/s and >= 0.6x the rosbags "
                "reader on the same bag.\n")
            say("| bag | messages | rosbags' reader alone | command: wall, messages/s, x "
                "rosbags' reader, peak RSS | reference: wall, messages/s, peak RSS |")
            say("|---|---|---|---|---|")
            for label, seconds, axles, rate, storage in (
                    ("1 axle, 20 kHz, 30 s", 30.0, 1, 20000.0, "sqlite3"),
                    ("6 axles, 1 kHz, 100 s", 100.0, 6, 1000.0, "sqlite3"),
                    ("1 axle, 20 kHz, 30 s, mcap (Jazzy's default storage)", 30.0, 1, 20000.0,
                     "mcap")):
                cbag = Path(tmp) / f"cmd{axles}{storage}"
                n = write_long_bag(cbag, seconds, axles, rate, storage)
                reader = rosbags_reader_rate(cbag)
                wall, rss = replay_command(cbag)
                ref_wall, ref_rss = replay_command(cbag, reference=True)
                say(f"| {label} | {n:,} | {reader:,.0f}/s | {wall:.2f} s, {n / wall:,.0f}/s, "
                    f"{n / wall / reader:.2f}x, {rss:.0f} MB | {ref_wall:.2f} s, "
                    f"{n / ref_wall:,.0f}/s, {ref_rss:.0f} MB |")
                shutil.rmtree(cbag)
        if "kinds" in sections:
            say("\n## Replay command by recording kind (whole process, default outputs)\n")
            say("`adhesion-replay` on 6 axles, 1 kHz, 100 s (sqlite3): clean; the angles "
                "wrapped to [-pi, pi) (`unwrap_period: 2 pi`); 20 us stamp jitter, one message "
                "in 1,000 sent twice and one NaN effort in 2,000. Target: <= 1.25x the clean "
                "recording's wall time. Each command run three times, alternating; the "
                "median.\n")
            say("| recording | messages | wall (median of 3) | x clean |")
            say("|---|---|---|---|")
            walls = {}
            bags_by_kind = {}
            for kind in RECORDING_KINDS:
                kbag = Path(tmp) / f"kind_{kind}"
                bags_by_kind[kind] = (kbag, write_long_bag(kbag, 100.0, 6, 1000.0,
                                                           kind=kind))
            for _ in range(3):
                for kind, (kbag, _) in bags_by_kind.items():
                    period = 2 * np.pi if kind == "wrapped" else 0.0
                    walls.setdefault(kind, []).append(replay_command(kbag,
                                                                     unwrap_period=period)[0])
            for kind, (kbag, n) in bags_by_kind.items():
                wall = float(np.median(walls[kind]))
                say(f"| {kind} | {n:,} | {wall:.2f} s | "
                    f"{wall / float(np.median(walls['clean'])):.2f}x |")
                shutil.rmtree(kbag)
        if "memory" in sections:
            say("\n## Replay memory (streaming, full tool incl. CSV and estimate bag)\n")
            for minutes in memory_minutes:
                mbag = Path(tmp) / f"mem{minutes}"
                write_long_bag(mbag, 60.0 * minutes)
                say(f"- {minutes:g} min of 1 kHz x 6 axles: peak RSS "
                    f"{replay_memory(mbag):.0f} MB")
                shutil.rmtree(mbag)
    if "plant" in sections:
        say("\n## Plant node as fast as it can (`speed_factor:=0`, RK4 at 50 us, 1 kHz "
            "publishing; the node's logged real-time factor)\n")
        say("Target: >= 20x real time for six axles.\n")
        say("Blocks: the default (64 samples simulated per call, messages serialised in "
            "bulk); one at a time: `-p block_size:=1` (the path before blocks), same run.\n")
        say("| scenario | blocks, no plant/truth subscriber | blocks, a plant/truth subscriber "
            "(recorder) | one at a time, no subscriber | one at a time, recorder |")
        say("|---|---|---|---|---|")
        for scenario in ("case1_dry_to_wet", "six_axles"):
            say(f"| {scenario} | {plant_speed(scenario, False):.1f}x | "
                f"{plant_speed(scenario, True):.1f}x | {plant_speed(scenario, False, 1):.1f}x "
                f"| {plant_speed(scenario, True, 1):.1f}x |")
    qos = "reliable" if reliable else "default sensor-data (best effort)"
    if "node" in sections:
        say("\n## Observer node (real DDS, loopback; a feeder process publishes, a separate "
            "sink process subscribes to the estimates)\n")
        for path, internals, lane in (
                ("the compiled lane, waiting on the joint_states subscription alone (default)",
                 True, True),
                (f"the message path (decode, pipeline, encode in Python pieces; the path "
                 f"before the lane, {LANE_SWITCH}=0)", True, False),
                (f"rclpy's normal executor delivery ({INTERNALS}=0), the lane", False, True)):
            r = node_run(1000.0, 20.0, reliable=reliable, internals=internals, lane=lane)
            say(f"- {path}: 1 kHz x 6 axles, 20 s, {qos} QoS. Input stamp to estimate "
                f"published (the node's own figure on /diagnostics): p50 "
                f"{r['node_p50_ms']:.2f} ms, p99 {r['node_p99_ms']:.2f} ms, max "
                f"{r['node_max_ms']:.1f} ms; to estimate received by the sink: p50 "
                f"{r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms. Node CPU "
                f"{100 * r['cpu_share']:.1f} % of one core. {r['node_received']}/{r['sent']} "
                f"inputs taken by the node, {r['received']} estimates at the sink. (Targets: "
                f"p99 <= 1 ms, <= 15 %.) Feeder send lateness p99 "
                f"{r['send_late_p99_ms']:.2f} ms.")
        if not reliable:
            r = node_run(1000.0, 20.0, relay=True)
            say(f"- the floor: a node on the same wait loop that takes each JointState and "
                f"publishes a fixed pre-serialised estimate, nothing else "
                f"(`bench_performance.relay_node`), same feeder and sink: node CPU "
                f"{100 * r['cpu_share']:.1f} % of one core, p50 {r['p50_ms']:.2f} ms, p99 "
                f"{r['p99_ms']:.2f} ms at the sink, {r['received']}/{r['sent']} at the sink. "
                f"What rclpy and Fast DDS cost per message before any of the observer's work.")
    if "hold" in sections:
        say(f"\n## Highest input rate without a dropped sample ({hold_seconds:g} s each, "
            f"6 axles, {qos} QoS)\n")
        for rate in (1000.0, 2000.0, 3000.0, 5000.0):
            r = node_run(rate, hold_seconds, reliable=reliable)
            dropped = r["sent"] - r["received"]
            say(f"- {rate:.0f} Hz: {r['node_received']}/{r['sent']} inputs taken, "
                f"{r['received']} estimates at the sink ({dropped} dropped); p99 "
                f"{r['node_p99_ms']:.1f} ms in the node, {r['p99_ms']:.1f} ms at the sink; "
                f"node CPU {100 * r['cpu_share']:.0f} %")
            if dropped:
                break
    if soak_seconds and "soak" in sections:
        say(f"\n## Soak: {soak_seconds:g} s at 1 kHz x 6 axles\n")
        r = node_run(1000.0, soak_seconds, sample_rss_every=soak_seconds / 10)
        say(f"RSS (t s, MB): {', '.join(f'({t:.0f}, {m:.1f})' for t, m in r['rss'])}; "
            f"{r['node_received']}/{r['sent']} inputs taken by the node, {r['received']} "
            f"estimates at the sink; p99 {r['node_p99_ms']:.2f} ms in the node")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "performance.md"
    old = path.read_text() if append and path.exists() else ""
    path.write_text(old + "\n".join(lines) + "\n")
