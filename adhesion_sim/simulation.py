"""Scenario runner: the plant plus sensor models, sampled at the publish rate (pure numpy).

Both the live plant node and the offline bag writer step this class, so a live recording and
an offline one of the same scenario contain the same numbers.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from adhesion_sim.physics import Plant, PlantTruth, RailPatch, RailTrack
from adhesion_sim.route import Gnss
from adhesion_sim.scenario import Scenario, SensorModel


@dataclass
class Sample:
    """One published sample: measured encoder angle and motor torque, plus the ground truth."""

    index: int
    time: float                 # scenario time of the sample [s], also its stamp
    motor_angle: np.ndarray     # measured theta [rad]
    motor_torque: np.ndarray    # measured T_m [N m]
    truth: PlantTruth
    fix: tuple[float, float, float] | None = None   # GNSS (latitude, longitude, altitude)
    #                                                 when one is due (scenarios with a route)


class Sensors:
    """Encoder quantisation (floor to whole counts), Gaussian torque noise and a delay of whole
    publish periods."""

    def __init__(self, model: SensorModel, publish_rate: float, n_axles: int):
        self.quantum = 2.0 * np.pi / model.encoder_counts if model.encoder_counts else 0.0
        self.model = model
        self.rng = np.random.default_rng(model.seed)
        self.lag = round(model.delay * publish_rate)
        self.history: deque = deque(maxlen=self.lag + 1)
        self.n = n_axles
        self.jitter_limit = 0.4 / publish_rate

    def jitter(self) -> float:
        """Deviation [s] of the next sampling instant from its nominal time: clipped Gaussian
        (the stamps carry the true instants, so the intervals are irregular)."""
        if not self.model.stamp_jitter:
            return 0.0
        error = self.model.stamp_jitter * self.rng.standard_normal()
        return min(max(error, -self.jitter_limit), self.jitter_limit)

    def measure(self, angle: np.ndarray, torque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Measured (theta [rad], T_m [N m]) for the true values at this sample."""
        self.history.append((angle.copy(), np.array(torque, float)))
        angle, torque = self.history[0]
        if self.quantum:
            angle = np.floor(angle / self.quantum) * self.quantum
        sigma = self.model.torque_noise_rms + self.model.torque_noise_relative * np.abs(torque)
        if np.any(sigma > 0.0):
            torque = torque + sigma * self.rng.standard_normal(self.n)
        return angle, torque


class Simulation:
    """Runs a scenario sample by sample; torque from the scenario or from a command."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        track = RailTrack(scenario.adhesion_model, scenario.rail_initial, scenario.n_axles,
                          scenario.blend_length)
        index = {name: i for i, name in enumerate(scenario.joints)}
        self._timed: list = []
        for change in scenario.rail_changes:
            axles = None if change.axles is None else tuple(index[a] for a in change.axles)
            if change.at_position is not None:
                track.add(RailPatch(change.at_position, change.condition, axles))
            else:
                self._timed.append((change.at_time, change.condition, axles))
        self._timed.sort(key=lambda c: c[0])
        self.plant = Plant(scenario.vehicle, track, scenario.initial_speed,
                           scenario.integration_step, scenario.gradient)
        self.sensors = Sensors(scenario.sensors, scenario.publish_rate, scenario.n_axles)
        self.period = 1.0 / scenario.publish_rate
        self.index = 0
        self.n_samples = round(scenario.duration * scenario.publish_rate)
        self._torque = self.scenario_torque(0.0)
        self.gnss = Gnss(scenario.route) if scenario.route else None

    def scenario_torque(self, t: float) -> np.ndarray:
        """Scenario motor torque of every axle at time t [N m]."""
        return np.array([profile(t) for profile in self.scenario.torque])

    @property
    def done(self) -> bool:
        return self.index >= self.n_samples

    def step(self, torque_command: np.ndarray | None = None) -> Sample:
        """Advance one publish period and sample. With ``torque_command`` the motors hold that
        torque over the period (closed loop); otherwise they follow the scenario profile."""
        t0 = self.plant.time
        t1 = (self.index + 1) * self.period + self.sensors.jitter()
        start = self._torque
        end = self.scenario_torque(t1) if torque_command is None else np.asarray(
            torque_command, float)
        if torque_command is not None:
            start = end
        rate = (end - start) / (t1 - t0)
        for at_time, condition, axles in list(self._timed):
            if at_time > t1:
                break
            if at_time > self.plant.time:
                self.plant.advance(at_time, start + rate * (self.plant.time - t0),
                                   start + rate * (at_time - t0))
            lead = 0 if axles is None else min(axles)
            self.plant.lay_patch(RailPatch(float(self.plant.axle_positions()[lead]), condition,
                                           axles))
            self._timed.pop(0)
        self.plant.advance(t1, start + rate * (self.plant.time - t0), end)
        self._torque = end
        self.index += 1
        truth = self.plant.truth()
        angle, torque = self.sensors.measure(truth.motor_angle, truth.motor_torque)
        fix = self.gnss.fix(t1, self.plant.position) if self.gnss else None
        return Sample(self.index, t1, angle, torque, truth, fix)

    def skip_unpublished(self) -> None:
        """Simulate, open loop, the samples before the scenario's ``publish_from`` (the sensor
        is switched on while the axle already runs)."""
        while not self.done and (self.index + 1) * self.period < self.scenario.publish_from \
                - 1e-12:
            self.step()

    def run(self, command=None) -> Iterator[Sample]:
        """Every published sample of the scenario: open loop, or with ``command(simulation,
        previous sample or None)`` giving the torque [N m] to hold over each next period."""
        self.skip_unpublished()
        previous = None
        while not self.done:
            previous = self.step(None if command is None else command(self, previous))
            yield previous
