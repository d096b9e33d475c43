"""Helpers of the node tests: subprocess nodes and an in-process feeder/collector."""

from __future__ import annotations

import time
from pathlib import Path

from adhesion_sensor.processes import executable, ros_env, start, stop  # noqa: F401

RELIABLE_OBSERVER = [
    "-p", "qos_overrides./joint_states.subscription.reliability:=reliable",
    "-p", "qos_overrides./joint_states.subscription.depth:=2000",
    "-p", "qos_overrides./adhesion/estimate.publisher.reliability:=reliable",
    "-p", "qos_overrides./adhesion/estimate.publisher.depth:=2000",
]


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
