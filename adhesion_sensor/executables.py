"""Console entry points of the ROS 2 nodes. Each first routes SIGINT/SIGTERM to the stop
request (``stopping.install``), so a signal during start-up, while rclpy, numpy and numba are
imported (about a second), is only remembered; then it imports its node module and runs its
``main``, whose ``node_main.run_node`` ends quietly with exit 0 once it sees the request. This
module imports nothing heavy itself."""

from __future__ import annotations

from adhesion_sensor.stopping import install as _exit_quietly_on_signals


def observer() -> int:
    """``adhesion_observer``: the plain observer node."""
    _exit_quietly_on_signals()
    from adhesion_sensor.observer_node import main
    return main()


def managed_observer() -> int:
    """``adhesion_observer_managed``: the lifecycle (managed) observer node."""
    _exit_quietly_on_signals()
    from adhesion_sensor.observer_node import main_managed
    return main_managed()


def plant() -> int:
    """``plant_node``: the wheel-rail simulator."""
    _exit_quietly_on_signals()
    from adhesion_sim.plant_node import main
    return main()


def traction_controller() -> int:
    """``traction_controller``: the example re-adhesion controller."""
    _exit_quietly_on_signals()
    from adhesion_sensor.controller_node import main
    return main()
