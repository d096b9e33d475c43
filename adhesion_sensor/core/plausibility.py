"""Plausibility of recorded drive signals (``adhesion-calibrate``'s findings; pure numpy):
the sample rate against expected_rate, wrapped angles without unwrap_period, the encoder's
counts per turn (and too few of them for the peak flag), and a reversed torque or angle
sign."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

#: fewest encoder counts per motor turn the peak flag is made for: with 256 it raised on
#: steady braking for up to 22 % of the stable time (docs/flag.md, "Its limits")
MIN_ENCODER_COUNTS = 512


@dataclass(frozen=True)
class Finding:
    """A named problem of the recording: ``code`` (stable), the joint ('' for all), text."""

    code: str
    joint: str
    message: str


def plausibility(joint: str, t: np.ndarray, theta_raw: np.ndarray, torque: np.ndarray,
                 expected_rate: float, unwrap_period: float, mu_per_torque: float,
                 speed_per_motor_speed: float, gravity: float) -> list[Finding]:
    """Named findings of one axle's raw samples: sample rate against expected_rate, wrapped
    angles without unwrap_period, and torque or angle sign reversed (the wheel speeding up
    against its torque)."""
    found = []
    dt = np.diff(t)
    rate = 1.0 / float(np.median(dt)) if len(dt) else 0.0
    if rate and abs(rate / expected_rate - 1.0) > 0.1:
        found.append(Finding("sample_rate", joint, f"samples arrive at {rate:.1f} Hz, "
                             f"expected_rate is {expected_rate:g} Hz: the gains are designed "
                             f"for the wrong sample period"))
    steps = np.diff(theta_raw)
    period = unwrap_period
    if unwrap_period == 0.0 and np.any(np.abs(steps) > np.pi):
        jumps = steps[np.abs(steps) > np.pi]
        period = float(np.median(np.abs(jumps)))     # the sign check reads it unwrapped
        found.append(Finding("wrapped_angle", joint, f"{len(jumps)} angle jumps of about "
                             f"{period:.3f} rad with unwrap_period 0: set "
                             "unwrap_period to the wrap period (6.283185307179586 for +-pi)"))
    found += _sign_findings(joint, t, unwrapped(theta_raw, period), torque, mu_per_torque,
                            speed_per_motor_speed, gravity)
    return found


def encoder_finding(joint: str, step: float) -> list[Finding]:
    """The encoder step the estimator learnt (``AdhesionEstimator.encoder_step`` [rad], NaN
    when not learnt): a finding unless it divides a turn into a whole number of counts (an
    angle in degrees, or of the wheel instead of the motor shaft, does not), and one when
    it divides it into fewer than MIN_ENCODER_COUNTS."""
    if not np.isfinite(step) or step <= 0:
        return []
    counts = 2.0 * np.pi / step
    if abs(counts - round(counts)) > 0.02 + 1e-4 * counts:
        return [Finding("encoder_counts", joint, f"the angle moves in steps of {step:.6g}, "
                        f"{counts:.2f} per turn of 2 pi, not a whole number: is it the motor "
                        "shaft's angle in radians?")]
    coarse = coarse_encoder(step)
    return [] if coarse is None else [Finding("coarse_encoder", joint, coarse)]


def coarse_encoder(step: float) -> str | None:
    """What is wrong with an encoder of step ``step`` [rad] (NaN: not learnt) for the peak
    flag, or None: fewer than MIN_ENCODER_COUNTS counts per motor turn."""
    if not np.isfinite(step) or step <= 0 or 2.0 * np.pi / step >= MIN_ENCODER_COUNTS - 0.5:
        return None
    return (f"encoder of {2.0 * np.pi / step:.0f} counts per turn, fewer than "
            f"{MIN_ENCODER_COUNTS}: the peak flag may rise in steady running")


def _sign_findings(joint, t, theta, torque, mu_per_torque, speed_per_motor_speed, gravity
                   ) -> list[Finding]:
    """Over 1 s spans of one torque sign, the wheel gaining speed against its torque faster
    than any gradient allows (0.5 m/s^2, and half of mu g) means a sign is reversed."""
    edges = np.searchsorted(t, np.arange(t[0], t[-1], 1.0))
    against, spans = 0, 0
    for a, b in itertools.pairwise(edges):
        if b - a < 10:
            continue
        tq = torque[a:b]
        if not (np.all(tq > 0) or np.all(tq < 0)):
            continue
        mu = float(np.mean(np.abs(tq))) * mu_per_torque
        if mu < 0.05:
            continue
        speed = np.gradient(theta[a:b], t[a:b]) * speed_per_motor_speed
        accel = np.polyfit(t[a:b], np.abs(speed), 1)[0]
        spans += 1
        power = float(np.mean(tq * speed))
        if power < 0 and accel > max(0.5, 0.5 * mu * gravity):
            against += 1
    if spans and against > 0.5 * spans:
        return [Finding("sign_reversed", joint, f"in {against} of {spans} one-second spans "
                        "the wheel gains speed against its motor torque: the torque or the "
                        "angle sign is reversed (both must grow together in traction)")]
    return []


def unwrapped(theta: np.ndarray, period: float) -> np.ndarray:
    """The angle with jumps of more than half ``period`` [rad] removed."""
    return np.unwrap(theta, period=period) if period else theta
