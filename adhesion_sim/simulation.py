"""Scenario runner: the plant plus sensor models, sampled at the publish rate (pure numpy).

Both the live plant node and the offline bag writer step this class, so a live recording and
an offline one of the same scenario contain the same numbers.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from adhesion_sensor.core.interfaces import PLANT_STATE_ARRAYS
from adhesion_sim.adhesion_curves import BlendedCurve
from adhesion_sim.physics import Plant, PlantTruth, RailPatch, RailTrack
from adhesion_sim.route import Gnss
from adhesion_sim.scenario import Scenario
from adhesion_sim.scenario_sections import SensorModel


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


@dataclass
class SampleBlock:
    """Consecutive published samples as arrays (m samples, n axles): what ``Sample`` holds,
    the ground truth as ``PlantTruth``'s fields (arrays (m, n); 'time', 'train_speed' (m,))."""

    index: np.ndarray           # (m,) sample numbers
    time: np.ndarray            # (m,) [s]
    motor_angle: np.ndarray     # measured theta [rad]
    motor_torque: np.ndarray    # measured T_m [N m]
    truth: dict[str, np.ndarray]
    rail_condition: list[list[str]]
    fixes: list[tuple[float, float, float] | None]

    def __len__(self) -> int:
        return len(self.index)

    def samples(self) -> Iterator[Sample]:
        """The samples one by one, as ``Simulation.step`` returns them."""
        arrays = [name for name in self.truth if name not in ("time", "train_speed")]
        for k in range(len(self)):
            truth = PlantTruth(time=float(self.truth["time"][k]),
                               train_speed=float(self.truth["train_speed"][k]),
                               rail_condition=self.rail_condition[k],
                               **{name: self.truth[name][k] for name in arrays})
            yield Sample(int(self.index[k]), float(self.time[k]), self.motor_angle[k],
                         self.motor_torque[k], truth, self.fixes[k])

    @classmethod
    def of(cls, samples: list[Sample]) -> SampleBlock:
        """A block of samples from ``step``."""
        truths = [s.truth for s in samples]
        arrays = {name: np.array([getattr(t, name) for t in truths])
                  for name in PLANT_STATE_ARRAYS}
        arrays["time"] = np.array([t.time for t in truths])
        arrays["train_speed"] = np.array([t.train_speed for t in truths])
        return cls(np.array([s.index for s in samples]), np.array([s.time for s in samples]),
                   np.array([s.motor_angle for s in samples]),
                   np.array([s.motor_torque for s in samples]), arrays,
                   [t.rail_condition for t in truths], [s.fix for s in samples])

    @classmethod
    def join(cls, blocks: list[SampleBlock]) -> SampleBlock:
        """Consecutive blocks as one."""
        if len(blocks) == 1:
            return blocks[0]
        return cls(*(np.concatenate([getattr(b, f) for b in blocks])
                     for f in ("index", "time", "motor_angle", "motor_torque")),
                   {k: np.concatenate([b.truth[k] for b in blocks]) for k in blocks[0].truth},
                   [c for b in blocks for c in b.rail_condition],
                   [f for b in blocks for f in b.fixes])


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

    def jitters(self, draws: np.ndarray) -> np.ndarray:
        """``jitter`` for standard normal ``draws`` (drawn by the caller in stream order)."""
        return np.minimum(np.maximum(self.model.stamp_jitter * draws, -self.jitter_limit),
                          self.jitter_limit)

    def measure_block(self, angle: np.ndarray, torque: np.ndarray,
                      noise: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``measure`` for m consecutive samples (arrays (m, n)) with the same numbers; the
        torque noise's standard normal draws (one row per sample that gets noise) are taken from
        the generator unless given in ``noise``."""
        samples = list(zip(angle, torque))
        delayed = self.delayed(samples)
        self.history.extend(samples)
        angle = np.array([a for a, _ in delayed])
        torque = np.array([t for _, t in delayed])
        if self.quantum:
            angle = np.floor(angle / self.quantum) * self.quantum
        sigma = self.model.torque_noise_rms + self.model.torque_noise_relative * np.abs(torque)
        noisy = np.any(sigma > 0.0, axis=1)
        if noisy.any():
            if noise is None:
                noise = self.rng.standard_normal((int(noisy.sum()), self.n))
            torque[noisy] = torque[noisy] + sigma[noisy] * noise
        return angle, torque

    def delayed(self, samples: list) -> list:
        """What each of these next samples (after those in the history) measures: the sample
        ``lag`` periods before it (the oldest kept for the first ones)."""
        past = [*self.history, *samples]
        first = len(self.history)
        return [past[max(0, first + j - self.lag)] for j in range(len(samples))]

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


#: [N m] a measured torque this far from zero is one whose relative noise is certainly drawn
#: (``Simulation.step_block``): far beyond the rounding of the integrated torque.
TORQUE_ZERO_MARGIN = 1e-3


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
        return self._sampled(t1, end)

    def _sampled(self, t1: float, end: np.ndarray) -> Sample:
        """The sample of the period just integrated to t1 [s], the torque having reached
        ``end``: truth, sensors, GNSS."""
        self._torque = end
        self.index += 1
        truth = self.plant.truth()
        angle, torque = self.sensors.measure(truth.motor_angle, truth.motor_torque)
        fix = self.gnss.fix(t1, self.plant.position) if self.gnss else None
        return Sample(self.index, t1, angle, torque, truth, fix)

    def step_block(self, max_samples: int = 256) -> SampleBlock:
        """Up to ``max_samples`` open-loop ``step`` calls at once, with the same numbers: the
        periods go through one compiled call (``Plant.advance_periods``) and the sensors as
        arrays. The block ends where the per-sample path decides (a timed rail change due, a
        rail patch reached). With stamp jitter and torque noise relative to |T_m| only, whether
        a sample draws noise depends on its measured torque, and the jitter draws interleave
        with the noise draws: the block assumes every sample draws noise and is taken only if
        each sample's measured (delayed) torque is clearly away from zero on some axle
        (``TORQUE_ZERO_MARGIN``), else one single step."""
        k = min(max_samples, self.n_samples - self.index)
        sensors, model, n = self.sensors, self.sensors.model, self.scenario.n_axles
        jitter = bool(model.stamp_jitter)
        noise_always = model.torque_noise_rms > 0.0
        noise_never = not noise_always and not model.torque_noise_relative
        relative_only = not (noise_always or noise_never)
        # jitter and relative noise: every sample assumed to draw noise (checked below)
        noise_drawn = noise_always or (jitter and relative_only)
        if k < 2:
            return SampleBlock.of([self.step()])
        per_sample = (1 + n * noise_drawn) if jitter else 0     # draws per sample, in order
        saved = sensors.rng.bit_generator.state
        t1 = np.arange(self.index + 1, self.index + k + 1) * self.period
        if jitter:
            t1 = t1 + sensors.jitters(sensors.rng.standard_normal((k, per_sample))[:, 0])
        if self._timed:
            t1 = t1[:int(np.count_nonzero(t1 < self._timed[0][0]))]
        ends = np.column_stack([np.interp(t1, p.times, p.values) for p in self.scenario.torque])
        if len(t1) == 0 or (jitter and relative_only
                            and not self._measured_torque_clear_of_zero(ends)):
            sensors.rng.bit_generator.state = saved
            return SampleBlock.of([self.step()])
        segment = self.plant.track._lookup(self.plant.axle_positions())   # the block's rail
        m, finished, rec = self.plant.advance_periods(t1, ends, self._torque)
        noise = None
        if jitter:         # take from the generator exactly what the single steps would have
            sensors.rng.bit_generator.state = saved
            used = sensors.rng.standard_normal(m * per_sample + finished)
            noise = used[:m * per_sample].reshape(m, per_sample)[:, 1:] if noise_drawn \
                else None
        blocks = []
        if m:
            blocks.append(self._recorded(m, t1[:m], rec, noise, segment))
            self._torque = ends[m - 1]
        if finished:       # the period that reached a patch: the rest of ``step``
            blocks.append(SampleBlock.of([self._sampled(float(t1[m]), ends[m])]))
        if not blocks:
            return SampleBlock.of([self.step()])
        return SampleBlock.join(blocks)

    def _measured_torque_clear_of_zero(self, ends: np.ndarray) -> bool:
        """Whether every sample of a block whose periods end at the torques ``ends`` (m, n)
        [N m] measures a torque (delayed as ``Sensors.measure_block`` delays it) beyond
        TORQUE_ZERO_MARGIN on some axle: then each one draws torque noise relative to it. The
        integrated torque differs from ``ends`` by rounding only."""
        measured = [torque for _, torque in self.sensors.delayed([(None, t) for t in ends])]
        return bool((np.abs(np.array(measured)) > TORQUE_ZERO_MARGIN).any(axis=1).all())

    def _recorded(self, m: int, t1: np.ndarray, rec: dict, noise, segment) -> SampleBlock:
        """The block of the m periods ``advance_periods`` recorded on the rail ``segment``
        (``RailTrack``'s lookup at the block's start): ``Plant.truth`` as arrays, with the
        blended curve, its peak and the rail labels as ``RailTrack.curve`` gives them."""
        plant, track = self.plant, self.plant.track
        truth = plant.truth_arrays(rec["truth"], rec["torque"], rec["theta"], rec["omega"])
        speed = rec["state"][:, 2]
        rounded_speed = np.round(speed * 2.0) / 2.0
        weights = rec["weight"]
        names = segment.after
        mu_max = np.empty_like(truth["mu"])
        if (weights >= 1.0).all():
            settled = BlendedCurve(track._params(names), track._params(names), weights[0])
            for value in np.unique(rounded_speed):
                mu_max[rounded_speed == value] = plant.peak_at(settled, float(value))
            labels = [list(names) for _ in range(m)]
        else:
            labels = []
            for k, (w, label_w) in enumerate(zip(weights, np.round(weights, 12).tolist())):
                before = tuple(p if b else a for p, a, b in zip(segment.before, names, w < 1.0))
                curve = BlendedCurve(track._params(before), track._params(names), w)
                mu_max[k] = plant.peak_at(curve, float(rounded_speed[k]))
                labels.append([a if b == a or x >= 1.0 else f"{b}->{a}"
                               for b, a, x in zip(before, names, label_w)])
        truth.update(mu_max=mu_max, time=rec["state"][:, 0], train_speed=speed)
        angle, torque = self.sensors.measure_block(rec["theta"], rec["torque"], noise)
        fixes = [self.gnss.fix(float(t), float(x)) for t, x in zip(t1, rec["state"][:, 1])] \
            if self.gnss else [None] * m
        index = np.arange(self.index + 1, self.index + m + 1)
        self.index += m
        return SampleBlock(index, t1, angle, torque, truth, labels, fixes)

    def skip_unpublished(self) -> None:
        """Simulate, open loop, the samples before the scenario's ``publish_from`` (the sensor
        is switched on while the axle already runs)."""
        while not self.done and (self.index + 1) * self.period < self.scenario.publish_from \
                - 1e-12:
            self.step()

    def run(self, command=None) -> Iterator[Sample]:
        """Every published sample of the scenario: open loop (in blocks, ``step_block``), or
        with ``command(simulation, previous sample or None)`` giving the torque [N m] to hold
        over each next period."""
        self.skip_unpublished()
        if command is None:
            while not self.done:
                yield from self.step_block().samples()
            return
        previous = None
        while not self.done:
            previous = self.step(command(self, previous))
            yield previous
