"""Replay-side figures of ``adhesion-benchmark performance``: the estimators' throughput,
synthetic recordings of each kind, the replay's reader and pipeline, the whole replay command
and its memory."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from adhesion_sensor.core.estimator import AdhesionEstimator, warm_up
from adhesion_sensor.core.parameters import config_path
from adhesion_sensor.nodes.processes import executable
from adhesion_sensor.tools.bench_common import settings_for
from adhesion_sensor.tools.replay_run import replay


def core_throughput(n_axles: int, rate: float, seconds: float = 1.0,
                    estimator: str = "smo") -> tuple[float, float]:
    """Axle-samples per second of AdhesionEstimator (with ``estimator``) on synthetic data:
    (``step``, one call per sample as in the node; ``run``, blocks of 4096 samples as in the
    replay tool)."""
    n = int(seconds * rate)
    t = np.arange(n) / rate
    theta = np.outer(40.0 * t, np.ones(n_axles))
    torque = np.full((n, n_axles), 2000.0)
    dt = np.full((n, n_axles), 1.0 / rate)
    config = settings_for(estimator).estimator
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


def rosbags_read_command(bag: Path) -> float:
    """Wall time [s] of a fresh process that reads every message of ``bag`` with rosbags (raw
    bytes, no decoding; start-up and imports included): the yardstick of the whole replay
    command."""
    code = ("import sys; from pathlib import Path; from rosbags.highlevel import AnyReader\n"
            "with AnyReader([Path(sys.argv[1])]) as reader:\n"
            "    print(sum(1 for _ in reader.messages()))")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, str(bag)], check=True, capture_output=True)
    return time.perf_counter() - t0


def estimate_only_command(messages: int, rate: float) -> float:
    """Wall time [s] of a fresh process that does only what no replay can skip: start-up,
    imports, the kernels from numba's cache and the estimator over ``messages`` samples of
    one axle at ``rate`` [Hz] held in memory (config/observer.yaml; no bag read, nothing
    written): the floor under the whole replay command."""
    code = ("import sys, numpy as np\n"
            "from adhesion_sensor.core.parameters import load_params_file, settings_from\n"
            "from adhesion_sensor.core.pipeline import AdhesionPipeline\n"
            "n, rate = int(sys.argv[2]), float(sys.argv[3])\n"
            "pipeline = AdhesionPipeline(settings_from(load_params_file(sys.argv[1])))\n"
            "t = np.arange(1, n + 1) / rate\n"
            "angle, effort = 40.0 * t[:, None], np.full((n, 1), 2000.0)\n"
            "names = ['axle_1_motor_joint']\n"
            "pipeline.process(t[0], names, angle[0], effort[0])\n"
            "for a in range(1, n, 8192):\n"
            "    pipeline.process_block(t[a:a + 8192], names, angle[a:a + 8192], "
            "effort[a:a + 8192])\n")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, str(config_path("observer.yaml")),
                    str(messages), str(rate)], check=True, capture_output=True)
    return time.perf_counter() - t0


def replay_throughput(bag: Path) -> tuple[float, ...]:
    """Messages/s of: rosbags' reader alone (raw bytes), the replay's reader alone (a plain
    sqlite3 bag straight from the file), decoding with rosbags, decoding with the fast
    decoder, the end-to-end replay (no output files)."""
    from adhesion_sensor.io.bagio import JOINT_STATES_TOPIC, read_joint_states, read_topics
    from adhesion_sensor.io.bagio.reading import _messages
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
