"""Console entry points of the ROS 2 nodes. Each first makes a stop signal (SIGINT, SIGTERM)
during start-up, while rclpy and numba are imported (about a second), end the process quietly
with exit 0; then it imports its node module and runs its ``main``, whose
``node_main.run_node`` takes the signals over. This module imports nothing heavy itself."""

from __future__ import annotations

import signal


def _exit_quietly_on_signals() -> None:
    def leave(signum, frame):
        raise SystemExit(0)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, leave)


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
