"""The observer's health report (no ROS): what the node publishes on /diagnostics once per
period, as plain statuses the node only copies into diagnostic_msgs/DiagnosticArray.

Policy (README "What happens when"): the input status is OK while messages arrive, WARN
("no joint_states") in a period without any; an axle is ERROR for DIVERGENCE_HOLD seconds after
a divergence reset ("observer diverged and was reset") or in a period without samples ("no
samples"), WARN while its estimate converges, else OK ("ok" or "at adhesion peak").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from adhesion_sensor.core.metrics import LatencyHistogram
from adhesion_sensor.core.pipeline import AdhesionPipeline

OK, WARN, ERROR = 0, 1, 2      # diagnostic_msgs/DiagnosticStatus levels
DIVERGENCE_HOLD = 5.0          # [s] an axle's status stays ERROR this long after a divergence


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
    ``since``). ``latency``: input stamp to estimate published, filled by the node."""

    pipeline: AdhesionPipeline
    node_name: str
    since: float
    latency: LatencyHistogram = field(default_factory=LatencyHistogram)
    _received: int = 0
    _samples: dict = field(default_factory=dict)
    _divergence: dict = field(default_factory=dict)   # joint -> (events seen, time of last)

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
                  ("latency_p50_ms", f"{1e3 * lat.percentile(50):.2f}"),
                  ("latency_p99_ms", f"{1e3 * lat.percentile(99):.2f}"),
                  ("latency_max_ms", f"{1e3 * lat.maximum:.2f}")]
        values += [(f"rejected.{k}", str(v)) for k, v in sorted(self.pipeline.counts.items())]
        statuses = [Status(f"{self.node_name}: input", self.node_name,
                           OK if rate > 0 else WARN,
                           "receiving" if rate > 0 else "no joint_states", values)]
        est = self.pipeline.estimator
        steps = est.encoder_step if est is not None else np.full(len(self.pipeline.health),
                                                                  np.nan)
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
            elif not h.converged:
                level, message = WARN, "converging"
            else:
                level, message = OK, "at adhesion peak" if h.peak else "ok"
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
                *((f"rejected.{k}", str(v)) for k, v in sorted(rejections.items())),
            ]
            statuses.append(Status(f"{self.node_name}: {joint}", joint, level, message, values))
        return statuses
