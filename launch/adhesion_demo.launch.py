"""Plant + observer (+ traction controller) for full ROS 2 installs.

ros2 launch adhesion_sensor adhesion_demo.launch.py [scenario:=NAME] [closed_loop:=true]
    [managed:=true] [params_file:=PATH] [use_sim_time:=false] [profile:=production]
    [secure:=true keystore:=DIR]
(`ros2 launch adhesion_sensor adhesion_demo.launch.py --show-args` describes each argument.)
The launch ends, stopping every node, when the plant's scenario ends (exit code 0), or when any
node exits with a non-zero code: then the launch exits 1 with a one-line reason naming the
node and its code (e.g. a parameter file that does not exist, an unknown scenario).
secure:=true starts every node with its enclave of the keystore (``adhesion-keystore create
DIR``) under ROS_SECURITY_STRATEGY=Enforce; it needs a ROS 2 build with DDS-Security (the PyPI
wheels have none) and refuses, before any node starts, a missing keystore or enclave, and
managed:=true (this launch's own lifecycle client would have no enclave).
"""

import os

import lifecycle_msgs.msg
from ament_index_python.packages import get_package_share_directory
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.conditions import IfCondition, UnlessCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown, matches_action
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState

from adhesion_sensor.security import enclaves
from launch import LaunchDescription


class NodeExitError(RuntimeError):
    """A node of the launch exited with a non-zero code (the launch then exits 1)."""


def _on_exit(event, context, success=()):
    """Fail the launch when a node exits non-zero: an exception in an event handler ends
    ``ros2 launch`` with code 1, its message the one-line reason (launch's LaunchService).
    ``success``: the actions of a node's normal (code 0) exit before any shutdown. Exits
    forced by the launch's own shutdown (signals: negative codes) are not failures."""
    code = event.returncode
    if code == 0:
        return None if context.is_shutdown else list(success)
    if code < 0 and context.is_shutdown:
        return None
    raise NodeExitError(f"{event.process_name} exited with code {code}: see its output above")


def _fail_on_error(node, success=()):
    """The handler that ends the launch when ``node`` exits non-zero (``_on_exit``)."""
    return RegisterEventHandler(OnProcessExit(
        target_action=node,
        on_exit=lambda event, context: _on_exit(event, context, success)))


def _security(context):
    """With secure:=true, the ROS_SECURITY_* variables of every node, or the launch's failure
    naming what is missing; nothing otherwise."""
    def value(name):
        return LaunchConfiguration(name).perform(context)
    if value("secure") != "true":
        return None
    if value("managed") == "true":
        raise enclaves.KeystoreError("secure:=true with managed:=true: the launch's lifecycle "
                                     "client has no enclave; drive the managed observer from "
                                     f"the {enclaves.OPERATOR} enclave instead")
    needed = [enclaves.OBSERVER, enclaves.PLANT]
    if value("closed_loop") == "true":
        needed.append(enclaves.CONTROLLER)
    environment = enclaves.secure_environment(value("keystore"), needed)
    return [SetEnvironmentVariable(name, text) for name, text in environment.items()]


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("adhesion_sensor")
    scenario = LaunchConfiguration("scenario")
    params_file = LaunchConfiguration("params_file")
    use_sim_time = LaunchConfiguration("use_sim_time")
    closed_loop = LaunchConfiguration("closed_loop")
    managed = LaunchConfiguration("managed")
    torque_source = PythonExpression(["'command' if '", closed_loop, "' == 'true' else "
                                      "'scenario'"])
    lock_parameters = PythonExpression(["'", LaunchConfiguration("profile"),
                                        "' == 'production'"])
    observer_parameters = [params_file, {"use_sim_time": use_sim_time,
                                         "lock_parameters": lock_parameters}]
    observer = Node(package="adhesion_sensor", executable="adhesion_observer",
                    name="adhesion_observer", output="screen", parameters=observer_parameters,
                    ros_arguments=["--enclave", enclaves.OBSERVER],
                    condition=UnlessCondition(managed))
    managed_observer = LifecycleNode(
        package="adhesion_sensor", executable="adhesion_observer_managed",
        name="adhesion_observer", namespace="", output="screen",
        parameters=observer_parameters, ros_arguments=["--enclave", enclaves.OBSERVER],
        condition=IfCondition(managed))
    configure = EmitEvent(event=ChangeState(
        lifecycle_node_matcher=matches_action(managed_observer),
        transition_id=lifecycle_msgs.msg.Transition.TRANSITION_CONFIGURE),
        condition=IfCondition(managed))
    activate_when_configured = RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=managed_observer, goal_state="inactive",
        entities=[EmitEvent(event=ChangeState(
            lifecycle_node_matcher=matches_action(managed_observer),
            transition_id=lifecycle_msgs.msg.Transition.TRANSITION_ACTIVATE))]),
        condition=IfCondition(managed))
    # on wall time the plant stamps with wall time and publishes no /clock (else the
    # observer's latency would compare scenario stamps with the system clock)
    plant = Node(package="adhesion_sensor", executable="plant_node", name="adhesion_plant",
                 output="screen", ros_arguments=["--enclave", enclaves.PLANT],
                 parameters=[{"scenario": scenario,
                                               "torque_source": torque_source,
                                               "publish_clock": use_sim_time,
                                               "wait_for_subscribers": 1}])
    controller = Node(package="adhesion_sensor", executable="traction_controller",
                      name="traction_controller", output="screen",
                      condition=IfCondition(closed_loop),
                      ros_arguments=["--enclave", enclaves.CONTROLLER],
                      parameters=[{"demand_scenario": scenario, "use_sim_time": use_sim_time}])
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="case1_dry_to_wet", description=(
            "the plant's scenario: a shipped name (case1_dry_to_wet, wet_recovery, "
            "six_axles, ...) or a path to a scenario YAML")),
        DeclareLaunchArgument(
            "params_file", default_value=os.path.join(share, "config", "observer.yaml"),
            description="ROS 2 parameter YAML of the observer (its four physical parameters "
                        "must match the vehicle)"),
        DeclareLaunchArgument("use_sim_time", default_value="true", description=(
            "true: the nodes run on the plant's /clock (scenario time); false: wall time")),
        DeclareLaunchArgument("closed_loop", default_value="false", description=(
            "true: the traction controller commands the plant's torque and the scenario's "
            "torque becomes the driver's demand")),
        DeclareLaunchArgument("managed", default_value="false", description=(
            "true: the lifecycle observer (adhesion_observer_managed), configured and "
            "activated by this launch")),
        DeclareLaunchArgument(
            "profile", default_value="development", choices=["development", "production"],
            description="production: the observer refuses every runtime parameter change "
                        "(lock_parameters); development: ros2 param set tunes it live"),
        DeclareLaunchArgument("secure", default_value="false", choices=["true", "false"],
                              description="true: every node secured with its enclave of "
                                          "keystore:= (SROS2, Enforce)"),
        DeclareLaunchArgument("keystore", default_value="", description=(
            "the SROS2 keystore of secure:=true (adhesion-keystore create DIR)")),
        OpaqueFunction(function=_security),
        observer, managed_observer, configure, activate_when_configured, controller, plant,
        *(_fail_on_error(node) for node in (observer, managed_observer, controller)),
        _fail_on_error(plant, success=[
            LogInfo(msg="the plant's scenario ended: stopping every node"),
            EmitEvent(event=Shutdown(reason="the plant's scenario ended"))]),
    ])
