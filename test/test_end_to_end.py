"""The README's main job: the live demo runs plant and observer as processes and reports."""

from __future__ import annotations

import json
import subprocess

import pytest

from adhesion_sensor.io.bagio import bag_topics
from adhesion_sensor.nodes.processes import executable, ros_env

pytestmark = pytest.mark.ros


def test_live_demo_runs_and_reports(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run([executable("adhesion-demo"), "--out", str(out)], env=ros_env(),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "LOCALHOST" in proc.stdout and "mu RMSE" in proc.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    m = metrics["axle_1_motor_joint"]
    counts = bag_topics(out / "live_bag")
    assert counts["/joint_states"] == counts["/adhesion/estimate"] == 5000, counts
    assert m["samples_scored"] > 4000
    assert m["mu_rmse"] < 0.003 and 0.0 <= m["flag_rise_delay"] <= 0.1
    assert (out / "demo.png").stat().st_size > 10_000
