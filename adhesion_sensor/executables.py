"""Console entry points of the ROS 2 nodes. Each first routes SIGINT/SIGTERM to the stop
request (``stopping.install``), so a signal during start-up, while rclpy, numpy and numba are
imported (about a second), is only remembered; then it imports its node module and runs its
``main``, whose ``node_main.run_node`` ends quietly with exit 0 once it sees the request. This
module imports nothing heavy itself."""

from __future__ import annotations

import importlib

from adhesion_sensor import stopping


def _run(module: str, function: str = "main") -> int:
    stopping.install()
    return getattr(importlib.import_module(module), function)()


def observer() -> int:
    """``adhesion_observer``: the plain observer node."""
    return _run("adhesion_sensor.observer_node")


def managed_observer() -> int:
    """``adhesion_observer_managed``: the lifecycle (managed) observer node."""
    return _run("adhesion_sensor.observer_node", "main_managed")


def plant() -> int:
    """``plant_node``: the wheel-rail simulator."""
    return _run("adhesion_sim.plant_node")


def traction_controller() -> int:
    """``traction_controller``: the example re-adhesion controller."""
    return _run("adhesion_sensor.controller_node")
