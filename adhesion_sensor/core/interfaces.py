"""Field values of the package's messages from the core's results (no ROS, no rosbags): the one
mapping that both the nodes (rclpy messages) and the bag tools (rosbags messages) fill from."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:   # annotations only
    from adhesion_sensor.core.estimator import AxleOutput

#: adhesion_msgs/AdhesionEstimate per-axle float64[] and bool[] fields.
ESTIMATE_FLOATS = ("mu", "mu_dot", "load_torque", "load_torque_dot", "motor_speed")
ESTIMATE_BOOLS = ("peak", "valid")
#: adhesion_msgs/PlantState per-axle float64[] fields, all attributes of ``PlantTruth``.
PLANT_STATE_ARRAYS = ("mu", "mu_dot", "load_torque", "load_torque_dot", "motor_torque",
                      "motor_angle", "motor_speed", "wheel_speed", "creep_speed", "slope",
                      "mu_max")


def estimate_fields(out: AxleOutput) -> dict[str, np.ndarray]:
    """adhesion_msgs/AdhesionEstimate fields (but header and joint_names) of an
    ``AxleOutput``: float64 arrays mu, mu_dot, load_torque, load_torque_dot, motor_speed and
    bool arrays peak, valid."""
    fields = {name: getattr(out.estimate, name) for name in ESTIMATE_FLOATS}
    fields.update({name: np.asarray(getattr(out, name), bool) for name in ESTIMATE_BOOLS})
    return fields


class TruthLike(Protocol):
    """What a PlantState is built from: the PLANT_STATE_ARRAYS fields (arrays over axles)
    plus these (``adhesion_sim.physics.PlantTruth`` is one; the sensor's layers never import
    the simulator)."""

    rail_condition: list[str]
    train_speed: float


def plant_state_fields(truth: TruthLike) -> dict:
    """adhesion_msgs/PlantState fields (but header and joint_names) of a ``TruthLike``."""
    fields = {name: np.asarray(getattr(truth, name), float) for name in PLANT_STATE_ARRAYS}
    fields["rail_condition"] = list(truth.rail_condition)
    fields["train_speed"] = float(truth.train_speed)
    return fields
