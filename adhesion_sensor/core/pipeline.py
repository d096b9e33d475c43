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
from adhesion_sensor.core.parameters import ObserverSettings

#: Outputs that are 0/1 flags in the kernel rows.
FLAG_OUTPUTS = ("converged", "peak", "diverged")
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
    """Estimates of m messages that each advanced every axle: rows (m, len(OUT_ROWS), n)."""

    stamp: np.ndarray
    joints: list[str]
    rows: np.ndarray

    def column(self, name: str) -> np.ndarray:
        """One output of every message and axle, (m, n), by its ``kernels.OUT_ROWS`` name;
        the flags (peak, converged, diverged) as booleans."""
        values = self.rows[:, OUT_ROWS.index(name)]
        return values == 1.0 if name in FLAG_OUTPUTS else values

    def output(self, k: int) -> SensorOutput:
        """Message k as ``process`` returns it."""
        return SensorOutput(float(self.stamp[k]), self.joints, AxleOutput.from_rows(self.rows[k]))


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

    def __init__(self, settings: ObserverSettings, divergence_samples: int = 50):
        self.settings = settings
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
        """ValueError if ``settings`` cannot be applied while running (changes nothing)."""
        if self.gate.locked and settings.joints and settings.joints != self.gate.joints:
            raise ValueError("joints is read at start-up; restart the node to change it")
        if self.estimator is not None:
            self.estimator.check(settings.estimator)

    def reconfigure(self, settings: ObserverSettings) -> None:
        """Apply new settings between samples (bumpless); ValueError, before anything is
        changed, if they cannot be (``check``)."""
        self.check(settings)
        self.gate.config = settings.gate
        self.gate.nominal_period = settings.nominal_period
        if self.estimator is not None:
            if settings.nominal_period != self.estimator.sample_period:
                self.estimator.sample_period = settings.nominal_period
            self.estimator.retune(settings.estimator)
        self.settings = settings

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
        if result.reset.any():
            self.estimator.reset(result.reset)
            reason = "time_reset" if "time_reset" in result.events else "gap"
            for i in np.flatnonzero(result.reset):
                self._note_reset(self.gate.joints[i], stamp, reason)
        out = self.estimator.step(result.theta, result.torque, result.dt, result.active)
        self._watch(out, result.active, stamp)
        self.published += 1
        if result.active.all():       # the usual case: every axle advanced, no subset to build
            return SensorOutput(stamp, list(self.gate.joints), out)
        idx = np.flatnonzero(result.active)
        e = out.estimate
        sub = AxleOutput(
            estimate=type(e)(**{k: v[idx] for k, v in vars(e).items()}),
            peak=out.peak[idx], valid=out.valid[idx], diverged=out.diverged[idx])
        return SensorOutput(stamp, [self.gate.joints[i] for i in idx], sub)

    def process_block(self, stamp: np.ndarray, names: list[str], position: np.ndarray,
                      effort: np.ndarray) -> BlockOutput | None:
        """m messages at once (stamps (m,), shared joint names, positions and efforts (m, n)):
        the same results as ``process`` message by message when the gate takes the block
        (``InputGate.process_block``); None (nothing done) when the messages need validating one
        by one."""
        if self.estimator is None:
            return None
        self._tally()
        result = self.gate.process_block(stamp, names, position, effort)
        if result is None:
            return None
        block = BlockOutput(stamp, list(self.gate.joints),
                            self.estimator.run(result.theta, result.torque, result.dt))
        residual, converged = block.column("residual")[-1], block.column("converged")[-1]
        peak, diverged = block.column("peak")[-1], block.column("diverged")
        for i in range(len(self.gate.joints)):
            self._update_health(i, len(stamp), residual[i], converged[i], peak[i],
                                stamp[diverged[:, i]])
        self.published += len(stamp)
        return block

    def advanced(self, stamp: float, rows: np.ndarray, diverged: bool) -> None:
        """Account one message estimated outside ``process``, in what ``process`` does for a
        message its gate takes on the clean path (``InputGate._clean``; the node's compiled
        lane, ``io.message_lane``): the gate's and the pipeline's counts now, the health figures
        from ``rows`` (the sample's output, (len(OUT_ROWS), n), a buffer the next such message
        overwrites) when they are read, or now if an axle ``diverged``."""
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
