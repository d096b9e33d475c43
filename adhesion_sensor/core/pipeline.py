"""Input gate plus estimator plus health monitoring: the whole per-message path of the node
and the replay tool (pure numpy, no ROS)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from adhesion_sensor.core.estimator import AdhesionEstimator, AxleOutput
from adhesion_sensor.core.input_gate import REASONS, InputGate
from adhesion_sensor.core.kernels import OUT_ROWS
from adhesion_sensor.core.parameter_watch import InertiaWatch, RadiusWatch
from adhesion_sensor.core.parameters import ObserverSettings

#: Outputs that are 0/1 flags in the kernel rows.
FLAG_OUTPUTS = ("converged", "peak", "diverged")
#: A live change of a physical parameter or of expected_rate stays within this factor of the
#: value in use (``AdhesionPipeline.check``).
LIVE_FACTOR = 2.0
#: A live max_abs_torque stays above this many times the efforts of the last seconds.
TORQUE_MARGIN = 1.5
#: The physical parameters a live change may correct, and their units.
PHYSICAL_UNITS = {"motor_inertia": "kg m^2", "gear_ratio": "-", "wheel_radius": "m",
                  "axle_load": "kg"}


def _shown(value) -> str:
    """A parameter value as a message shows it: a number, or a list of per-axle numbers."""
    array = np.asarray(value, float)
    return f"{float(array):g}" if array.ndim == 0 else str([float(f"{v:g}") for v in array])


#: Reasons of an observer re-initialisation, beside the gate's ``gap`` and ``time_reset``.
HEALTH_REASONS = {
    "divergence": "output residual beyond the relay boundary layer for too long: axle reset",
}


@dataclass
class SensorOutput:
    """Estimate of the axles that one message advanced."""

    stamp: float
    joints: list[str]
    output: AxleOutput          # arrays restricted to ``joints``


@dataclass
class BlockOutput:
    """Estimates of the k messages of a block that were estimated: rows (k, len(OUT_ROWS), n).
    ``index`` (k,): their positions in the block (None: every message); ``active`` (k, n):
    the axles each advanced (None: every axle of every message)."""

    stamp: np.ndarray
    joints: list[str]
    rows: np.ndarray
    index: np.ndarray | None = None
    active: np.ndarray | None = None

    def column(self, name: str) -> np.ndarray:
        """One output of every estimated message and axle, (k, n), by its
        ``kernels.OUT_ROWS`` name; the flags (peak, converged, diverged) as booleans. An axle a
        message did not advance (``active``) holds the value of its last estimate."""
        values = self.rows[:, OUT_ROWS.index(name)]
        return values == 1.0 if name in FLAG_OUTPUTS else values

    def output(self, k: int) -> SensorOutput:
        """Message k as ``process`` returns it: the axles it advanced."""
        full = SensorOutput(float(self.stamp[k]), self.joints,
                            AxleOutput.from_rows(self.rows[k]))
        if self.active is None or self.active[k].all():
            return full
        return _restricted(full, self.active[k])

    def runs(self):
        """The block as sub-blocks of consecutive messages that advanced every axle (for the
        writers' bulk path) and single ``SensorOutput``s of the others, in order."""
        if self.active is None:
            yield self
            return
        full = self.active.all(axis=1)
        k, m = 0, len(self.stamp)
        while k < m:
            if not full[k]:
                yield self.output(k)
                k += 1
                continue
            end = k + 1
            while end < m and full[end]:
                end += 1
            yield BlockOutput(self.stamp[k:end], self.joints, self.rows[k:end])
            k = end


def _restricted(out: SensorOutput, active: np.ndarray) -> SensorOutput:
    """``out`` restricted to the ``active`` axles."""
    idx = np.flatnonzero(active)
    o, e = out.output, out.output.estimate
    sub = AxleOutput(estimate=type(e)(**{k: v[idx] for k, v in vars(e).items()}),
                     peak=o.peak[idx], valid=o.valid[idx], diverged=o.diverged[idx])
    return SensorOutput(out.stamp, [out.joints[i] for i in idx], sub)


@dataclass
class AxleHealth:
    """Running health figures of one axle."""

    samples: int = 0
    residual: float = 0.0
    resets: int = 0
    last_reset_stamp: float | None = None
    last_reset_reason: str = ""
    converged: bool = False
    peak: bool = False
    events: Counter = field(default_factory=Counter)


class AdhesionPipeline:
    """Validates JointState-like samples, runs the estimator on the observed axles and watches
    its health: an axle whose residual theta - z1 stays beyond the relay boundary layer delta3
    for ``divergence_samples`` samples is reset by the estimator (valid = false until it
    converges again)."""

    def __init__(self, settings: ObserverSettings, divergence_samples: int = 50,
                 watch_parameters: bool = False):
        self.settings = settings
        #: the live data against J_m and r (the node's /diagnostics;
        #: ``parameter_watch.InertiaWatch``, ``RadiusWatch``), fed by ``process``, the node's lane
        #: and ``gnss_fix`` once the first message made the estimator
        self.watch_parameters = watch_parameters
        self.inertia_watch: InertiaWatch | None = None
        self.radius_watch: RadiusWatch | None = None
        self.early_fixes = 0          # GNSS fixes before the first sample (nothing to match)
        self.gate = InputGate(settings.joints, settings.gate, settings.nominal_period)
        self.estimator: AdhesionEstimator | None = None
        self.divergence_samples = divergence_samples
        self._health: dict[str, AxleHealth] = {}
        self.published = 0
        self._untallied = 0           # messages of ``advanced`` not yet in the health figures
        self._untallied_rows: np.ndarray | None = None   # the output rows of the last of them

    @property
    def health(self) -> dict[str, AxleHealth]:
        """Running health figures per observed joint."""
        self._tally()
        return self._health

    @property
    def counts(self) -> Counter:
        """Every counted event: the gate's rejections plus divergence resets."""
        total = Counter(self.gate.counts)
        for h in self.health.values():
            total["divergence"] += h.events["divergence"]
        return +total

    def check(self, settings: ObserverSettings) -> None:
        """ValueError if ``settings`` cannot be applied while running (changes nothing): the
        joints and the estimator are start-up values; a physical parameter may move by at
        most a factor LIVE_FACTOR (a correction of a datasheet value: another vehicle is a
        restart); with the live data of the inertia watch, max_abs_torque must stay above
        TORQUE_MARGIN times the efforts taken in its last seconds and expected_rate within
        LIVE_FACTOR of the measured rate, since either change would stop or blunt estimation.
        """
        if self.gate.locked and settings.joints and settings.joints != self.gate.joints:
            raise ValueError("joints is read at start-up; restart the node to change it")
        if self.estimator is None:
            return
        self.estimator.check(settings.estimator)
        old, new = self.settings.estimator.axle, settings.estimator.axle
        for name, unit in PHYSICAL_UNITS.items():
            ratio = np.asarray(getattr(new, name), float) / np.asarray(getattr(old, name), float)
            if np.any(ratio > LIVE_FACTOR) or np.any(ratio < 1.0 / LIVE_FACTOR):
                raise ValueError(
                    f"{name} {_shown(getattr(old, name))} -> {_shown(getattr(new, name))} "
                    f"{unit} moves more than a factor of {LIVE_FACTOR:g} while running: a live "
                    f"change corrects a datasheet value; for another vehicle restart the node "
                    f"with it")
        if self.inertia_watch is None:
            return
        torque, rate = self.inertia_watch.recent()
        limit = settings.gate.max_abs_torque
        if np.isfinite(torque) and limit < TORQUE_MARGIN * torque:
            raise ValueError(f"max_abs_torque={limit:g} N m is below {TORQUE_MARGIN:g} times "
                             f"the efforts of the last seconds (up to {torque:.6g} N m): they "
                             "would be rejected as implausible and estimation would stop")
        expected = settings.expected_rate
        if np.isfinite(rate) and not rate / LIVE_FACTOR <= expected <= rate * LIVE_FACTOR:
            raise ValueError(f"expected_rate={expected:g} Hz is more than a factor of "
                             f"{LIVE_FACTOR:g} from the measured joint_states rate "
                             f"({rate:.1f} Hz): the gains would be designed for another "
                             "sample period")

    def reconfigure(self, settings: ObserverSettings) -> None:
        """Apply new settings between samples (bumpless); ValueError, before anything is
        changed, if they cannot be (``check``). The inertia watch keeps its data and compares
        them with the new J_m."""
        self.check(settings)
        if self.inertia_watch is not None:
            self.inertia_watch.inertia[:] = settings.estimator.axle.motor_inertia
            self.radius_watch.radius[:] = settings.estimator.axle.wheel_radius
        self.gate.config = settings.gate
        self.gate.nominal_period = settings.nominal_period
        if self.estimator is not None:
            if settings.nominal_period != self.estimator.sample_period:
                self.estimator.sample_period = settings.nominal_period
            self.estimator.retune(settings.estimator)
        self.settings = settings

    def gnss_fix(self, stamp: float, latitude: float, longitude: float,
                 variance: float) -> None:
        """One GNSS fix (sensor_msgs/NavSatFix: stamp [s], position [deg], east variance
        [m^2], 0 when unknown) for the wheel-radius watch."""
        if self.radius_watch is None:
            self.early_fixes += 1
        else:
            self.radius_watch.fix(stamp, latitude, longitude, variance)

    def process(self, stamp: float, names: Sequence[str], position: ArrayLike,
                effort: ArrayLike) -> SensorOutput | None:
        """One message; None when nothing was estimated (the gate counted why)."""
        self._tally()
        result = self.gate.process(stamp, names, position, effort)
        if result is None:
            return None
        if self.estimator is None:
            self.estimator = AdhesionEstimator(self.settings.estimator, len(self.gate.joints),
                                               self.settings.nominal_period,
                                               self.divergence_samples)
            self._health = {j: AxleHealth() for j in self.gate.joints}
            if self.watch_parameters:
                axle = self.settings.estimator.axle
                self.inertia_watch = InertiaWatch(len(self.gate.joints),
                                                  self.settings.nominal_period,
                                                  axle.motor_inertia)
                self.radius_watch = RadiusWatch(len(self.gate.joints), axle.wheel_radius,
                                                axle.gear_ratio, axle.mu_per_load_torque)
        if result.reset.any():
            self.estimator.reset(result.reset)
            reason = "time_reset" if result.time_reset else "gap"
            for i in np.flatnonzero(result.reset):
                self._note_reset(self.gate.joints[i], stamp, reason)
        out = self.estimator.step(result.theta, result.torque, result.dt, result.active)
        self._watch(out, result.active, stamp)
        if self.inertia_watch is not None:
            self.inertia_watch.feed(stamp, result.theta, result.torque, result.active)
        self.published += 1
        full = SensorOutput(stamp, list(self.gate.joints), out)
        if result.active.all():       # the usual case: every axle advanced, no subset to build
            return full
        return _restricted(full, result.active)

    def process_block(self, stamp: np.ndarray, names: list[str], position: np.ndarray,
                      effort: np.ndarray) -> BlockOutput | None:
        """m messages of one layout at once (stamps (m,), shared joint names, positions and
        efforts (m, n)), whatever they hold: the results and counts of ``process`` message by
        message. The gate decides every message and axle (``InputGate.process_block``); the
        estimator runs over the estimated messages, re-initialising axles where the gate says
        (gaps, time resets: the block is cut there). None (nothing done) before the first
        message or when the names are not the observed joints (then one by one)."""
        if self.estimator is None:
            return None
        self._tally()
        gated = self.gate.process_block(stamp, names, position, effort)
        if gated is None:
            return None
        k = len(gated.index)
        every_axle = bool(gated.active.all())
        stamps = np.asarray(stamp, float)[gated.index]
        rows = np.empty((k, len(OUT_ROWS), len(self.gate.joints)))
        cuts = [*np.flatnonzero(gated.reset.any(axis=1)), k]
        start = 0
        for cut in cuts:
            if cut > start:
                part = slice(start, cut)
                rows[part] = self.estimator.run(
                    gated.theta[part], gated.torque[part], gated.dt[part],
                    None if every_axle else gated.active[part])
            if cut < k:             # re-initialise before message ``cut``
                self.estimator.reset(gated.reset[cut])
                reason = "time_reset" if gated.time_reset[cut] else "gap"
                for i in np.flatnonzero(gated.reset[cut]):
                    self._note_reset(self.gate.joints[i], float(stamps[cut]), reason)
            start = cut
        block = BlockOutput(stamps, list(self.gate.joints), rows,
                            None if k == len(stamp) else gated.index,
                            None if every_axle else gated.active)
        self._watch_block(block, gated.active)
        self.published += k
        return block

    def _watch_block(self, block: BlockOutput, active: np.ndarray) -> None:
        """Health figures of a block: per axle, its samples, and the residual, converged and
        peak of the last message that advanced it; the divergence resets."""
        residual, converged = block.column("residual"), block.column("converged")
        peak, diverged = block.column("peak"), block.column("diverged")
        every_axle = block.active is None
        if not every_axle:
            diverged = diverged & active
        for i in range(len(self.gate.joints)):
            advanced = len(active) if every_axle else np.count_nonzero(active[:, i])
            if advanced:
                last = len(active) - 1 if every_axle else np.flatnonzero(active[:, i])[-1]
                self._update_health(i, advanced, residual[last, i], converged[last, i],
                                    peak[last, i], block.stamp[diverged[:, i]])

    def advanced(self, stamp: float, rows: np.ndarray, diverged: bool) -> None:
        """Account one message estimated outside ``process``, in what ``process`` does for a
        message its gate takes with nothing to count (the node's compiled lane,
        ``io.message_lane``, which also feeds the inertia watch): the gate's and the
        pipeline's counts now, the health figures from ``rows`` (the sample's output,
        (len(OUT_ROWS), n), a buffer the next such message overwrites) when they are read, or
        now if an axle ``diverged``."""
        self.gate.received += 1
        self.gate.last_stamp = stamp
        self.published += 1
        self._untallied += 1
        self._untallied_rows = rows
        if diverged:
            self._tally(stamp)

    def _tally(self, diverged_stamp: float | None = None) -> None:
        """Fold the messages of ``advanced`` into the health figures; ``diverged_stamp``: the
        last of them reset the axles its rows mark diverged."""
        if not self._untallied:
            return
        rows, samples = self._untallied_rows, self._untallied
        self._untallied = 0
        diverged = rows[OUT_ROWS.index("diverged")]
        for i in range(len(self.gate.joints)):
            at = (diverged_stamp,) if diverged_stamp is not None and diverged[i] else ()
            self._update_health(i, samples, rows[OUT_ROWS.index("residual"), i],
                                rows[OUT_ROWS.index("converged"), i] == 1.0,
                                rows[OUT_ROWS.index("peak"), i] == 1.0, at)

    def _note_reset(self, joint: str, stamp: float, reason: str) -> None:
        h = self._health[joint]
        h.resets += 1
        h.last_reset_stamp, h.last_reset_reason = stamp, reason

    def _watch(self, out: AxleOutput, active: np.ndarray, stamp: float) -> None:
        """Health figures of the advanced axles; the estimator reset the diverged ones."""
        residual = out.estimate.residual
        for i in np.flatnonzero(active):
            self._update_health(i, 1, residual[i], out.valid[i], out.peak[i],
                                (stamp,) if out.diverged[i] else ())

    def _update_health(self, i: int, samples: int, residual, converged, peak,
                       diverged_at) -> None:
        """Axle i advanced by ``samples`` (residual [rad], converged and peak of the last one);
        ``diverged_at``: stamps [s] at which the estimator reset it for divergence."""
        joint = self.gate.joints[i]
        h = self._health[joint]
        h.samples += samples
        h.residual = float(residual)
        h.converged, h.peak = bool(converged), bool(peak)
        for stamp in diverged_at:
            h.events["divergence"] += 1
            self._note_reset(joint, float(stamp), "divergence")


def describe(reason: str) -> str:
    """Human text of a counted reason."""
    return REASONS.get(reason) or HEALTH_REASONS.get(reason, reason)
