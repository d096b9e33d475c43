"""The observer's health report (no ROS): what the node publishes on /diagnostics once per
period, as plain statuses the node only copies into diagnostic_msgs/DiagnosticArray.

Policy (docs/nodes.md "What happens when"): the input status is OK while messages arrive, WARN
("no joint_states") in a period without any, WARN when they arrive at more than LIVE_FACTOR
from expected_rate, ERROR ("no estimates") while messages arrive but none has been estimated
for longer than gap_threshold, whatever the cause, naming the rejection that dominates since
the last estimate and the parameter behind it (``REASON_PARAMETERS``); an axle is ERROR for
DIVERGENCE_HOLD seconds after a divergence reset ("observer diverged and was reset") or in a
period without samples ("no samples"), WARN while its estimate converges, else OK ("ok" or "at
adhesion peak"); WARN as well when the live data contradict its motor_inertia
(``parameter_watch.InertiaWatch``: torque steps the load torque does not follow give J_m more
than 15 % off, beyond their interval). Status names start with the node's fully qualified name
(``/loco1/adhesion_observer: input``), so the observers of several locomotives stay apart.

Latency (``latency_*_ms``) is the system time at which an estimate is published minus its
input stamp, and is reported only where the two share a clock: not while the node runs on
simulated time (/clock, where "now" is the time source's own last stamp), and not for stamps
beyond LATENCY_WINDOW of the system clock (a simulator's scenario time, a bag's recording
time); ``latency_basis`` says which.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from adhesion_sensor.core.metrics import LatencyHistogram
from adhesion_sensor.core.parameter_watch import inertia_message
from adhesion_sensor.core.pipeline import LIVE_FACTOR, AdhesionPipeline
from adhesion_sensor.core.plausibility import coarse_encoder

OK, WARN, ERROR = 0, 1, 2      # diagnostic_msgs/DiagnosticStatus levels
DIVERGENCE_HOLD = 5.0          # [s] an axle's status stays ERROR this long after a divergence
LATENCY_WINDOW = (-1.0, 10.0)  # [s] input ages taken as latencies (the stamp on the system clock)
SYSTEM_CLOCK = "system clock"
NOT_COMPARABLE = "none: the input stamps are not on this node's system clock"
SIMULATED = "none: the node runs on simulated time (/clock)"
#: The parameter behind each rejection reason, named when that reason stops the estimates.
REASON_PARAMETERS = {"implausible_torque": "max_abs_torque", "gap": "gap_threshold",
                     "unknown_joint": "joints", "missing_joint": "joints",
                     "out_of_order": "time_reset_threshold", "time_reset": "time_reset_threshold"}


@dataclass
class Status:
    """One diagnostic status: name, hardware id, level, message, key/value strings."""

    name: str
    hardware_id: str
    level: int
    message: str
    values: list[tuple[str, str]]


@dataclass
class HealthReporter:
    """Turns the pipeline's running counters into per-period statuses. ``report(now)``
    [s, on the node's clock] covers the time since the previous call (the first: since
    ``since``). ``node_name``: the node's fully qualified name. ``add_ages`` takes the
    period's input ages."""

    pipeline: AdhesionPipeline
    node_name: str
    since: float
    latency: LatencyHistogram = field(default_factory=LatencyHistogram)
    latency_basis: str = NOT_COMPARABLE
    last_change: str = ""          # the last accepted parameter change, as the node logged it
    last_change_at: float | None = None   # [s, the node's clock] when it was applied
    _received: int = 0
    _samples: dict = field(default_factory=dict)
    _divergence: dict = field(default_factory=dict)   # joint -> (events seen, time of last)
    _published: int = 0               # estimates published at the last ``silence`` call
    _estimate_at: float | None = None  # [s] when that count last grew (None: at ``since``)
    _received_then: int = 0           # messages received by then
    _counts_then: Counter = field(default_factory=Counter)   # the rejections by then
    _warned_for: object = None        # the settings ``_warnings`` were worked out for
    _warnings: list = field(default_factory=list)   # their broken gain conditions

    def _gain_warnings(self) -> list[str]:
        """The paper's conditions the gains in use break (``EstimatorConfig.gain_warnings``),
        worked out again only when the settings change."""
        settings = self.pipeline.settings
        if self._warned_for is not settings:
            self._warned_for = settings
            self._warnings = settings.estimator.gain_warnings(settings.nominal_period)
        return self._warnings

    def silence(self, now: float) -> float:
        """[s] since the last estimate (or since start) while messages have arrived since; 0
        when there is none to miss. Called each period by ``report`` and, between messages,
        by the node's run loop (``observer_node.watch_estimates``)."""
        p = self.pipeline
        if self._estimate_at is None:
            self._estimate_at = self.since
        if p.published != self._published:
            self._published, self._estimate_at = p.published, now
            self._received_then, self._counts_then = p.gate.received, Counter(p.counts)
        return 0.0 if p.gate.received == self._received_then else now - self._estimate_at

    def _silence_cause(self) -> str:
        """The rejection that grew most since the last estimate, and its parameter."""
        grown = Counter(self.pipeline.counts)
        grown.subtract(self._counts_then)
        grown = +grown
        if not grown:
            return "no rejection counted: the estimator took no sample"
        reason, count = grown.most_common(1)[0]
        parameter = REASON_PARAMETERS.get(reason)
        return (f"{count} rejected as {reason} since the last estimate"
                + (f"; check parameter {parameter}" if parameter else ""))

    def add_ages(self, ages: list[float], simulated: bool) -> None:
        """One period's input ages [s] (system time at publication minus the input stamp);
        ``simulated``: the node's clock is /clock (then no age is a latency)."""
        if simulated:
            self.latency_basis = SIMULATED
            return
        ages = np.asarray(ages, float)
        comparable = ages[(ages >= LATENCY_WINDOW[0]) & (ages <= LATENCY_WINDOW[1])]
        self.latency.add(comparable)
        if comparable.size:
            self.latency_basis = SYSTEM_CLOCK
        elif ages.size and self.latency.total == 0:
            self.latency_basis = NOT_COMPARABLE

    def report(self, now: float) -> list[Status]:
        """The input status, then one per observed axle."""
        elapsed = now - self.since
        self.since = now
        gate, lat = self.pipeline.gate, self.latency
        rate = (gate.received - self._received) / elapsed if elapsed > 0 else 0.0
        self._received = gate.received
        values = [("messages_received", str(gate.received)),
                  ("estimates_published", str(self.pipeline.published)),
                  ("input_rate_hz", f"{rate:.1f}"),
                  *latency_values(lat, self.latency_basis == SYSTEM_CLOCK),
                  ("latency_basis", self.latency_basis),
                  ("last_parameter_change", self.last_change)]
        values += [(f"rejected.{k}", str(v)) for k, v in sorted(self.pipeline.counts.items())]
        radii = self.pipeline.radius_watch
        early = self.pipeline.early_fixes
        values += [("gnss_fixes_received", str(early + (radii.received if radii else 0))),
                   ("gnss_fixes_unused", str(early + (radii.unused if radii else 0)))]
        level, message = (OK, "receiving") if rate > 0 else (WARN, "no joint_states")
        expected = self.pipeline.settings.expected_rate
        watch = self.pipeline.inertia_watch
        stamped = watch.recent()[1] if watch is not None and rate > 0 else np.nan
        if np.isfinite(stamped) and not expected / LIVE_FACTOR <= stamped <= expected * \
                LIVE_FACTOR:
            level, message = WARN, (f"samples stamped at {stamped:.1f} Hz, more than a "
                                    f"factor of {LIVE_FACTOR:g} from parameter "
                                    f"expected_rate ({expected:g} Hz)")
        silent = self.silence(now)
        if silent > self.pipeline.settings.gate.gap_threshold:
            level, message = ERROR, (f"receiving, but no estimates for {silent:.2f} s: "
                                     f"{self._silence_cause()}")
        warnings = self._gain_warnings()
        if warnings and level < WARN:
            level, message = WARN, (f"receiving; the gains break {len(warnings)} of the paper's "
                                    f"conditions (gains.* parameters): {warnings[0]}")
        values.append(("seconds_without_estimates", f"{silent:.3f}"))
        statuses = [Status(f"{self.node_name}: input", self.node_name, level, message, values)]
        est = self.pipeline.estimator
        steps = est.encoder_step if est is not None else np.full(len(self.pipeline.health),
                                                                  np.nan)
        if watch is not None:
            radii.update(*watch.update())
        for i, (joint, h) in enumerate(self.pipeline.health.items()):
            samples = h.samples - self._samples.get(joint, 0)
            self._samples[joint] = h.samples
            seen, at = self._divergence.get(joint, (0, None))
            if h.events["divergence"] > seen:
                seen, at = h.events["divergence"], now
                self._divergence[joint] = (seen, at)
            recent_divergence = at is not None and now - at < DIVERGENCE_HOLD
            if recent_divergence or samples == 0:
                level = ERROR
                message = "observer diverged and was reset" if recent_divergence \
                    else "no samples"
                if recent_divergence and self.last_change_at is not None and \
                        0.0 <= at - self.last_change_at <= DIVERGENCE_HOLD:
                    message += f", {at - self.last_change_at:.1f} s after the parameter " \
                               f"change {self.last_change}"
            elif not h.converged:
                level, message = WARN, "converging"
            else:
                level, message = OK, "at adhesion peak" if h.peak else "ok"
            inertia, contradicted = watch.verdict(i) if watch is not None else (None, False)
            if contradicted:
                level = max(level, WARN)
                message += f"; {inertia_message(float(watch.inertia[i]), inertia)}"
            coarse = coarse_encoder(steps[i])
            if coarse is not None:
                level = max(level, WARN)
                message += f"; {coarse}"
            radius, wrong = radii.verdict(i) if radii is not None else (None, False)
            if wrong:
                level = max(level, WARN)
                message += (f"; wheel_radius {radii.radius[i]:g} m contradicted: GNSS "
                            f"suggests {radius.value:.4g} +- {radius.ci95:.2g}")
            rejections = gate.axle_counts.get(joint, {})
            values = [
                ("input_rate_hz", f"{samples / elapsed if elapsed > 0 else 0.0:.1f}"),
                ("converged", str(h.converged)),
                ("peak", str(h.peak)),
                ("residual_rad", f"{h.residual:.3e}"),
                ("rejected_samples", str(sum(rejections.values()))),
                ("resets", str(h.resets)),
                ("last_reset_stamp", "" if h.last_reset_stamp is None
                 else f"{h.last_reset_stamp:.6f}"),
                ("last_reset_reason", h.last_reset_reason),
                # gains rule 6: the learnt encoder step, the bandwidth mu is estimated at
                ("encoder_step_rad", "" if np.isnan(steps[i]) else f"{steps[i]:.4e}"),
                ("mu_bandwidth_rad_s", "" if est is None else f"{est.mu_bandwidth:.1f}"),
                # issue #30: J_m from torque steps T_L does not follow (InertiaWatch)
                ("motor_inertia_from_data", "" if inertia is None else
                 f"{inertia.value:.4g} +- {inertia.ci95:.2g} ({inertia.windows} windows)"),
                # issue #30: r from GNSS over low-creep running (RadiusWatch)
                ("wheel_radius_from_gnss", "" if radius is None else
                 f"{radius.value:.5g} +- {radius.ci95:.2g} ({radius.basis:.0f} m)"),
                *((f"rejected.{k}", str(v)) for k, v in sorted(rejections.items())),
            ]
            statuses.append(Status(f"{self.node_name}: {joint}", joint, level, message, values))
        return statuses


def latency_values(latency: LatencyHistogram, comparable: bool) -> list[tuple[str, str]]:
    """p50, p99 and maximum [ms] of ``latency`` since start; "n/a" when not ``comparable``."""
    keys = ("latency_p50_ms", "latency_p99_ms", "latency_max_ms")
    if not comparable or latency.total == 0:
        return [(k, "n/a") for k in keys]
    figures = (latency.percentile(50), latency.percentile(99), latency.maximum)
    return [(k, f"{1e3 * v:.2f}") for k, v in zip(keys, figures)]
