"""Console entry points of the ROS 2 nodes. Each first routes SIGINT/SIGTERM to the stop
request (``stopping.install``), so a signal during start-up, while rclpy, numpy and numba are
imported (about a second), is only remembered; then it imports its node module and runs its
``main``, whose ``node_main.run_node`` ends quietly with exit 0 once it sees the request. This
module imports nothing heavy itself."""

from __future__ import annotations

import importlib

from adhesion_sensor.nodes import stopping


def run_entry(module: str, function: str = "main") -> int:
    """Route stop signals to the stop request, then import ``module`` and run ``function``."""
    stopping.install()
    return getattr(importlib.import_module(module), function)()


def observer() -> int:
    """``adhesion_observer``: the plain observer node."""
    return run_entry("adhesion_sensor.nodes.observer_node")


def managed_observer() -> int:
    """``adhesion_observer_managed``: the lifecycle (managed) observer node."""
    return run_entry("adhesion_sensor.nodes.observer_node", "main_managed")
