"""ROS 2 node ``traction_controller``: the example re-adhesion law on the sensor's estimates.

Subscribes ``adhesion/estimate`` and publishes ``plant/torque_command`` (sensor_msgs/JointState,
effort = motor torque command [N m] per joint) once per estimate. The driver's demand is the
torque profile of a scenario (parameter ``demand_scenario``) evaluated at the estimate's stamp,
or the constant ``demand`` [N m]. The law lives in ``adhesion_sensor.core.traction_control``.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
from adhesion_msgs.msg import AdhesionEstimate
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState

from adhesion_sensor.core.traction_control import ControllerConfig, ReadhesionController
from adhesion_sensor.nodes.node_main import NodeParam, declare, run_node, sensor_data_qos, usage
from adhesion_sim.scenario import ScenarioError, load_scenario

_DOCS = {
    "cut_fraction": "[-] share of the torque removed when the peak flag rises",
    "cut_rate": "[N m/s] how fast the command may fall",
    "descent_rate": "[N m/s] further fall of the limit while the flag stays up",
    "seek_rate": "[N m/s] rise of the limit after re-adhesion (peak seeking)",
    "rise_rate": "[N m/s] how fast the command may follow the demand up",
}

PARAMS = (
    *(NodeParam(f.name, float(f.default), _DOCS[f.name], 0.0,
                0.99 if f.name == "cut_fraction" else 1e7) for f in fields(ControllerConfig)),
    NodeParam("demand", 0.0, "[N m] constant driver demand (when demand_scenario is empty)",
              -1e7, 1e7),
    NodeParam("demand_scenario", "", "scenario whose torque profile is the driver's demand"),
)

HELP = usage("traction_controller", "The example re-adhesion controller: subscribes "
             "adhesion/estimate, publishes plant/torque_command\n(the driver's demand, cut "
             "while the peak flag is up). Parameters are read at start-up.", PARAMS,
             "ros2 run adhesion_sensor traction_controller --ros-args "
             "-p demand_scenario:=case1_dry_to_wet -p use_sim_time:=true")


class ControllerNode(Node):
    """Thin rclpy shell around ``ReadhesionController``."""

    def __init__(self):
        super().__init__("traction_controller")
        p = declare(self, PARAMS, read_only=True)
        self.config = ControllerConfig(**{f.name: p[f.name] for f in fields(ControllerConfig)})
        scenario = p["demand_scenario"]
        self.scenario = load_scenario(scenario) if scenario else None
        self.demand = p["demand"]
        self.law: ReadhesionController | None = None
        self.joints: list[str] = []
        self.last_stamp: float | None = None
        qos = QoSOverridingOptions.with_default_policies()
        self.publisher = self.create_publisher(JointState, "plant/torque_command", 10,
                                               qos_overriding_options=qos)
        self.create_subscription(AdhesionEstimate, "adhesion/estimate", self._on_estimate,
                                 sensor_data_qos(), qos_overriding_options=qos)
        self.get_logger().info(f"traction controller ready: {self.config}")

    def _demand(self, stamp: float, joints: list[str]) -> np.ndarray:
        if self.scenario is None:
            return np.full(len(joints), self.demand)
        return np.array([self.scenario.torque[self.scenario.joints.index(j)](stamp)
                         if j in self.scenario.joints else 0.0 for j in joints])

    def _on_estimate(self, msg: AdhesionEstimate) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        joints = list(msg.joint_names)
        if self.law is None or joints != self.joints:
            if self.law is not None:
                return  # a partial estimate (an axle's sample was rejected): hold
            self.joints = joints
            self.law = ReadhesionController(self.config, len(joints))
        dt = 0.0 if self.last_stamp is None else max(0.0, stamp - self.last_stamp)
        self.last_stamp = stamp
        command = self.law.update(self._demand(stamp, joints), np.array(msg.peak, bool),
                                  np.array(msg.valid, bool), dt)
        out = JointState()
        out.header.stamp = msg.header.stamp
        out.name = joints
        out.effort = command.tolist()
        self.publisher.publish(out)


def main(argv: list[str] | None = None) -> int:
    return run_node("traction_controller", ControllerNode, argv, (ValueError, ScenarioError),
                    help_text=HELP)

if __name__ == "__main__":
    raise SystemExit(main())
