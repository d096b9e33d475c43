"""Plant + observer (+ traction controller) for full ROS 2 installs.

ros2 launch adhesion_sensor adhesion_demo.launch.py [scenario:=NAME] [closed_loop:=true]
Arguments: scenario (shipped name or YAML path), params_file (observer parameters),
use_sim_time (true: the plant's /clock is the time source), closed_loop (true: the traction
controller commands the plant's torque, the scenario's torque becomes the driver's demand).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("adhesion_sensor")
    scenario = LaunchConfiguration("scenario")
    params_file = LaunchConfiguration("params_file")
    use_sim_time = LaunchConfiguration("use_sim_time")
    closed_loop = LaunchConfiguration("closed_loop")
    torque_source = PythonExpression(["'command' if '", closed_loop, "' == 'true' else "
                                      "'scenario'"])
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="case1_dry_to_wet"),
        DeclareLaunchArgument("params_file",
                              default_value=os.path.join(share, "config", "observer.yaml")),
        DeclareLaunchArgument("use_sim_time", default_value="true"),
        DeclareLaunchArgument("closed_loop", default_value="false"),
        Node(package="adhesion_sensor", executable="adhesion_observer",
             name="adhesion_observer", output="screen",
             parameters=[params_file, {"use_sim_time": use_sim_time}]),
        Node(package="adhesion_sensor", executable="traction_controller",
             name="traction_controller", output="screen", condition=IfCondition(closed_loop),
             parameters=[{"demand_scenario": scenario, "use_sim_time": use_sim_time}]),
        Node(package="adhesion_sensor", executable="plant_node", name="adhesion_plant",
             output="screen", parameters=[{"scenario": scenario,
                                           "torque_source": torque_source,
                                           "wait_for_subscribers": 1}]),
    ])
