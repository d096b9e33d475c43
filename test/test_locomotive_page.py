"""docs/locomotive.md walked as a user would, on a locomotive whose joint names, topic and
namespace differ from the shipped ones: the page's own commands (``ros2 run`` started as the
executable it runs), the simulator standing in for the drive."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest
from nodes_util import ros_env, start, stop, wait_for_text

pytestmark = pytest.mark.ros

PAGE = Path(__file__).parent.parent / "docs" / "locomotive.md"
JOINTS = ["bogie1_axle1", "bogie1_axle2", "bogie2_axle1", "bogie2_axle2"]
BIN = Path(sys.executable).parent


def page_commands() -> list[list[str]]:
    """The commands of the page's bash blocks, with ``.venv/bin/`` and ``ros2 run
    adhesion_sensor`` turned into this environment's executables."""
    blocks = re.findall(r"```bash\n(.*?)```", PAGE.read_text(), re.S)
    commands = []
    for block in blocks:
        for line in block.strip().splitlines():
            line = line.replace(".venv/bin/", f"{BIN}/")
            line = line.replace("ros2 run adhesion_sensor ", f"{BIN}/")
            commands.append(shlex.split(line))
    return commands


def drive(tmp_path: Path, name: str) -> subprocess.Popen:
    """The locomotive's drive: the plant in /loco7 publishing drive/joint_states for JOINTS,
    paced in real time, once a subscriber has matched."""
    scenario = tmp_path / "loco7.yaml"
    scenario.write_text(f"duration: 2.0\naxles: [{', '.join(JOINTS)}]\n"
                        "torque: {type: constant, value: 3000}\n")
    return start([str(BIN / "plant_node"), "--ros-args", "-r", "__ns:=/loco7", "-r",
                  "joint_states:=drive/joint_states", "-p", f"scenario:={scenario}",
                  "-p", "wait_for_subscribers:=1", "-p", "publish_clock:=false"],
                 tmp_path / f"{name}.log", ros_env())


def test_the_locomotive_page_runs_as_written(rclpy_context, tmp_path):
    params, record, calibrate, simulate, commission, replay, live = page_commands()
    assert [Path(c[0]).name for c in (params, record, calibrate, simulate, commission, replay,
                                      live)] == [
        "adhesion-params", "adhesion-record", "adhesion-calibrate", "adhesion-make-bags",
        "adhesion-calibrate", "adhesion-replay", "adhesion_observer"]
    run = subprocess.run(params, cwd=tmp_path, capture_output=True, text=True, env=ros_env())
    assert run.returncode == 0, run.stderr
    assert "/**:" in (tmp_path / "my_loco.yaml").read_text()

    recorder = start(record, tmp_path / "record.log", ros_env(), cwd=tmp_path)
    wait_for_text(tmp_path / "record.log", "recording", recorder)
    plant = drive(tmp_path, "plant1")
    try:
        assert recorder.wait(timeout=60) == 0
    finally:
        stop(plant)
        stop(recorder)

    # the recorded pull has no slip and no GNSS: the page says it keeps the values and why
    run = subprocess.run(calibrate, cwd=tmp_path, capture_output=True, text=True, env=ros_env())
    assert run.returncode == 2, run.stdout + run.stderr
    assert "nothing to calibrate from" in run.stderr and "no slip" in run.stderr \
        and "no GNSS topic /gnss/fix" in run.stderr
    assert not (tmp_path / "my_loco_calibrated.yaml").exists()

    # the simulator's commissioning run of the same vehicle: calibrated back to its values
    for command in (simulate, commission):
        run = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True,
                             env=ros_env())
        assert run.returncode == 0, run.stdout + run.stderr
    import yaml
    calibrated = yaml.safe_load((tmp_path / "my_loco_calibrated.yaml").read_text())
    values = calibrated["/**"]["ros__parameters"]
    assert values["joints"] == JOINTS
    assert all(abs(j / 40.0 - 1) < 0.05 for j in values["motor_inertia"]), values
    assert all(abs(r / 0.625 - 1) < 0.005 for r in values["wheel_radius"]), values

    run = subprocess.run(replay, cwd=tmp_path, capture_output=True, text=True, env=ros_env())
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1].startswith("report: ") \
        and "report.png" in run.stdout.strip().splitlines()[-1]
    report = json.loads((tmp_path / "out" / "loco7" / "report.json").read_text())
    assert report["joints"] == JOINTS and report["messages"] > 1500
    assert report["estimates_published"] >= report["messages"] - 5

    import rclpy
    from adhesion_msgs.msg import AdhesionEstimate
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import qos_profile_sensor_data

    node = rclpy.create_node("loco7_controller", context=rclpy_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    estimates, names = [], set()
    subscription = node.create_subscription(AdhesionEstimate, "/loco7/adhesion/estimate",
                                            estimates.append, qos_profile_sensor_data)
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda a: names.update(s.name for s in a.status), 10)
    observer = start(live, tmp_path / "observer.log", ros_env(), cwd=tmp_path)
    plant = None
    try:
        wait_for_text(tmp_path / "observer.log", "observing", observer)
        # the plant starts once the observer subscribes: match the estimates first, or the
        # first of them go nowhere (best effort)
        deadline = time.monotonic() + 30
        while subscription.get_publisher_count() == 0:
            assert time.monotonic() < deadline, "the observer's estimates did not match"
            executor.spin_once(timeout_sec=0.05)
        plant = drive(tmp_path, "plant2")
        deadline = time.monotonic() + 40
        while (len(estimates) < 1000 or f"/loco7/adhesion_observer: {JOINTS[0]}" not in names) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(estimates) >= 1000, (len(estimates), (tmp_path / "observer.log").read_text())
        assert list(estimates[-1].joint_names) == JOINTS
        assert f"/loco7/adhesion_observer: {JOINTS[0]}" in names
    finally:
        if plant is not None:
            stop(plant)
        assert stop(observer) == 0
        node.destroy_node()
