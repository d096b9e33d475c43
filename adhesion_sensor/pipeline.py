"""Input gate plus estimator: the whole per-message path of the node and the replay tool."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adhesion_sensor.estimator import AdhesionEstimator, AxleOutput, EstimatorConfig
from adhesion_sensor.input_gate import GateConfig, InputGate


@dataclass
class SensorOutput:
    """Estimate of the axles that one message advanced."""

    stamp: float
    joints: list[str]
    output: AxleOutput          # arrays restricted to ``joints``


class AdhesionPipeline:
    """Validates JointState-like samples and runs the estimator on the observed axles."""

    def __init__(self, config: EstimatorConfig, joints: list[str], gate: GateConfig,
                 nominal_period: float):
        self.config = config
        self.gate = InputGate(joints, gate, nominal_period)
        self.nominal_period = nominal_period
        self.estimator: AdhesionEstimator | None = None
        self.published = 0

    def process(self, stamp: float, names, position, effort) -> SensorOutput | None:
        """One message; None when nothing was estimated (the gate counted why)."""
        result = self.gate.process(stamp, names, position, effort)
        if result is None or not result.any_active:
            return None
        if self.estimator is None:
            self.estimator = AdhesionEstimator(self.config, len(self.gate.joints),
                                               self.nominal_period)
        if result.reset.any():
            self.estimator.reset(result.reset)
        out = self.estimator.step(result.theta, result.torque, result.dt, result.active)
        idx = np.flatnonzero(result.active)
        e = out.estimate
        sub = AxleOutput(
            estimate=type(e)(**{k: v[idx] for k, v in vars(e).items()}),
            peak=out.peak[idx], valid=out.valid[idx])
        self.published += 1
        return SensorOutput(stamp, [self.gate.joints[i] for i in idx], sub)
