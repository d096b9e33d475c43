"""``adhesion-benchmark performance``: core and estimator throughput, replay throughput and
the whole replay command by recording kind, plant speed, node latency and CPU, highest input
rate without drops, replay memory, soak; writes results/performance.md (the figures from
``bench_replay`` and ``bench_node``)."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from adhesion_sensor.core import kernels
from adhesion_sensor.core.estimator import ESTIMATOR_NAMES
from adhesion_sensor.io.message_lane import LANE_SWITCH
from adhesion_sensor.tools.bench_common import machine
from adhesion_sensor.tools.bench_node import INTERNALS, node_run, plant_speed
from adhesion_sensor.tools.bench_replay import (
    RECORDING_KINDS,
    core_throughput,
    estimate_only_command,
    replay_command,
    replay_memory,
    replay_throughput,
    rosbags_read_command,
    rosbags_reader_rate,
    write_long_bag,
)

SECTIONS = ("core", "estimators", "replay", "reader", "kinds", "memory", "plant", "node", "hold",
            "soak")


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
    if "estimators" in sections:
        say("\n## Every estimator (AdhesionEstimator, the same compiled loop)\n")
        say("The estimator, its encoder-matched twin, the blend and the peak flag, as "
            "`AdhesionEstimator.run` runs them; 1 kHz, 50,000 samples; the best of three "
            "runs (this VM's neighbours slow single runs by up to half). Target: >= "
            "1,000,000 axle-samples/s in blocks for each.\n")
        say("| estimator | axles | step axle-samples/s | run axle-samples/s |")
        say("|---|---|---|---|")
        for name in ESTIMATOR_NAMES:
            for n_axles in (1, 6):
                step, block = np.max([core_throughput(n_axles, 1000.0, 50.0, estimator=name)
                                      for _ in range(3)], axis=0)
                say(f"| {name} | {n_axles} | {step:,.0f} | {block:,.0f} |")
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
        if "reader" in sections:
            say("\n## Replay command against reading the bag with rosbags (whole processes)\n")
            say("1 axle, 20 kHz, 30 s (600,000 messages, sqlite3): `adhesion-replay` with its "
                "default outputs against a process that reads every message with rosbags (raw "
                "bytes), both from process start to exit; three runs each, alternating; the "
                "medians. Target: <= 2x.\n")
            rbag = Path(tmp) / "reader"
            n = write_long_bag(rbag, 30.0, 1, 20000.0)
            reads, commands, floors = [], [], []
            for _ in range(3):
                reads.append(rosbags_read_command(rbag))
                commands.append(replay_command(rbag)[0])
                floors.append(estimate_only_command(n, 20000.0))
            read, command, floor = (float(np.median(x)) for x in (reads, commands, floors))
            say(f"{n:,} messages: rosbags read {read:.2f} s, replay command {command:.2f} s: "
                f"{command / read:.2f}x.")
            say(f"\nThe floor under it: a process that only starts, imports, loads the kernels "
                f"from numba's cache and estimates the same {n:,} samples from memory (no bag "
                f"read, nothing written) takes {floor:.2f} s, {floor / read:.2f}x the rosbags "
                f"read, leaving {max(2.0 * read - floor, 0.0):.2f} s of the 2x budget for "
                f"reading, decoding and every output.")
            shutil.rmtree(rbag)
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
        node_against_floor(say, reliable, qos)
        for path, internals, lane in (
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


#: rounds of the node's CPU comparison against its floor (one run of each kind per round)
NODE_ROUNDS = 3
NODE_KINDS = {
    "clean": "the compiled lane, waiting on the joint_states subscription alone (default)",
    "wrapped": "the compiled lane, an encoder wrapped to [-pi, pi) (`unwrap_period` 2 pi)",
    "faults": "the compiled lane, 20 us stamp jitter, one message in 1,000 sent twice, one "
              "NaN effort in 2,000",
    "floor": "the floor: a node on the same wait loop that takes each JointState and "
             "publishes a fixed pre-serialised estimate, nothing else "
             "(`bench_node.relay_node`), same feeder and sink; what rclpy and Fast DDS cost "
             "per message before any of the observer's work",
}


def node_against_floor(say, reliable: bool, qos: str) -> None:
    """The node at 1 kHz x 6 axles on each recording kind and its floor (issue #27's bar:
    CPU <= the floor + 3 points), NODE_ROUNDS runs of each, alternating so that the VM's
    drift falls on every kind alike; each kind's median run reported. The floor (best-effort
    QoS only) and the bar are left out with ``reliable``."""
    kinds = [k for k in NODE_KINDS if k != "floor" or not reliable]
    runs: dict[str, list[dict]] = {k: [] for k in kinds}
    for _ in range(NODE_ROUNDS):
        for kind in kinds:
            runs[kind].append(node_run(1000.0, 20.0, reliable=reliable, relay=kind == "floor",
                                       kind="clean" if kind == "floor" else kind))
    cpu = {}
    for kind in kinds:
        ordered = sorted(runs[kind], key=lambda r: r["cpu_share"])
        r = ordered[len(ordered) // 2]
        cpu[kind] = 100 * r["cpu_share"]
        shares = ", ".join(f"{100 * x['cpu_share']:.1f}" for x in runs[kind])
        inside = "" if kind == "floor" else (
            f"p50 {r['node_p50_ms']:.2f} ms, p99 {r['node_p99_ms']:.2f} ms, max "
            f"{r['node_max_ms']:.1f} ms in the node (input stamp to estimate published); "
            f"{r['node_received']}/{r['sent']} inputs taken by the node; ")
        say(f"- {NODE_KINDS[kind]}: 1 kHz x 6 axles, 20 s, {qos} QoS. Node CPU "
            f"{cpu[kind]:.1f} % of one core (median of {NODE_ROUNDS} runs: {shares} %); "
            f"{inside}p50 {r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms at the sink, "
            f"{r['received']} estimates at the sink. Feeder send lateness p99 "
            f"{r['send_late_p99_ms']:.2f} ms.")
    if "floor" in cpu:
        above = ", ".join(f"{kind} +{cpu[kind] - cpu['floor']:.1f}" for kind in kinds
                          if kind != "floor")
        say(f"\nAbove the floor (issue #27's bar: <= 3 points; medians of {NODE_ROUNDS} "
            f"alternating runs): {above} points.\n")
