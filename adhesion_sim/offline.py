"""Offline path: run a scenario straight from the physics into a rosbag2 (no DDS)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from adhesion_sensor.io.bagio import (
    JOINT_STATE,
    JOINT_STATES_TOPIC,
    NAVSATFIX,
    PLANT_STATE,
    POSITION_TOPIC,
    TRUTH_TOPIC,
    BagWriter,
    joint_state_message,
    navsatfix_message,
    plant_state_message,
)
from adhesion_sim.scenario import Scenario
from adhesion_sim.simulation import Simulation


def write_scenario_bag(scenario: Scenario, path: str | Path, storage: str = "sqlite3",
                       truth: bool = True, command=None) -> int:
    """Simulate ``scenario`` and write /joint_states, /plant/truth (unless ``truth`` is false)
    and, with a route, /gnss/fix to a new bag directory at ``path`` (stamps and log times =
    scenario time). ``command`` closes the loop (``Simulation.run``). The bag is
    written beside the target and moved into place when complete. Returns the number of
    samples."""
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path}: already exists")
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    count = 0
    try:
        with BagWriter(staging / "bag", storage) as bag:
            for sample in Simulation(scenario).run(command):
                ns = round(sample.time * 1e9)
                bag.write(JOINT_STATES_TOPIC, JOINT_STATE,
                          joint_state_message(sample.time, scenario.joints, sample.motor_angle,
                                              sample.motor_torque), ns)
                if truth:
                    bag.write(TRUTH_TOPIC, PLANT_STATE,
                              plant_state_message(sample.time, scenario.joints, sample.truth),
                              ns)
                if sample.fix is not None:
                    bag.write(POSITION_TOPIC, NAVSATFIX,
                              navsatfix_message(sample.time, *sample.fix,
                                                scenario.route.noise), ns)
                count += 1
        (staging / "bag").rename(path)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return count
