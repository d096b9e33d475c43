"""Offline closed loop: simulator, sensor pipeline and traction law in one deterministic loop
(the controller's command reaches the plant one sample later, as over DDS)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adhesion_sensor.core.parameters import ObserverSettings
from adhesion_sensor.core.pipeline import AdhesionPipeline
from adhesion_sensor.core.traction_control import (
    ClosedLoopFigures,
    ControllerConfig,
    ReadhesionController,
    closed_loop_figures,
)
from adhesion_sim.scenario import Scenario
from adhesion_sim.simulation import Simulation


@dataclass
class LoopRun:
    """Truth and command histories of one run (arrays: samples x axles)."""

    time: np.ndarray
    mu: np.ndarray
    mu_max: np.ndarray
    creep_speed: np.ndarray
    slope: np.ndarray
    demand: np.ndarray
    command: np.ndarray
    peak: np.ndarray
    mu_per_torque: float        # R_g / (W g r) [1/(N m)]

    def figures(self, axle: int = 0) -> ClosedLoopFigures:
        return closed_loop_figures(self.time, self.mu[:, axle], self.mu_max[:, axle],
                                   self.creep_speed[:, axle], self.slope[:, axle],
                                   self.demand[:, axle] * self.mu_per_torque)


def run(scenario: Scenario, settings: ObserverSettings | None = None,
        controller: ControllerConfig | None = None) -> LoopRun:
    """Open loop (``controller`` None: the scenario's torque is applied) or closed loop (the
    scenario's torque is the driver's demand, the law commands the motors)."""
    sim = Simulation(scenario)
    pipeline = AdhesionPipeline(settings) if settings is not None else None
    law = ReadhesionController(controller, scenario.n_axles) if controller else None
    rows = []
    command = None
    period = 1.0 / scenario.publish_rate
    sim.skip_unpublished()
    while not sim.done:
        sample = sim.step(command)
        demand = sim.scenario_torque(sample.time)
        peak = np.zeros(scenario.n_axles, bool)
        if pipeline is not None:
            out = pipeline.process(sample.time, scenario.joints, sample.motor_angle,
                                   sample.motor_torque)
            if out is not None:
                idx = [scenario.joints.index(j) for j in out.joints]
                peak[idx] = out.output.peak
                valid = np.zeros(scenario.n_axles, bool)
                valid[idx] = out.output.valid
                if law is not None:
                    command = law.update(demand, peak, valid, period)
        t = sample.truth
        applied = t.motor_torque
        rows.append((sample.time, t.mu, t.mu_max, t.creep_speed, t.slope, demand, applied,
                     peak))
    cols = list(zip(*rows))
    return LoopRun(np.array(cols[0]), *(np.array(c) for c in cols[1:]),
                   mu_per_torque=scenario.vehicle.mu_per_load_torque)
