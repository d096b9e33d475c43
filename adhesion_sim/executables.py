"""Console entry points of the simulator-side nodes (``adhesion_sensor.nodes.executables``
explains the start-up signal handling they share)."""

from __future__ import annotations

from adhesion_sensor.nodes.executables import run_entry


def plant() -> int:
    """``plant_node``: the wheel-rail simulator."""
    return run_entry("adhesion_sim.plant_node")


def traction_controller() -> int:
    """``traction_controller``: the example re-adhesion controller, driver demand from a
    scenario."""
    return run_entry("adhesion_sim.controller_node")
